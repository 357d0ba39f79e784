# The paper's baseline: one GaussianMixture over all tracks, no topology. Its
# n_components is always set to the fitted expert's total (with a ClassGMM it
# also copies the expert's covariance settings and its basis).
defaults:
  - naive_gmm_schema
  - _self_
obs_noise: ${obs_noise}
random_state: ${seed}
