# The conditional MDN's naive twin: the same network with one class and as many
# components in total as ours (the run sets n_components to ours' total), trained the
# same way, scored beside ours paired per track. Its settings follow lowlevel's where
# lowlevel is the MDN.
_target_: topotorch.lowlevel.mdn.NaiveMDN
defaults:
  - naive_mdn_schema
  - _self_
n_basis: ${oc.select:lowlevel.n_basis,8}
rank: ${oc.select:lowlevel.rank,2}
history: ${oc.select:lowlevel.history,8}
hidden_sizes: ${oc.select:lowlevel.hidden_sizes,[128,128]}
frame: ${oc.select:lowlevel.frame,auto}
absolute: ${oc.select:lowlevel.absolute,true}
train_step: ${evaluation.step_fraction}
learning_rate: ${oc.select:lowlevel.learning_rate,0.003}
weight_decay: ${oc.select:lowlevel.weight_decay,0.0001}
batch_size: ${oc.select:lowlevel.batch_size,512}
max_epochs: ${oc.select:lowlevel.max_epochs,60}
patience: ${oc.select:lowlevel.patience,6}
obs_noise: ${obs_noise}
random_state: ${seed}
trainer: ${trainer}
