# @package _global_
# The paper's low level, pinned whatever the library's defaults are: 3 full-covariance
# components per class (fixed), no pooling across classes, no basis; every class with a
# training track is modelled (a one-track class has no covariance of its own and takes
# the pooled one). The naive GMM copies these settings (same count, same structure).
defaults:
  - override /lowlevel: gmm_paper
