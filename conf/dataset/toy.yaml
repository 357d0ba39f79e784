# The paper's synthetic dataset: grid shortest paths around two obstacles, classes (), (1), (1, 2).
_target_: topotorch.data.toy.make_toy_dataset
defaults:
  - toy_schema
  - _self_
n: 1000
seed: ${seed}
n_steps: 50
split:                # the fields of one topotorch.data.splits.SplitSpec
  test_fraction: 0.2
  val_fraction: 0.1   # validation: this share of the training part (after the split)
  n_val: null         # or this many tracks (overrides val_fraction)
