# One scikit-learn GaussianMixture per homotopy class, conditioned on the observed points.
defaults:
  - gmm_schema
  - _self_
n_components: 3
allocation: fixed       # fixed | proportional | bic
covariance: full        # full | diag | tied | spherical | shrunk | lowrank | auto
obs_noise: ${obs_noise}
random_state: ${seed}
