# Your own recordings: a CSV of (time s, agent id, x m, y m) rows and a scene YAML.
#   python train.py dataset=csv dataset.path=tracks.csv dataset.scene=my_scene.yaml
# Columns are indices or header names; scale converts units to metres (0.001 for mm).
_target_: topotorch.data.csv.make_csv_dataset
defaults:
  - csv_schema
  - _self_
path: ???                       # a CSV file or a list of them
scene: ???                      # a scene YAML (region boundary, obstacles, rays)
time: 0
agent: 1
x: 2
y: 3
delimiter: auto
header: null                    # null: detect a header row
scale: 1.0
n_steps: 100
time_base: normalized           # normalized | index | fixed_rate (every dt s)
dt: 0.4
crop: longest_run               # longest_run | drop | null
max_gap: null
filters: scene                  # scene: no start/end assumption, lengths scaled to the region | paper: the paper's ATC filters | none
boundary_eps: auto              # metres from the region boundary at both ends; auto: the preset's (scene: off); null: off
min_displacement: auto          # start-to-end metres; auto: the preset's (scene: 10% of the region's diagonal); null: off
min_path_length: auto           # metres walked; auto: the preset's (scene: 20% of the region's diagonal); null: off
monotone: auto                  # no step against the start-to-end direction; auto: the preset's (scene: off)
avoid_obstacles: false
drop_empty: false
split:                          # the fields of one topotorch.data.splits.SplitSpec
  method: random                # random | per_class
  n_train: null                 # null: all the rest
  n_test: null                  # null: test_fraction of the tracks
  test_fraction: 0.2
  test_seed: null               # an int fixes the test set whatever seed and n_train are
  val_fraction: 0.1             # validation: this share of the training part (after the split)
  n_val: null                   # or this many tracks (overrides val_fraction)
  min_class_train: 100          # per_class: classes with fewer training tracks are dropped
  train_fraction: 0.8           # per_class: the share of each class that trains
seed: ${seed}
