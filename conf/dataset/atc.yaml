# ATC shopping-centre recordings (raw CSV: time s, person id, x/y/z mm, ...), the paper's
# recipe: region and five pillars of conf/scenes/atc.yaml, start and end within 2 m of the
# boundary, displacement and path length over 10 m, monotone progress, 5,538 / 1,000.
#   python train.py dataset=atc dataset.paths='[atc-20121024.csv,atc-20121028.csv]'
_target_: topotorch.data.atc.make_atc_dataset
defaults:
  - atc_schema
  - _self_
paths: ???                      # one CSV file or a list of them (the user's recordings)
scene: atc                      # packaged: the paper's ATC region and pillars
n_steps: 100
time_base: normalized
boundary_eps: 2.0
min_displacement: 10.0
min_path_length: 10.0
monotone: true
drop_empty: false
split:                          # the fields of one topotorch.data.splits.SplitSpec
  method: random                # per_class (with drop_empty=true) is the authors' code
  n_train: 5538
  n_test: 1000
  val_fraction: 0.1             # validation: this share of the training part (after the split)
  n_val: null                   # or this many tracks (overrides val_fraction)
seed: ${seed}
