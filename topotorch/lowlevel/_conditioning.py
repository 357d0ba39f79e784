"""The all-horizon conditioning engine of the Gaussian mixture experts.

A trajectory of T points is the time-major vector x = [x1, y1, x2, y2, ...]
of D = 2T entries, so an observed prefix of t points is the leading 2t block.
Each component k is N(M_k, Sigma_k); observations are Y_o = X_o + e with
e ~ N(0, sigma^2 I). With L the Cholesky factor of Sigma + sigma^2 I and the
whitened residual z = L^{-1}(y - M) (whose first 2t entries are the whitened
residual of the t-point prefix), every horizon t follows from one triangular
solve per component and query:

- log N(Y_o | M_o, Sigma_oo + sigma^2 I): cumulative sums of z^2 and log diag L;
- unobserved steps u: E[X_u | Y_o] = M_u + L_uo z_o and
  Cov = Sigma_uu - L_uo L_uo^T (per-step 2x2 blocks, the same for every query);
- observed steps o (the posterior of the noise-free X_o given Y_o):
  E[X_o | Y_o] = Y_o - sigma^2 L_oo^{-T} z_o and Cov = sigma^2 I - sigma^4 (L_oo L_oo^T)^{-1}.

The leading 2t block of L^{-1} is the inverse of the leading block of L, so
the observed-step terms are partial sums too. L^{-1} (the whitening operator,
one triangular solve against the identity per component) is formed once at
fit time; the covariance itself is never inverted.

Component weights are w_k P(h | p) N(Y_o | M_o, Sigma_oo + sigma^2 I),
normalised in log space. A class with P(h | p) = 0 keeps its components with
log weight -inf (weight exactly 0); nothing else is ever -inf, NaN or inf.
"""

from __future__ import annotations

import hashlib
import logging
import math
import weakref
from collections import OrderedDict
from collections.abc import Sequence
from numbers import Integral, Real
from typing import ClassVar

import numpy as np
import torch
from scipy.linalg import cholesky, solve_triangular
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted

from topotorch._params import Array
from topotorch.distributions import GridPosterior, TrajectoryMixture, blas_threads, torch_threads
from topotorch.errors import ConfigError, DataError, ModelFileError
from topotorch.io import DERIVED
from topotorch.lowlevel.base import LowLevelExpert
from topotorch.lowlevel.covariance import (
    robust_cholesky,
)
from topotorch.lowlevel.gaussian_tracker import GaussianTracker
from topotorch.lowlevel.weighting import combine_log_weights
from topotorch.topology.words import Word, reduce

__all__: list[str] = []

log = logging.getLogger("topotorch.lowlevel.gmm")

_LOG_2PI = math.log(2.0 * math.pi)
# future_scale_tril factors kept per fitted model (K * Du^2 floats each), outside the
# model's __dict__ so that they never reach a model file
_FACTOR_CACHE = 4
_FACTORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _floor_blocks(c: np.ndarray, floor: float) -> np.ndarray:
    """Keep 2x2 blocks symmetric positive definite against rounding."""
    a = np.maximum(c[..., 0, 0], floor)
    d = np.maximum(c[..., 1, 1], floor)
    lim = np.sqrt(a * d) * (1.0 - 1e-9)
    b = np.clip(0.5 * (c[..., 0, 1] + c[..., 1, 0]), -lim, lim)
    return np.stack([np.stack([a, b], -1), np.stack([b, d], -1)], -2)


def _same_covariance_groups(covs: np.ndarray) -> np.ndarray:
    """(K,) one label for all when every covariance is the same (a tied fit), else each
    component its own."""
    k = len(covs)
    if k > 1 and all(np.array_equal(covs[0], covs[c]) for c in range(1, k)):
        return np.zeros(k, dtype=np.int64)
    return np.arange(k)


# a log weight: a probability's log, -inf a zero weight
LOG_PROBABILITY = Interval(Real, None, 0, closed="both")


