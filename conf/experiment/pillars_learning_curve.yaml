# @package _global_
# The learning curve on the pillars hall (dataset=pillars: five small pillars, many
# classes, sides drawn from a Markov chain), as experiment=gc_learning_curve does it on
# Grand Central.
#   python train.py -m experiment=pillars_learning_curve
#   python -m topotorch.cli.aggregate multirun/pillars_learning_curve
# One hall of 3,500 walkers (data_seed) and one test set of 1,000 of them (test_seed) for
# every run; the seed draws the training tracks (10% of them for validation) and seeds
# the fits. 7 sizes x 5 seeds x 2 recipes = 70 runs.
defaults:
  - override /dataset: pillars
  - override /highlevel: vomp
  - override /lowlevel: gmm
dataset:
  n: 3500
  data_seed: 0
  split:
    n_test: 1000
    n_train: 2500
    test_seed: 0
save_model: false
evaluation:
  step_fraction: 0.25   # 25 / 50 / 75 / 100% of T
  n_samples: 0          # best-of-N off: the curve reads ADE, AMD and NLL
  figures: false
hydra:
  sweep:
    dir: multirun/pillars_learning_curve
  sweeper:
    params:
      +recipe: paper,library
      dataset.split.n_train: 30,60,120,250,500,1000,2500
      seed: 0,1,2,3,4
