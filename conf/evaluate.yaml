# python evaluate.py run_dir=<run folder>   (or model_path=<file>; optionally dataset=<name>)
defaults:
  - evaluate_schema
  - optional dataset: null
  - _self_

run_dir: null
model_path: null
seed: 0
optimized_metric: validation.methods.ours.ade.50%
evaluation:
  protocol: paper
  step_fraction: 0.05
  t_obs: null
  k: 5
  n_samples: 20
  n_resamples: 2000
  cv_folds: null
  topology_metrics: true
  progress: true
  figures: true
  snapshot_index: 0
  snapshot_fractions: [0.1, 0.3, 0.5, 0.7, 0.9]

hydra:
  help:  # --help: the real config groups (no *_schema node, no scenes/ folder)
    template: |
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${topotorch.config_groups:dataset}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
  job:
    chdir: false
  callbacks:
    output_folder:  # a hydra.run.dir that is a file: one line, before Hydra's FileExistsError
      _target_: topotorch.pipeline.callbacks.EvaluateOutputFolderCheck  # and taken before Hydra writes
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
