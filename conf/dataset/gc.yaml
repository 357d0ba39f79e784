# Grand Central Station concourse pedestrians (OpenTraj layout), the paper's recipe:
# boundary-to-boundary tracks, 100 points uniform in time, 5,538 train / 1,000 test.
# The data stays where it is: root=<path> or TOPOTORCH_GC_ROOT points at it.
_target_: topotorch.data.gc.make_gc_dataset
defaults:
  - gc_schema
  - _self_
root: ${oc.env:TOPOTORCH_GC_ROOT,../shared/data/gc}
scene: gc                       # the booth as obstacle 1; a packaged scene (gc, gc_left, gc_down) or a path
n_steps: 100
time_base: normalized           # normalized | index | fixed_rate
boundary_eps: 2.5
min_displacement: 10.0
min_path_length: 10.0
monotone: false
drop_empty: false
split:                          # the fields of one topotorch.data.splits.SplitSpec
  method: random                # random (n_train / n_test) | per_class (the authors' caps)
  n_train: 5538
  n_test: 1000
  test_seed: null               # an int fixes the test set whatever seed and n_train are
  val_fraction: 0.1             # validation: this share of the training part (after the split)
  n_val: null                   # or this many tracks (overrides val_fraction)
limit: null                     # read only the first files (quick looks, tests)
seed: ${seed}
