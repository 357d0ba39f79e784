# @package _global_
# The learning curve on Grand Central: how the topology-informed model's paired
# improvement over the naive GMM changes with the number of training tracks.
#   python train.py -m experiment=gc_learning_curve
#   python -m topotorch.cli.aggregate multirun/gc_learning_curve   # learning_curve.md/.csv/.png
# Every run scores the same 1,000 test tracks (test_seed fixes them, drawn first); the
# seed draws the training tracks (10% of them carved out for validation) and seeds the
# fits. Two recipes: the paper's low level pinned (conf/recipe/paper.yaml) and the
# library's defaults (conf/recipe/library.yaml). The ray, the high level and sigma^2 are
# the paper's (experiment=gc_paper). 8 sizes x 5 seeds x 2 recipes = 80 runs.
defaults:
  - override /dataset: gc
  - override /highlevel: vomp
  - override /lowlevel: gmm
dataset:
  scene: gc
  n_steps: 100
  time_base: normalized
  split:
    n_train: 5538
    n_test: 1000
    test_seed: 0
obs_noise: 0.1
save_model: false
evaluation:
  step_fraction: 0.25   # 25 / 50 / 75 / 100% of T
  n_samples: 0          # best-of-N off: the curve reads ADE, AMD and NLL
  figures: false
hydra:
  sweep:
    dir: multirun/gc_learning_curve
  sweeper:
    params:
      +recipe: paper,library
      dataset.split.n_train: 30,60,120,250,500,1000,2500,5538
      seed: 0,1,2,3,4
