# The field's sanity check (Schöller et al. 2020): the last observed step's displacement
# extrapolated, with a Gaussian whose variance grows linearly with the steps ahead (its
# scale fitted on the training split), so AMD, KLD, NLL and sampling are defined.
_target_: topotorch.lowlevel.constant_velocity.ConstantVelocity
defaults:
  - constant_velocity_schema
  - _self_
obs_noise: ${obs_noise}
random_state: ${seed}
