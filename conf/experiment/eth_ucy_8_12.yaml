# @package _global_
# The field's ETH / UCY protocol: windows of 8 observed (3.2 s) and 12 predicted (4.8 s)
# annotations at dt = 0.4 s, cut by Social-GAN's rules (dataset=eth_ucy), scored under the
# future protocol at t_obs = 8: mean and median ADE / FDE over the pedestrian-windows,
# per-agent minADE_20 / minFDE_20, paired bootstrap CIs resampling pedestrians. The
# constant-velocity and Linear baselines are scored beside ours on the same test windows.
#   python train.py experiment=eth_ucy_8_12 dataset.path=seq_hotel/obsmat.txt        # split in time
#   python train.py experiment=eth_ucy_8_12 'dataset.path=[...five scene files...]' dataset.split.test_scene=hotel
# Under leave-one-scene-out only the baselines' rows compare with published tables: ours
# is fitted in absolute coordinates, its classes are one scene's (docs/eth_ucy.md).
defaults:
  - /baseline@baseline.linear: linear
  - override /dataset: eth_ucy
dataset:
  obs_len: 8
  pred_len: 12
  min_peds: 2
evaluation:
  protocol: future
  t_obs: ['${dataset.obs_len}']
  n_samples: 20
optimized_metric: validation.methods.ours.ade.t=${dataset.obs_len}
