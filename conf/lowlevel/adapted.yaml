# Per-class mixtures MAP-adapted from one shared GMM (topotorch.lowlevel.adapted):
# every track shapes the shared fit; each class moves its means, weights and
# covariances away from it as far as its tracks allow (relevance factors in
# tracks, chosen by how well the model predicts the unobserved points of the
# validation tracks and of training tracks held out of refits; inf is the naive
# GMM itself, 0 the class's own fit).
_target_: topotorch.lowlevel.adapted.AdaptedGMM
defaults:
  - adapted_schema
  - _self_
n_components: 3            # per class: the shared fit has 3 x the number of classes (the paper's naive budget)
relevance: auto            # means and weights: auto | a number of tracks (.inf: the shared fit)
covariance_relevance: auto # covariances: auto | a number of tracks (.inf: the shared ones)
relevance_folds: 5         # auto relevances are scored on every training track too, held out of one of 5 refits (0: validation only)
covariance: auto           # the shared fit's settings are the naive GMM's (baseline/naive_gmm):
basis: auto                # structure, trajectory basis and pooling chosen on validation
n_basis: auto
pooling: shrink
obs_noise: ${obs_noise}
random_state: ${seed}
