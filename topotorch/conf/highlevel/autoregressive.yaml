# A tiny GRU language model over the signature alphabet, trained with Lightning.
defaults:
  - autoregressive_schema
  - _self_
seed: ${seed}
accelerator: ${trainer.accelerator}
