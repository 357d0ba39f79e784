# An ATC-like benchmark: seeded walkers crossing the ATC hall (conf/scenes/atc.yaml, five
# pillars), passing the pillars near their route left or right by a Markov chain.
_target_: topotorch.data.pillars.make_pillars_dataset
defaults:
  - pillars_schema
  - _self_
n: 1000
seed: ${seed}
n_steps: 100
persistence: 0.8      # probability of passing a pillar on the same side as the previous one
clearance: 1.2        # m kept from a pillar passed (jittered by a factor in [0.8, 1.2])
lateral_noise: 0.3    # m, s.d. of the smooth sideways wander
data_seed: null       # seeds the walkers alone (default: seed)
split:                # the fields of one topotorch.data.splits.SplitSpec
  test_fraction: 0.2
  n_train: null       # or: this many training tracks (the rest of the non-test ones unused)
  n_test: null        # or: this many test tracks (instead of test_fraction)
  test_seed: null     # seeds the test draw alone (default: one permutation by seed)
  val_fraction: 0.1   # validation: this share of the training part (after the split)
  n_val: null         # or this many tracks (overrides val_fraction)
time_base: normalized # the only one: n_steps points uniform in time over each track
