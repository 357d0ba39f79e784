# @package _global_
# Hyperparameter search on Grand Central with Optuna (pip install ".[sweep]"):
#   python train.py -m hparams_search=gc_optuna dataset.root=<the GC folder>
# As toy_optuna: trials are scored on the validation split only; the best trial's config
# becomes <sweep>/experiment/best.yaml and is run once more, on the test split.
# A trial fits in about 2-3 minutes on two cores: 30 trials take an hour or more.
defaults:
  - override /dataset: gc
  - override /lowlevel: per_class   # the search space is the per-class GMM's
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

optimized_metric: validation.methods.ours.ade.50%

evaluation:
  score_test: false
  figures: false
  n_samples: 0
  n_resamples: 200
save_model: false

hydra:
  mode: MULTIRUN
  sweep:
    dir: multirun/gc_optuna/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    direction: minimize
    study_name: gc_optuna
    storage: null
    n_trials: 30
    n_jobs: 1
    sampler:
      seed: ${seed}
    params:
      highlevel.epsilon: tag(log, interval(0.0001, 0.1))
      highlevel.max_context: range(1, 4)
      lowlevel.n_components: range(2, 10)
      lowlevel.basis: choice(none, bspline)
      lowlevel.pooling_kappa: choice(auto, 0.0, 3.0, 30.0, 300.0)
      lowlevel.class_weighting: choice(joint, paper)
  callbacks:
    best_trial:
      _target_: topotorch.pipeline.callbacks.BestTrial
