# @package _global_
# Hyperparameter search on the toy data with Optuna (pip install ".[sweep]"):
#   python train.py -m hparams_search=toy_optuna            # 10 trials, a few minutes
#   python train.py -m hparams_search=toy_optuna hydra.sweeper.n_trials=30 seed=1
# Every trial is scored on the validation split only (evaluation.score_test=false) and
# returns optimized_metric, which Optuna minimises. After the search the best trial's
# config is written as <sweep>/experiment/best.yaml and run once more, on the test split
# (<sweep>/best/, summarised in <sweep>/best_trial.md):
#   python train.py --config-dir <sweep> experiment=best      # the same run again
defaults:
  - override /lowlevel: per_class   # the search space is the per-class GMM's
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

optimized_metric: validation.methods.ours.ade.50%   # lower is better; never a test figure

evaluation:
  score_test: false   # trials choose on validation; the best is tested once, afterwards
  figures: false
  n_samples: 0        # minADE_N sampling: not what the search optimises
  n_resamples: 200    # the trials' CIs are not reported
save_model: false

lowlevel:             # one basis per trial: the search explores, the fit does not
  basis: bspline
  n_basis: 10

hydra:
  mode: MULTIRUN
  sweep:
    dir: multirun/toy_optuna/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    direction: minimize
    study_name: toy_optuna
    storage: null
    n_trials: 10
    n_jobs: 1
    sampler:
      seed: ${seed}
    params:
      highlevel.epsilon: tag(log, interval(0.0001, 0.1))
      highlevel.max_context: range(1, 4)
      lowlevel.n_components: range(1, 6)
      lowlevel.pooling_kappa: choice(auto, 0.0, 3.0, 30.0)
  callbacks:
    best_trial:
      _target_: topotorch.pipeline.callbacks.BestTrial
