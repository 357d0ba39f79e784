"""Incremental conditioning of a Gaussian mixture expert on a growing prefix.

What ``ClassGMM.tracker()`` and ``NaiveGMM.tracker()`` return: each new point extends the
whitened residual z = L^{-1}(y - M) by one 2-vector, by forward substitution against
one block row of the Cholesky factor L computed at fit time (O(K T)), and updates the
running sum that gives the conditional means (O(K T)); the per-step covariance
blocks of every horizon come from the expert's precomputed tables. The result is the
mixture ``expert.posterior`` gives for the same prefix, to round-off.
"""

from __future__ import annotations

import math

import numpy as np

from topotorch.distributions import TrajectoryMixture
from topotorch.lowlevel.base import ExpertTracker

__all__ = ["GaussianTracker"]

_LOG_2PI = math.log(2.0 * math.pi)
_CACHE_KEYS = 4096  # partials whose component prior is kept


class GaussianTracker(ExpertTracker):
    """Incremental conditioning of a ClassGMM/NaiveGMM on a growing prefix.

    Arrays are stored entry-major, (2T, K), so that the observed block is a leading,
    contiguous slice. ``pt[s, a]`` (2T, K) holds row 2s+a of L^{-1} up to the
    diagonal (the whitening of the new entry) and column 2s+a of L below it (its
    contribution to the conditional means of later steps): one table serves both.

    Parameters
    ----------
    expert : ClassGMM, NaiveGMM or AdaptedGMM
        The fitted expert, whose weighting rules (``component_log_prior``,
        ``combine_log_weights``) the tracker applies, as its batch posterior does.
    tab : dict
        The fit-time arrays of the expert's conditioning engine (``means``, ``chol``,
        ``pt``, ``logdet_cum``, ``cov_table``, ``obs_noise``), the same ones its batch
        posterior reads; ``expert.tracker()`` passes them.
    """

    def __init__(self, expert, tab: dict):
        self.expert = expert
        self._comp_prior: dict = {}
        k, t = tab["means"].shape[0], tab["means"].shape[1] // 2
        self.k, self.dim, self.n_steps = k, 2 * t, t
        self.m = np.ascontiguousarray(tab["means"].T)  # (2T, K)
        self.pt = np.ascontiguousarray(np.moveaxis(tab["pt"], 0, -1))  # (T, 2, 2T, K)
        self.diag = np.ascontiguousarray(np.diagonal(tab["chol"], axis1=1, axis2=2).T)
        self.logdet_cum, self.cov_table = tab["logdet_cum"], tab["cov_table"]
        self.noise = tab["obs_noise"]
        self.r = np.zeros((self.dim, k))
        self.z = np.zeros((self.dim, k))
        # r - diag(L) z on observed entries: the part of the running sum that is not
        # the observed-step posterior correction
        self.offset = np.zeros((self.dim, k))
        self.running = np.zeros((self.dim, k))
        self.y = np.zeros(self.dim)
        self._tmp = np.empty((self.dim, k))  # scratch: no large allocation per update
        self.reset()

    def reset(self) -> None:
        self.t = 0
        self.running[:] = 0.0
        self.zz = np.zeros(self.k)

    def posterior(self, class_probs, candidates, key=None) -> TrajectoryMixture:
        """The mixture given the points so far; the component prior is cached by ``key``."""
        comp = self._comp_prior.get(key) if key is not None else None
        if comp is None:
            comp = self.expert.component_log_prior(np.asarray(class_probs)[None], candidates)[0]
            if key is not None:
                if len(self._comp_prior) >= _CACHE_KEYS:
                    self._comp_prior.clear()
                self._comp_prior[key] = comp
        # the expert's own rule (its class_weighting), as in the batch posterior
        log_w = self.expert.combine_log_weights(comp, self.log_likelihood())
        return TrajectoryMixture(
            log_weights=log_w[None],
            means=self.means()[None],
            covs=self.covs()[None].copy(),
            component_class=self.expert.component_class_.copy(),
            classes=list(self.expert.classes_),
        )

    def add(self, point: np.ndarray) -> None:
        """Observe the next step: one 2-vector block of z = L^{-1}(y - M), O(K T)."""
        s, o = self.t, 2 * self.t
        pt = self.pt[s]
        r = self.r[o : o + 2]
        np.subtract(point[:, None], self.m[o : o + 2], out=r)
        z0 = np.einsum("ik,ik->k", pt[0, : o + 1], self.r[: o + 1])
        z1 = np.einsum("ik,ik->k", pt[1, : o + 2], self.r[: o + 2])
        zb = self.z[o : o + 2]
        zb[0], zb[1] = z0, z1
        np.subtract(r, self.diag[o : o + 2] * zb, out=self.offset[o : o + 2])
        self.zz = self.zz + (z0 * z0 + z1 * z1)
        tmp = self._tmp
        np.multiply(pt[0], z0, out=tmp)
        self.running += tmp
        np.multiply(pt[1], z1, out=tmp)
        self.running += tmp
        self.y[o : o + 2] = point
        self.t += 1

    def log_likelihood(self) -> np.ndarray:
        """(K,) log N(Y_o | M_o, Sigma_oo + sigma^2 I) of the prefix under each component."""
        t = self.t
        return -0.5 * self.zz - self.logdet_cum[:, t] - t * _LOG_2PI

    def means(self) -> np.ndarray:
        """(K, T, 2) conditional means; observed steps: the noise-free posterior."""
        o = 2 * self.t
        work = self._tmp
        np.add(self.running[o:], self.m[o:], out=work[o:])
        if o:
            obs = work[:o]
            np.subtract(self.running[:o], self.offset[:o], out=obs)
            obs *= -self.noise
            obs += self.y[:o, None]
        out = np.empty((self.k, self.dim))
        np.copyto(out, work.T)
        return out.reshape(self.k, self.n_steps, 2)

    def covs(self) -> np.ndarray:
        return self.cov_table[:, self.t]
