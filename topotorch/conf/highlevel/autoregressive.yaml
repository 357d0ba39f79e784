# A tiny GRU language model over the signature alphabet, trained with Lightning.
defaults:
  - autoregressive_schema
  - _self_
random_state: ${seed}
accelerator: ${trainer.accelerator}
