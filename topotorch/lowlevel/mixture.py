"""TrajectoryMixture: a batched Gaussian mixture over whole trajectories."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch.distributions import (
    Categorical,
    Independent,
    MixtureSameFamily,
    MultivariateNormal,
)

from topotorch.topology.words import Word


@dataclass
class TrajectoryMixture:
    """B queries, K components each, over trajectories of T points in the plane.

    Attributes:
        log_weights: (B, K) log mixture weights; each row log-sums to 0.
        means: (B, K, T, 2) component mean trajectories.
        covs: (B, K, T, 2, 2) per-step covariance blocks (the marginal of each
            step; cross-step correlations are not kept here).
        component_class: (K,) index into ``classes`` of each component's
            homotopy class, -1 where a component has no class (naive GMM).
        classes: the words that ``component_class`` indexes.
    """

    log_weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    component_class: np.ndarray
    classes: list[Word] = field(default_factory=list)

    @property
    def weights(self) -> np.ndarray:
        return np.exp(self.log_weights)

    @property
    def batch_size(self) -> int:
        return self.log_weights.shape[0]

    @property
    def n_components(self) -> int:
        return self.log_weights.shape[1]

    @property
    def n_steps(self) -> int:
        return self.means.shape[2]

    def top_component(self) -> np.ndarray:
        """(B,) index of the highest-weight component of each query."""
        return np.argmax(self.log_weights, axis=1)

    def class_log_probs(self) -> np.ndarray:
        """(B, len(classes)) log P(class) summed over each class's components."""
        out = np.full((self.batch_size, len(self.classes)), -np.inf)
        for c in range(len(self.classes)):
            sel = self.component_class == c
            if sel.any():
                out[:, c] = np.logaddexp.reduce(self.log_weights[:, sel], axis=1)
        return out

    def to_distribution(self) -> MixtureSameFamily:
        """Per-query mixture over (T, 2) trajectories with independent steps.

        ``log_prob(x)`` of an x of shape (B, T, 2) is the joint log-density
        under per-step independence within each component; use
        :meth:`step_distribution` for per-step log-likelihoods.
        """
        mix = Categorical(logits=torch.as_tensor(self.log_weights))
        comp = Independent(
            MultivariateNormal(
                torch.as_tensor(self.means), covariance_matrix=torch.as_tensor(self.covs)
            ),
            1,
        )
        return MixtureSameFamily(mix, comp)

    def step_distribution(self) -> MixtureSameFamily:
        """Batch (B, T) of 2-D mixtures: the marginal of each step."""
        logits = torch.as_tensor(self.log_weights)[:, None, :].expand(-1, self.n_steps, -1)
        means = torch.as_tensor(self.means).permute(0, 2, 1, 3)
        covs = torch.as_tensor(self.covs).permute(0, 2, 1, 3, 4)
        return MixtureSameFamily(
            Categorical(logits=logits), MultivariateNormal(means, covariance_matrix=covs)
        )

    def sample(self, n: int, seed: int | None = None) -> np.ndarray:
        """(n, B, T, 2) samples (steps independent within a component)."""
        gen = torch.Generator().manual_seed(0 if seed is None else int(seed))
        comp = torch.multinomial(
            torch.as_tensor(self.weights), n, replacement=True, generator=gen
        ).T  # (n, B)
        chol = torch.linalg.cholesky(torch.as_tensor(self.covs))  # (B, K, T, 2, 2)
        b = torch.arange(self.batch_size)
        mu = torch.as_tensor(self.means)[b[None, :], comp]  # (n, B, T, 2)
        lt = chol[b[None, :], comp]
        eps = torch.randn(mu.shape, generator=gen, dtype=mu.dtype)
        return (mu + (lt @ eps[..., None])[..., 0]).numpy()
