# python train.py highlevel=vomp lowlevel=gmm [dataset=toy] [seed=0]
defaults:
  - train_schema
  - dataset: toy
  - highlevel: vomp
  - lowlevel: gmm
  - baseline@baseline.naive: naive_gmm
  - baseline@baseline.constant_velocity: constant_velocity
  - trainer: default
  - _self_
  - experiment: null
  - hparams_search: null   # toy_optuna | gc_optuna: an Optuna search (python train.py -m ...)

name: ${hydra:runtime.choices.highlevel}-${hydra:runtime.choices.lowlevel}
seed: 0
obs_noise: 0.1          # sigma^2 of the observation noise (m^2), in likelihood and conditioning
save_model: true
skip_completed: true   # rerunning a sweep into the same folder skips the runs that finished
optimized_metric: validation.methods.ours.ade.50%   # a path into metrics.json (validation split), returned to sweepers

evaluation:
  protocol: paper       # paper: all T points | future: the unobserved steps only (the field's)
  step_fraction: 0.05   # evaluate at every 5% of T ...
  t_obs: null           # ... or at these absolute observed counts, e.g. [8]
  k: 5                  # minADE_k / minFDE_k over the top-k components
  n_samples: 20         # minADE_N / minFDE_N over N coherent samples (0: off)
  n_resamples: 2000     # bootstrap resamples of the paired 95% confidence intervals
  cv_folds: null        # K: stratified K-fold cross-validation (every track tested once)
  topology_metrics: true  # obstacle_cut, class_accuracy
  progress: true        # progress bars (always off in multirun)
  figures: true
  score_test: true      # false (hparams_search): trials are scored on validation only
  snapshot_index: 0
  snapshot_fractions: [0.1, 0.3, 0.5, 0.7, 0.9]

hydra:
  help:  # --help: the real config groups (no *_schema node, no scenes/ folder)
    template: |
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${topotorch.config_groups:}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
  job:
    chdir: false
  run:
    dir: outputs/${hydra:runtime.choices.dataset}/${name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  callbacks:
    output_folder:  # a hydra.run.dir that is a file: one line, before Hydra's FileExistsError
      _target_: topotorch.pipeline.callbacks.TrainOutputFolderCheck  # and taken before Hydra writes
    sweep_summary:
      _target_: topotorch.pipeline.callbacks.SweepSummary
