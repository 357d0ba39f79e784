# One GPU (a ConfigError names trainer=default when the machine has none).
defaults:
  - default
  - _self_
accelerator: gpu
devices: 1
