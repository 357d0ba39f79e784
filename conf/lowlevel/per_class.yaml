# One scikit-learn GaussianMixture per homotopy class, conditioned on the observed points,
# its counts, structure, basis and pooling chosen on validation (lowlevel=gmm_paper pins
# the paper's settings; lowlevel=gmm is the GMM family, adapted from one shared fit).
_target_: topotorch.lowlevel.gmm.ClassGMM
defaults:
  - per_class_schema
  - _self_
n_components: 3
allocation: validation  # fixed | proportional | bic | validation: per-class counts greedily by how well each class's mixture predicts its validation tracks, up to max_components each, within total_components
covariance: auto        # full | diag | tied | spherical | shrunk | lowrank | auto: per class by how well it predicts the class's validation tracks (the naive GMM: its own, likewise)
basis: auto             # none | bspline | dct: fit each component over n_basis weights per axis (ProMP style), expanded to all steps; auto: the best of basis_candidates on validation
n_basis: auto           # basis functions per axis (bspline >= 4, dct >= 2, < T); auto: 6, 10 or 16 on validation; unused with basis none
min_class_size: 1       # every class is modelled (a one-track class gets its track and the pooled covariance); larger: smaller classes are skipped
pooling: shrink         # covariances shrunk toward the pooled within-component one by n_k / (n_k + kappa); none: the per-class fits as they are
pooling_kappa: auto     # tracks; auto: chosen on the validation split (0..300), 3 without one
obs_noise: ${obs_noise}
random_state: ${seed}
