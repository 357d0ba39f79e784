# Per-class mixtures MAP-adapted from one shared GMM (topotorch.lowlevel.adapted):
# every track shapes the shared fit; each class moves its means, weights and
# covariances away from it as far as its tracks allow (relevance factors in
# tracks, chosen by how well the model predicts the unobserved points of the
# validation tracks and of training tracks held out of refits; inf is the naive
# GMM itself, 0 the class's own fit).
_target_: topotorch.lowlevel.adapted.AdaptedGMM
defaults:
  - adapted_schema
  # the shared fit is the naive GMM of baseline/naive_gmm (structure, trajectory basis
  # and pooling chosen on validation), and the naive baseline beside this expert is it
  - /baseline/naive_gmm@shared
  - _self_
n_components: 3            # per class: the shared fit has 3 x the number of classes (the paper's naive budget)
relevance: auto            # means and weights: auto | a number of tracks (.inf: the shared fit)
covariance_relevance: auto # covariances: auto | a number of tracks (.inf: the shared ones)
relevance_folds: 5         # auto relevances are scored on every training track too, held out of one of 5 refits (0: validation only)