class _ConditionedGaussianMixture(LowLevelExpert):
    """Conditioning shared by ClassGMM and NaiveGMM; subclasses fill the component arrays."""

    # the learned state a model file restores, checked by topotorch.io at load: K
    # components over D = 2T coordinates; what the factors give is rebuilt, not read
    _state_dims: ClassVar[dict] = {"T": "n_steps_", "K": "n_components_", "C": "classes_"}
    _state_constraints: ClassVar[dict] = {
        "n_steps_": [Interval(Integral, 2, None, closed="left")],
        "n_components_": [Interval(Integral, 1, None, closed="left")],
        "classes_": [list],
        "means_": [Array("f", ("K", "2T"))],
        "covariances_": [Array("f", ("K", "2T", "2T"))],
        "chol_": [Array("f", ("K", "2T", "2T"), lower_factor=True)],
        # -1: a component of no class (the naive mixture's, the adapted expert's pool)
        "component_class_": [Array("i", ("K",), Interval(Integral, -1, None, closed="left"),
                                   below="C")],
        "component_log_weights_": [Array("f", ("K",), LOG_PROBABILITY, any_finite=True)],
        **dict.fromkeys(("_diag", "_logdet_cum", "_logdet_cum_cache", "_factor_rows", "_pt",
                         "_pt_cache", "_cov_table", "_cov_table_cache"), DERIVED),
    }

    # -- set up after fit -----------------------------------------------------------

    def _check_fitted(self) -> None:
        check_is_fitted(self, "chol_", msg="%(name)s is not fitted: call fit(X, words) first")

    @staticmethod
    def _check_X(X: np.ndarray, what: str = "X") -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[-1] != 2 or X.shape[1] < 2:
            raise DataError(f"{what} must have shape (N, T >= 2, 2), got {X.shape}")
        bad = np.flatnonzero(~np.isfinite(X).all(axis=(1, 2)))
        if bad.size:
            raise DataError(f"{what} has non-finite points in trajectories {bad[:10].tolist()}")
        return X

    @staticmethod
    def _cholesky(covs: np.ndarray, noise: float) -> np.ndarray:
        """L of every Sigma_k + sigma^2 I, (K, D, D), batched; a ConfigError names the
        first component that is not positive definite."""
        k, dim, _ = covs.shape
        eye = np.eye(dim)
        try:
            return np.linalg.cholesky(covs + noise * eye)
        except np.linalg.LinAlgError:
            for c in range(k):  # name the first component that fails
                try:
                    cholesky(covs[c] + noise * eye, lower=True)
                except np.linalg.LinAlgError as err:
                    raise ConfigError(
                        f"component {c}: Sigma + sigma^2 I is not positive definite"
                    ) from err
            raise

    @staticmethod
    def _inverse_factors(chol: np.ndarray) -> np.ndarray:
        """L^{-1} of every lower factor of ``chol`` (K, D, D), batched."""
        k, dim, _ = chol.shape
        eye = torch.from_numpy(np.eye(dim)).expand(k, dim, dim)
        with torch_threads(1):  # many small solves: a second thread only waits for a core
            return torch.linalg.solve_triangular(torch.from_numpy(chol), eye,
                                                 upper=False).numpy()

    def _set_components(self, means: np.ndarray, covs: np.ndarray,
                        chol: np.ndarray | None = None,
                        factor_groups: np.ndarray | None = None) -> None:
        """Cholesky factors of Sigma + sigma^2 I and the tables every horizon uses.

        ``chol``: the lower factors of ``covs`` + sigma^2 I already at hand (components
        that share a covariance share its factor), instead of factorising again.
        ``factor_groups`` (K,): components with one label have one covariance (a
        shared component's class copies), so that one triangular solve whitens the
        queries for all of them; None: every covariance the same (a tied fit) or each
        its own.
        """
        noise = float(self.obs_noise)
        if not noise > 0:
            raise ConfigError(f"obs_noise (sigma^2, m^2) must be > 0, got {self.obs_noise}")
        k, dim = means.shape
        t = dim // 2
        chol = self._cholesky(covs, noise) if chol is None else chol
        groups = _same_covariance_groups(covs) if factor_groups is None else factor_groups
        self._factor_rows = [np.flatnonzero(groups == g) for g in np.unique(groups)]
        self.means_ = means
        self.covariances_ = covs
        self.chol_ = chol
        self.n_steps_ = t
        self._logdet_cum_cache = None
        # built on first use: a choice by prediction sets the components many times
        # and scores likelihoods, which read only L, never L^{-1} or the per-step blocks
        self._pt_cache = None
        self._cov_table_cache = None
        _FACTORS[self] = OrderedDict()  # a new fit: forget the old factors

    @property
    def _diag(self) -> np.ndarray:
        """(K, D) the diagonals of the stored factors (a view)."""
        return np.diagonal(self.chol_, axis1=1, axis2=2)

    @property
    def _logdet_cum(self) -> np.ndarray:
        """(K, T+1) log det of each prefix block of L, from the stored factors on first
        use (a model file's own is never read)."""
        table = self.__dict__.get("_logdet_cum_cache")
        if table is None:
            k, dim, _ = self.chol_.shape
            with np.errstate(divide="ignore"):
                steps = np.log(self._diag).reshape(k, dim // 2, 2).sum(-1)
            table = np.concatenate([np.zeros((k, 1)), np.cumsum(steps, axis=1)], axis=1)
            bad = np.flatnonzero(~np.isfinite(table[:, -1]))
            if bad.size:  # the model's covariance, not the queries: say so
                raise ModelFileError(
                    f"{type(self).__name__}: chol_, the Cholesky factors of Sigma + sigma^2 I, "
                    f"of components {bad[:10].tolist()} have zero or non-finite diagonals: "
                    "the model is damaged; refit it or restore its file")
            self._logdet_cum_cache = table
        return table

    @property
    def _pt(self) -> np.ndarray:
        """(K, T, 2, 2T): ``[k, j, i]`` holds L[i, j] where j < i (the unobserved means)
        and L^{-1}[j, i] where j >= i (the observed posterior), so one cumulative sum
        serves both; built from the stored factors on first use."""
        pt = self.__dict__.get("_pt_cache")  # a model file's own is never read
        if pt is None:
            chol = self.chol_
            k, dim, _ = chol.shape
            linv = self._inverse_factors(chol)
            pt = (np.triu(np.swapaxes(chol, 1, 2), 1) + np.tril(linv)).reshape(
                k, self.n_steps_, 2, dim)
            self._pt_cache = pt
        return pt

    @property
    def _cov_table(self) -> np.ndarray:
        """(K, T+1, T, 2, 2) per-step covariance blocks at every horizon
        (:meth:`_step_cov_table`), built from the stored factors on first use."""
        table = self.__dict__.get("_cov_table_cache")  # a model file's own is never read
        if table is None:
            k, dim = self.means_.shape
            linv = np.tril(self._pt.reshape(k, dim, dim))  # _pt holds L^{-1} on and below
            table = self._step_cov_table(self.chol_, linv, self.covariances_,
                                         float(self.obs_noise))
            self._cov_table_cache = table
        return table

    def future_scale_tril(self, t_obs: int) -> np.ndarray:
        """(K, Du, Du) lower Cholesky factors of Cov(X_u | Y_o), Du = 2 (T - t_obs).

        The conditional covariance of each component's whole unobserved block
        given ``t_obs`` noisy observed points, Sigma_uu - L_uo L_uo^T with L
        the stored factor of Sigma + sigma^2 I; the same for every query. It
        is what :func:`~topotorch.distributions.sample_mixture` draws
        coherent futures from. float64; a tiny relative jitter is added only
        where rounding left it not positive definite. The last few horizons
        asked for are cached (read-only arrays; the cache is cleared on fit).
        """
        self._check_fitted()
        t = int(t_obs)
        if not 0 <= t <= self.n_steps_:
            raise DataError(f"t_obs must be in [0, T={self.n_steps_}], got {t_obs}")
        cache = _FACTORS.get(self)
        if cache is None:  # restored from a file, or copied
            cache = _FACTORS[self] = OrderedDict()
        hit = cache.get(t)
        if hit is not None:
            cache.move_to_end(t)
            return hit
        o = 2 * t
        l_uo = self.chol_[:, o:, :o]
        with blas_threads(1):
            cond = self.covariances_[:, o:, o:] - l_uo @ np.swapaxes(l_uo, 1, 2)
        fac = robust_cholesky(cond)
        fac.flags.writeable = False
        cache[t] = fac
        while len(cache) > _FACTOR_CACHE:
            cache.popitem(last=False)
        return fac

    @staticmethod
    def _step_cov_table(chol, linv, covs, noise) -> np.ndarray:
        """(K, T+1, T, 2, 2) per-step covariance blocks for every horizon t = 0..T."""
        k, dim, _ = chol.shape
        t = dim // 2
        lr = chol.reshape(k, t, 2, t, 2)  # rows (s, a), columns (p, q)
        unobs_cum = np.einsum("ksapq,ksbpq->kpsab", lr, lr)
        li = linv.reshape(k, t, 2, t, 2)  # rows (p, q), columns (s, a)
        obs_cum = np.einsum("kpqsa,kpqsb->kpsab", li, li)
        zeros = np.zeros((k, 1, t, 2, 2))
        unobs_cum = np.concatenate([zeros, np.cumsum(unobs_cum, axis=1)], axis=1)
        obs_cum = np.concatenate([zeros, np.cumsum(obs_cum, axis=1)], axis=1)
        prior = covs.reshape(k, t, 2, t, 2)[:, np.arange(t), :, np.arange(t), :]  # (T, K, 2, 2)
        prior = np.moveaxis(prior, 0, 1)
        unobs = prior[:, None] - unobs_cum
        obs = noise * np.eye(2) - noise**2 * obs_cum
        observed = np.arange(t)[None, :] < np.arange(t + 1)[:, None]  # (T+1, T): s < t
        table = np.where(observed[None, :, :, None, None], obs, unobs)
        scale = float(np.max(np.abs(prior))) if prior.size else 1.0
        return _floor_blocks(table, max(1e-14 * scale, 1e-300))

    # -- conditioning ---------------------------------------------------------------

    def _component_log_prior(self, class_probs, candidates, shape) -> np.ndarray:
        """(*shape, K) log prior weight of each component."""
        raise NotImplementedError

    def _check_Y(self, Y: np.ndarray, t_max: int) -> np.ndarray:
        Y = np.asarray(Y, dtype=np.float64)
        if Y.ndim == 2:
            Y = Y[None]
        if Y.ndim != 3 or Y.shape[-1] != 2 or not t_max <= Y.shape[1] <= self.n_steps_:
            raise DataError(
                f"Y must have shape (B, t, 2) with {t_max} <= t <= T={self.n_steps_}, "
                f"got {Y.shape}"
            )
        bad = np.flatnonzero(~np.isfinite(Y[:, :t_max]).all(axis=(1, 2)))
        if bad.size:
            raise DataError(f"Y has non-finite observed points in queries {bad[:10].tolist()}")
        return Y

    def _check_horizons(self, horizons) -> np.ndarray:
        hs = np.atleast_1d(np.asarray(horizons))
        if hs.ndim != 1 or hs.size == 0 or not np.issubdtype(hs.dtype, np.integer):
            raise DataError(f"horizons must be a non-empty 1-D list of ints, got {horizons!r}")
        if hs.min() < 0 or hs.max() > self.n_steps_:
            raise DataError(f"horizons must lie in [0, T={self.n_steps_}], got {hs.tolist()}")
        return hs.astype(np.int64)

    def _whiten(self, Y, horizons, class_probs, candidates, full_class_probs=None, full=False,
                return_loglik=False):
        """Whitened residuals of every prefix and the normalised log weights (B, H, K).

        With ``full``, also the log weights given all T points under
        ``full_class_probs`` (B, C), from the same solves; with ``return_loglik``
        also the components' log-likelihoods (B, H (+1 with ``full``), K).
        """
        self._check_fitted()
        hs = self._check_horizons(horizons)
        t_max = self.n_steps_ if full else int(hs.max())
        Y = self._check_Y(Y, t_max)
        b, h = Y.shape[0], len(hs)
        log_prior = self._component_log_prior(class_probs, candidates, (b, h))
        k, dy = self.means_.shape[0], 2 * t_max
        y = Y[:, :t_max].reshape(b, dy)
        # component-major so that each solve sees a Fortran-ordered right-hand side
        rk = np.ascontiguousarray(y[None, :, :] - self.means_[:, None, :dy])  # (K, B, Dy)
        zk = np.empty_like(rk)
        if dy:
            # small solves: BLAS threads only add overhead (and stall on a busy machine)
            with blas_threads(1):
                for rows in self._shared_factor_rows():
                    chol = self.chol_[rows[0], :dy, :dy]
                    if len(rows) == 1:
                        zk[rows[0]] = solve_triangular(chol, rk[rows[0]].T, lower=True,
                                                       check_finite=False).T
                        continue
                    # one factor for the group: L^-1 (y - mu_c) = L^-1 y - L^-1 mu_c, one
                    # solve for the queries and the group's means together
                    rhs = np.concatenate([y.T, self.means_[rows, :dy].T], axis=1)
                    w = solve_triangular(chol, rhs, lower=True, check_finite=False)
                    wy, wmu = w[:, :b].T, w[:, b:].T
                    for i in range(0, len(rows), 64):  # bounded temporaries
                        zk[rows[i:i + 64]] = wy[None] - wmu[i:i + 64, None]
        r, z = np.swapaxes(rk, 0, 1), np.swapaxes(zk, 0, 1)  # (B, K, Dy) views
        # log marginal likelihood of every prefix: cumulative sums over steps
        with np.errstate(over="ignore", invalid="ignore"):
            zz = np.concatenate(
                [np.zeros((b, k, 1)), np.cumsum((z**2).reshape(b, k, t_max, 2).sum(-1), axis=2)],
                axis=2,
            )
        far = np.flatnonzero(~np.isfinite(zz[:, :, -1]).all(axis=1))
        if far.size:
            # finite but astronomically far points overflow the squared residual
            raise DataError(
                f"Y: observed points of queries {far[:10].tolist()} are too far from every "
                f"component to condition on (largest |coordinate| {np.abs(y[far]).max():.3g} m)"
            )
        ht = np.r_[hs, self.n_steps_] if full else hs
        loglik = -0.5 * zz[:, :, ht] - self._logdet_cum[None, :, ht] - ht * _LOG_2PI  # (B,K,H)
        loglik = np.swapaxes(loglik, 1, 2)
        log_w = self.combine_log_weights(log_prior, loglik[:, :h])
        log_w_full = None
        if full:
            probs = None if full_class_probs is None else np.asarray(full_class_probs)[:, None]
            prior_full = self._component_log_prior(probs, candidates, (b, 1))
            log_w_full = self.combine_log_weights(prior_full, loglik[:, h:])[:, 0]
        if return_loglik:
            return hs, y, r, z, log_w, log_w_full, loglik
        return hs, y, r, z, log_w, log_w_full

    def _shared_factor_rows(self) -> list[np.ndarray]:
        """The components in groups of one covariance (:meth:`_set_components`); for a
        model restored from a file, the groups of identical factors."""
        rows = self.__dict__.get("_factor_rows")
        if rows is None:
            # identical factors by their digests (not a copy of each factor's bytes)
            groups: dict[bytes, list[int]] = {}
            for c, factor in enumerate(self.chol_):
                key = hashlib.blake2b(np.ascontiguousarray(factor)).digest()
                groups.setdefault(key, []).append(c)
            rows = self._factor_rows = [np.array(g) for g in groups.values()]
        return rows

    def combine_log_weights(self, log_prior: np.ndarray, loglik: np.ndarray) -> np.ndarray:
        """Normalised log weights from the prior log weights and the observed points'
        log-likelihoods (..., K), by the expert's ``class_weighting`` (see
        :mod:`topotorch.lowlevel.weighting`); the online path uses it too."""
        return combine_log_weights(
            log_prior, loglik, self.component_class_,
            getattr(self, "class_weighting", "joint"), float(getattr(self, "tau_", 1.0)),
        )

    def _set_pooling_state(self, kappa, scores, source, pool_basis, weights_k, n_tracks,
                           pooled_covariance, basis_matrix, residual_variance) -> None:
        """The learned pooling and fitting-space attributes, alike for both mixtures."""
        self.pooling_kappa_ = kappa
        self.pooling_scores_ = scores
        self.pooling_source_ = source
        self.pooling_basis_ = pool_basis
        self.pooling_weights_ = np.asarray(weights_k, dtype=np.float64)
        self.component_n_tracks_ = n_tracks
        self.pooled_covariance_ = pooled_covariance
        self.basis_matrix_ = basis_matrix
        self.residual_variance_ = residual_variance

    def future_log_likelihood(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> np.ndarray:
        """(B, H) log p(y_{t+1..T} | y_{1..t}) of each query's unobserved points under the
        mixture conditioned on its first t points (noisy model), at every horizon t."""
        hs, _, _, _, log_w, _, loglik = self._whiten(
            Y, horizons, class_probs, candidates, None, full=True, return_loglik=True
        )
        h = len(hs)
        future = loglik[:, h:] - loglik[:, :h]  # log N(y | k) - log N(y_o | k)
        with np.errstate(invalid="ignore"):
            a = log_w + future
        top = np.max(a, axis=-1, keepdims=True)
        safe = np.where(np.isfinite(top), top, 0.0)
        with np.errstate(divide="ignore"):
            return np.log(np.sum(np.exp(a - safe), axis=-1)) + safe[..., 0]

    def iter_posterior_grid(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
        full_class_probs: np.ndarray | None = None,
    ):
        """:meth:`posterior_grid`, memory-bounded: ``(log_w, log_w_full, per_horizon)``.

        The evaluation driver's form of the all-horizon posterior (it calls it where an
        expert has it). ``Y`` holds all T points of each query. ``log_w`` (B, H, K)
        are the weights at every horizon, ``log_w_full`` (B, K) those given all T
        points under ``full_class_probs`` (B, C) (None: training frequencies), and
        ``per_horizon`` yields ``(j, means (B, K, T, 2), covs (K, T, 2, 2))`` in
        increasing horizon order (j indexes ``horizons``; the arrays are reused, copy
        to keep). One triangular solve per component serves every horizon; each
        horizon adds one step's columns to a running sum, so memory stays O(B K T)
        whatever the number of horizons.
        """
        hs, y, r, z, log_w, log_w_full = self._whiten(
            Y, horizons, class_probs, candidates, full_class_probs, full=True
        )
        return log_w, log_w_full, self._iter_means(hs, y, r, z)

    def _iter_means(self, hs, y, r, z):
        """Yield ``(j, means, covs)`` per horizon, in increasing horizon order.

        The running sum over observed entries j' of PT[k, j'] z[b, k, j'] gives both the
        unobserved means (L_uo z_o) and the observed posterior (L_oo^-T z_o); each horizon
        adds the steps since the one before in one batched product: one horizon is one
        direct product, and a grid of horizons costs what its longest one does alone.
        """
        b, k, t = y.shape[0], self.means_.shape[0], self.n_steps_
        dim = 2 * t
        noise = float(self.obs_noise)
        # sum_{j<i} L_ij z_j = r_i - L_ii z_i: the part of the running sum that
        # is not the observed-step sum
        offset = r - self._diag[None, :, : r.shape[2]] * z
        # component-major (k, b, .) so that each horizon's update is one batched matmul
        # accumulated in place (torch's baddbmm: no temporaries)
        zp = torch.from_numpy(np.ascontiguousarray(np.swapaxes(z, 0, 1)))
        pt = torch.from_numpy(self._pt.reshape(k, dim, dim))
        running = torch.zeros((k, b, dim), dtype=torch.float64)
        run_v = running.permute(1, 0, 2)  # (b, k, dim) view of the same memory
        means = np.empty((b, k, dim))
        means_t, prior_t = torch.from_numpy(means), torch.from_numpy(self.means_)[None]
        offset_t, y_t = torch.from_numpy(offset), torch.from_numpy(y)[:, None]
        done = 0
        for j in np.argsort(hs, kind="stable"):
            o = 2 * int(hs[j])
            # small products: one thread (more only wait for a core on a busy machine);
            # set per horizon, so the caller's count holds between the yields
            with torch_threads(1):
                if o > done:
                    running.baddbmm_(zp[:, :, done:o], pt[:, done:o])
                    done = o
                torch.add(run_v[..., o:], prior_t[..., o:], out=means_t[..., o:])
                if o:
                    obs = means_t[..., :o]
                    torch.sub(run_v[..., :o], offset_t[..., :o], out=obs)
                    obs.mul_(-noise).add_(y_t[..., :o])
            yield int(j), means.reshape(b, k, t, 2), self._cov_table[:, o // 2]

    def posterior_grid(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> GridPosterior:
        """Posteriors of every query in ``Y`` (B, >= max(horizons), 2) at every horizon.

        ``class_probs`` is (B, H, C) over ``candidates`` (default ``classes_``)
        or None for the training class frequencies. One triangular solve per
        component serves every horizon. The means take B * H * K * T * 16 bytes;
        :meth:`iter_posterior_grid` is the memory-bounded form.
        """
        hs, y, r, z, log_w, _ = self._whiten(Y, horizons, class_probs, candidates)
        b, h, k, t = y.shape[0], len(hs), len(self.means_), self.n_steps_
        means = np.empty((b, h, k, t, 2))
        covs = np.empty((1, h, k, t, 2, 2))
        for j, m, c in self._iter_means(hs, y, r, z):
            means[:, j], covs[0, j] = m, c
        return GridPosterior(
            horizons=hs,
            log_weights=log_w,
            means=means,
            covs=covs,
            component_class=self.component_class_.copy(),
            classes=list(self.classes_),
            factors=self._shared_future_scale_tril,
        )

    def _shared_future_scale_tril(self, t_obs: int) -> np.ndarray:
        """(1, K, Du, Du): :meth:`future_scale_tril`, the same for every query."""
        return self.future_scale_tril(t_obs)[None]

    def tracker(self) -> GaussianTracker:
        """Incremental conditioning on a growing prefix: O(K T) per point (see
        :mod:`topotorch.lowlevel.gaussian_tracker`)."""
        self._check_fitted()
        return GaussianTracker(self, self._conditioning_tables())

    def _conditioning_tables(self) -> dict:
        """Read-only views of the fit-time arrays conditioning uses (the tracker's).

        ``means`` (K, 2T); ``chol`` (K, 2T, 2T), the lower factors of Sigma + sigma^2 I;
        ``pt`` (K, T, 2, 2T): ``pt[k, s, a, i]`` is L[i, 2s+a] below the diagonal and
        L^{-1}[2s+a, i] on and above it, so the running sum over observed entries j of
        ``pt[k, j] z_j`` gives both the unobserved means and the observed posterior;
        ``logdet_cum`` (K, T+1), log det of each prefix block of L; ``cov_table``
        (K, T+1, T, 2, 2), the per-step covariance blocks at every horizon;
        ``obs_noise``, sigma^2.
        """
        self._check_fitted()
        out = {
            "means": self.means_,
            "chol": self.chol_,
            "pt": self._pt.reshape(self.means_.shape[0], self.n_steps_, 2, -1),
            "logdet_cum": self._logdet_cum,
            "cov_table": self._cov_table,
        }
        views = {}
        for name, a in out.items():
            v = a.view()
            v.flags.writeable = False
            views[name] = v
        views["obs_noise"] = float(self.obs_noise)
        return views

    def component_log_prior(
        self, class_probs: np.ndarray | None = None, candidates: Sequence[Word] | None = None
    ) -> np.ndarray:
        """(B, K) log prior weight of each component given P(h | p) (B, C) over ``candidates``.

        The weights :meth:`posterior` starts from before the likelihood of the observed
        points; ``None`` means the training class frequencies (B = 1).
        """
        self._check_fitted()
        if class_probs is None:
            return np.array(self._component_log_prior(None, None, (1,)))
        probs = np.asarray(class_probs, dtype=np.float64)
        if probs.ndim != 2:
            raise DataError(f"class_probs must have shape (B, C), got {probs.shape}")
        return self._component_log_prior(probs, candidates, (probs.shape[0],))

    def posterior(
        self,
        Y: np.ndarray,
        t_obs: int,
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> TrajectoryMixture:
        """Mixture over whole trajectories given the first ``t_obs`` points of ``Y``.

        Observed steps report the posterior of the noise-free positions given
        the noisy observations; ``t_obs = 0`` gives the prior mixture. The
        mixture has ``t_obs`` and ``future_scale_tril`` (1, K, Du, Du) set
        (:meth:`future_scale_tril`), so its samples are coherent futures.
        """
        probs = None if class_probs is None else np.asarray(class_probs, dtype=np.float64)
        if probs is not None:
            if probs.ndim != 2:
                raise DataError(f"class_probs must have shape (B, C), got {probs.shape}")
            probs = probs[:, None, :]
        return self.posterior_grid(Y, [int(t_obs)], probs, candidates).mixture(0)

    def score_samples(self, X: np.ndarray, words: Sequence[Word] | None = None) -> np.ndarray:
        """(N,) log density of whole trajectories under N(M, Sigma + sigma^2 I) mixtures.

        With ``words``, each trajectory is scored under its own class only
        (class-conditional, -inf where the class has no model); otherwise
        under the whole mixture with the training class frequencies.
        """
        self._check_fitted()
        X = self._check_X(X)
        if X.shape[1] != self.n_steps_:
            raise ValueError(f"X must have T={self.n_steps_} points, got {X.shape[1]}")
        n, k = len(X), self.means_.shape[0]
        z = np.empty((n, k, 2 * self.n_steps_))
        flat = X.reshape(n, -1)
        for c in range(k):
            z[:, c] = solve_triangular(self.chol_[c], (flat - self.means_[c]).T, lower=True).T
        ll = -0.5 * (z**2).sum(-1) - self._logdet_cum[None, :, -1] - self.n_steps_ * _LOG_2PI
        lp = self._component_log_prior(None, None, (n,))
        if words is not None:
            if len(words) != n:
                raise ValueError(f"{len(words)} words for {n} trajectories")
            index = {w: i for i, w in enumerate(self.classes_)}
            labels = np.array([index.get(reduce(w), -2) for w in words])
            own = self.component_class_[None, :] == labels[:, None]
            lp = np.where(own, self._within_log_weights()[None, :], -np.inf)
        with np.errstate(invalid="ignore"):
            a = lp + ll
        top = np.max(a, axis=1)
        safe = np.where(np.isfinite(top), top, 0.0)
        with np.errstate(divide="ignore"):
            return np.log(np.exp(a - safe[:, None]).sum(1)) + safe

    def _within_log_weights(self) -> np.ndarray:
        return self.component_log_weights_


