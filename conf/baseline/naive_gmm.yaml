# The paper's baseline: one GaussianMixture over all tracks, no topology. Its
# n_components is always set to the fitted expert's total (with a ClassGMM it
# also copies the expert's covariance, basis and pooling settings; with another expert,
# these below: each chosen on the validation split by how well the baseline predicts
# the validation tracks' unobserved points from their observed ones).
_target_: topotorch.lowlevel.gmm.NaiveGMM
defaults:
  - naive_gmm_schema
  - _self_
covariance: auto
basis: auto
n_basis: auto
obs_noise: ${obs_noise}
random_state: ${seed}
n_jobs: -1            # threads for the candidate structures' fits (-1: every core); the result does not depend on it
