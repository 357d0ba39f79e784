# DistributedDataParallel over every GPU of one machine, for models that outgrow one.
# Limits: the networks here are small (a GRU over words, an MDN over a few hundred
# tracks), so one device is usually faster; ddp_spawn starts one process per device
# from inside the run (Lightning's plain "ddp" would re-launch train.py, which a Hydra
# run folder does not survive); batches are split across devices, so batch_size is per
# device. Several machines: add trainer.options.num_nodes and a launcher (hydra/launcher).
defaults:
  - default
  - _self_
accelerator: gpu
devices: -1
strategy: ddp_spawn
