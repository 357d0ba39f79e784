# A mixture density network conditioned on the class and the observed prefix.
defaults:
  - mdn_schema
  - _self_
n_components: 3
obs_noise: ${obs_noise}
seed: ${seed}
accelerator: ${trainer.accelerator}
devices: ${trainer.devices}
