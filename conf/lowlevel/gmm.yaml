# The GMM family (topotorch.lowlevel.adapted): one GMM shared by every track, MAP-adapted
# to each homotopy class. The relevance r (in tracks) says how far a class may move its
# means, weights and covariances away from the shared fit: r = 0 is each class's own
# adaptation, r = inf the shared fit itself, that is the naive GMM. r is chosen on
# validation, by how well the model predicts the unobserved points of the validation
# tracks and of training tracks held out of refits. lowlevel=adapted is the same config
# under its former name; lowlevel=per_class fits one GMM per class (everything chosen on
# validation), lowlevel=gmm_paper is the paper's per-class recipe exactly.
_target_: topotorch.lowlevel.adapted.AdaptedGMM
defaults:
  - gmm_schema
  # the shared fit is the naive GMM of baseline/naive_gmm (structure, trajectory basis
  # and pooling chosen on validation), and the naive baseline beside this expert is it
  - /baseline/naive_gmm@shared
  - _self_
n_components: 3            # per class: the shared fit has 3 x the number of classes (the paper's naive budget)
relevance: auto            # means and weights: auto | a number of tracks (.inf: the shared fit)
covariance_relevance: auto # covariances: auto | a number of tracks (.inf: the shared ones)
relevance_folds: 5         # auto relevances are scored on every training track too, held out of one of 5 refits (0: validation only)
n_jobs: -1                 # threads for those refits (-1: every core, at most one a fold); the result does not depend on it
