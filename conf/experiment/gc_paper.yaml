# @package _global_
# The paper's recipe on Grand Central: the booth as the only obstacle (ray up, to the top
# gates), VOMP (conf/highlevel/vomp.yaml: epsilon 0.001, L = 2), 3 full-covariance
# components per class, the naive GMM with as many, sigma^2 = 0.1 m^2, T = 100 uniform
# in time, 5,538 train (of which 10%, 554, are carved out for validation) / 1,000 test
# (conf/lowlevel/gmm_paper.yaml: 3 per class, fixed, full, no pooling across classes).
# Other levels: highlevel=ngram|autoregressive, lowlevel=mdn.
# python train.py experiment=gc_paper
defaults:
  - override /dataset: gc
  - override /highlevel: vomp
  - override /lowlevel: gmm_paper   # 3 full components per class, no pooling
dataset:
  scene: gc
  n_steps: 100
  time_base: normalized
  split:
    n_train: 5538
    n_test: 1000
obs_noise: 0.1
