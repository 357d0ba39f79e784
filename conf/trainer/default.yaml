# The Lightning Trainer of the neural models (lowlevel=mdn, highlevel=autoregressive).
# Every key except logger and options is a Trainer keyword; null leaves the model's own.
accelerator: auto       # auto | cpu | gpu | mps ...
devices: 1
strategy: null          # e.g. ddp (trainer=ddp)
precision: null         # e.g. 32, bf16-mixed
max_epochs: null        # null: the model's max_epochs
gradient_clip_val: null
accumulate_grad_batches: null
logger: csv             # csv: <run>/lightning/<model>/version_<n>/metrics.csv | tensorboard | none
options: {}             # any other Trainer keyword: +trainer.options.<keyword>=<value>
