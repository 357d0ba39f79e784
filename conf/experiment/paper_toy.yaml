# @package _global_
# The paper's toy experiment: VOMP + 3 components per class against the naive GMM.
# python train.py experiment=paper_toy
defaults:
  - override /dataset: toy
  - override /highlevel: vomp
  - override /lowlevel: gmm
dataset:
  n: 1000
  n_steps: 50
highlevel:
  epsilon: 0.001
  max_context: 2
lowlevel:
  n_components: 3
  allocation: fixed
  covariance: full
obs_noise: 0.1
