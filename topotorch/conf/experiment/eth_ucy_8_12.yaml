# @package _global_
# The field's ETH / UCY protocol: 8 observed steps (3.2 s), 12 predicted (4.8 s), at the
# annotation rate (dt = 0.4 s), scored on the unobserved steps only (the future protocol
# of "Honest evaluation"). Each pedestrian contributes its first 20 steps; one shorter is
# scored on the steps it has.
#   python train.py experiment=eth_ucy_8_12 dataset.path=seq_eth/obsmat.txt dataset.scene=eth.yaml
defaults:
  - override /dataset: eth_ucy
dataset:
  n_steps: 20
  time_base: fixed_rate
  dt: 0.4
evaluation:
  protocol: future
  t_obs: [8]
