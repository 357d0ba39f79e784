# The Linear baseline of the field's tables (Social-GAN's Table 1): per axis, a
# least-squares line through the observed points (n_fit: the last n_fit of them; null:
# all), extrapolated, with a random walk around it whose scale is fitted on the training
# split (AMD, NLL and sampling are defined). experiment=eth_ucy_8_12 scores it; elsewhere
#   python train.py +baseline@baseline.linear=linear
_target_: topotorch.lowlevel.linear.LinearExtrapolation
defaults:
  - linear_schema
  - _self_
n_fit: null
obs_noise: ${obs_noise}
random_state: ${seed}
