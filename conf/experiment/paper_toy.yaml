# @package _global_
# The paper's toy experiment: VOMP + 3 components per class against the naive GMM.
# python train.py experiment=paper_toy
defaults:
  - override /dataset: toy
  - override /highlevel: vomp
  - override /lowlevel: gmm_paper   # 3 full components per class, no pooling
dataset:
  n: 1000
  n_steps: 50
highlevel:
  epsilon: 0.001
  max_context: 2
obs_noise: 0.1
