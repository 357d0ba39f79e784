# An alias: lowlevel=adapted is lowlevel=gmm (conf/lowlevel/gmm.yaml), the GMM family
# MAP-adapted from one shared fit, under the name it had before it became the GMM expert.
_target_: topotorch.lowlevel.adapted.AdaptedGMM
defaults:
  - gmm
  - _self_
