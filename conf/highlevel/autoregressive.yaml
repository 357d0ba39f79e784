# A tiny GRU language model over the signature alphabet, trained with Lightning.
_target_: topotorch.highlevel.autoregressive.AutoregressiveSignatureModel
defaults:
  - autoregressive_schema
  - _self_
random_state: ${seed}
trainer: ${trainer}        # the run's Lightning Trainer settings (conf/trainer/)
