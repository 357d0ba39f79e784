# @package _global_
# The Grand Central setting chosen on the validation split (docs/gc_results.md,
# `python -m experiments.gc_validation_screen`): of nine settings run on seed 0, the one
# with the lowest validation median ADE of ours at half way. The booth's ray pointing
# west (conf/scenes/gc_left.yaml), 18 components shared in proportion to class size,
# each covariance shrunk toward its diagonal (the naive GMM gets the same 18 and the same
# structure), and sigma^2 = 0.01 m^2 (10 cm annotation noise) in likelihood and
# conditioning alike. The test split played no part in the choice.
# python train.py experiment=gc_best   (another high level: highlevel=ngram|autoregressive)
defaults:
  - override /dataset: gc
  - override /highlevel: vomp
  - override /lowlevel: per_class
dataset:
  scene: gc_left
  n_steps: 100
  time_base: normalized
  split:
    n_train: 5538
    n_test: 1000
lowlevel:
  allocation: proportional
  total_components: 18
  covariance: shrunk
  basis: none           # as screened (no basis, no pooling)
  pooling: none
obs_noise: 0.01
