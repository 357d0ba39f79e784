# The CPU, whatever else the machine has.
defaults:
  - default
  - _self_
accelerator: cpu
