# python evaluate.py run_dir=<run folder>   (or model_path=<file>; optionally dataset=<name>)
defaults:
  - evaluate_schema
  - optional dataset: null
  - _self_

run_dir: null
model_path: null
seed: 0
optimized_metric: methods.ours.ade.50%
evaluation:
  step_fraction: 0.05
  k: 5
  progress: true
  figures: true
  snapshot_index: 0
  snapshot_fractions: [0.1, 0.3, 0.5, 0.7, 0.9]

hydra:
  job:
    chdir: false
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
