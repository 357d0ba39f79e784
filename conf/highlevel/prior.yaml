# The ablation floor: P(h | p) proportional to the training frequency of each full
# signature compatible with p; no sequence model (topotorch.highlevel.prior).
_target_: topotorch.highlevel.prior.FrequencyPrior
defaults:
  - prior_schema
  - _self_
k: 0.0   # add-k pseudo-count per candidate
