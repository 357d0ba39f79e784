# @package _global_
# ETH / UCY leave-one-scene-out, the five folds as they are stored (Social-GAN's splits:
# <root>/<scene>/{train,val,test}/): each fold trains and validates on the other scenes'
# files and tests on the scene's own, windows of 8 observed and 12 predicted points at
# dt = 0.4 s (experiment=eth_ucy_8_12's protocol). The experts predict in each track's
# agent-centric frame (lowlevel=agent_centric, and the naive GMM in the same frame); the
# homotopy classes stay the world frame's (scene: null here, so one class: topology is
# inert; ours is the GMM family's one class MAP-adapted from the shared fit, the naive
# GMM beside it that shared fit). docs/eth_ucy.md has the table and its commands.
#   python train.py -m experiment=eth_ucy_loo
#   python -m topotorch.cli.aggregate multirun/eth_ucy_loo      # eth_ucy.md / .csv
# The data stays where it is: dataset.path=<root> or TOPOTORCH_ETH_UCY_ROOT points at it.
defaults:
  - eth_ucy_8_12
  - override /lowlevel: agent_centric
  - override /baseline@baseline.naive: naive_gmm_agent_centric
  - _self_
dataset:
  path: ${oc.env:TOPOTORCH_ETH_UCY_ROOT,../shared/data/eth_ucy}
  split:
    method: fold
    test_scene: hotel     # the fold of one run; the sweep runs all five
save_model: false
evaluation:
  figures: false
hydra:
  sweep:
    dir: multirun/eth_ucy_loo
  sweeper:
    params:
      dataset.split.test_scene: eth,hotel,univ,zara1,zara2
