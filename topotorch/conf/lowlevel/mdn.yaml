# One network over every class (a class embedding): K Gaussian components per class over
# the whole trajectory, each a full Gaussian over the weights of a smooth basis (low rank)
# plus a per-step residual (diagonal), conditioned exactly on the observed points as the
# GMM is. Started from each class's k-means clusters; training keeps the epoch with the
# best validation ADE (monitor: ade) or NLL (monitor: nll).
_target_: topotorch.lowlevel.mdn.ClassConditionedMDN
defaults:
  - mdn_schema
  - _self_
n_components: 3
basis: bspline          # bspline | dct: the temporal basis of the correlated modes
n_basis: 20             # functions per axis (capped at T)
rank: null              # correlated modes per component (null: 2 n_basis, full over the weights)
objective: joint        # joint: NLL of whole tracks | conditional: of the future given a prefix
monitor: ade            # ade | nll: what the validation split chooses the epoch by
class_weighting: joint  # joint | paper | tempered (tau chosen on validation)
obs_noise: ${obs_noise}
random_state: ${seed}
trainer: ${trainer}        # the run's Lightning Trainer settings (topotorch/conf/trainer/)
