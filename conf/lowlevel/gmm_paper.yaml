# The paper's low level, pinned whatever the library's defaults are: one GaussianMixture
# per class, 3 full-covariance components each, and no strength pooled across classes.
_target_: topotorch.lowlevel.gmm.ClassGMM
defaults:
  - per_class
  - _self_
n_components: 3
allocation: fixed
covariance: full
basis: none
pooling: none
