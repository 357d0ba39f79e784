# Each candidate expert is fitted with the same high level; the run keeps the one whose
# whole model predicts the validation tracks best (the mean log-likelihood of the
# unobserved points given the observed ones at 25 / 50 / 75% of T, one-SE rule, ties to
# the earlier candidate). metrics.json's chosen.lowlevel.candidate says which won and
# chosen.lowlevel.candidate_scores by how much; the naive GMM follows the chosen one.
# The candidates are the two GMM experts, gmm (the family, its relevance chosen on
# validation) and per_class (formerly adapted and gmm: the same experts, renamed).
_target_: topotorch.selection.ExpertChoice
defaults:
  - gmm@candidates.gmm               # the GMM family: one shared GMM, MAP-adapted to each class
  - per_class@candidates.per_class   # one GMM per class, everything chosen on validation
  - _self_
