"""The ground floor every expert, the evaluation and the online predictor import: the
mixture types a fitted expert hands back (:class:`TrajectoryMixture`,
:class:`GridPosterior`), their sampler and the thread limits (torch's, BLAS's); and, in
:mod:`topotorch.distributions.conditioning`, the algebra of whole-trajectory Gaussians
conditioned on observed points, which the Gaussian mixture experts are built on.
Nothing here fits, and nothing here imports a floor above it."""

from topotorch.distributions.mixture import GridPosterior, TrajectoryMixture, sample_mixture
from topotorch.distributions.runtime import blas_threads, torch_threads

__all__ = [
    "GridPosterior", "TrajectoryMixture", "blas_threads", "sample_mixture", "torch_threads",
]
