# The conditional MDN's naive twin: the same network with one class and as many
# components in total as ours, trained the same way, scored beside ours paired per
# track. Beside lowlevel=mdn it takes ours' settings (NaiveMDN.matching); beside another
# expert, these below, with ours' total number of components.
_target_: topotorch.lowlevel.mdn.NaiveMDN
defaults:
  - naive_mdn_schema
  - _self_
train_step: 0.05
obs_noise: ${obs_noise}
random_state: ${seed}
trainer: ${trainer}
