"""The Gaussian mixture experts' common layer over the conditioning algebra.

:mod:`topotorch.distributions.conditioning` conditions whole-trajectory Gaussian
components on an observed prefix, at every horizon from one triangular solve per
component and query (its docstring gives the algebra). This layer is what the experts
built on it share (``ClassGMM``, ``NaiveGMM``, ``AdaptedGMM``): the fitted arrays
(``means_``, ``covariances_``, ``chol_``) and the tables built from them on first use,
the checks of the queries, the component weights, and the expert's interface
(``posterior``, ``posterior_grid``, ``iter_posterior_grid``, ``future_log_likelihood``,
``future_scale_tril``, ``tracker``, ``score_samples``).

Component weights are w_k P(h | p) N(Y_o | M_o, Sigma_oo + sigma^2 I),
normalised in log space. A class with P(h | p) = 0 keeps its components with
log weight -inf (weight exactly 0); nothing else is ever -inf, NaN or inf.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from collections.abc import Sequence
from numbers import Integral, Real
from typing import ClassVar

import numpy as np
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted

from topotorch._params import Array
from topotorch.distributions import GridPosterior, TrajectoryMixture
from topotorch.distributions import conditioning as gaussian
from topotorch.errors import ConfigError, DataError, ModelFileError
from topotorch.io import DERIVED
from topotorch.lowlevel.base import LowLevelExpert
from topotorch.lowlevel.gaussian_tracker import GaussianTracker
from topotorch.lowlevel.weighting import combine_log_weights
from topotorch.topology.words import Word, reduce

__all__: list[str] = []

# future_scale_tril factors kept per fitted model (K * Du^2 floats each), outside the
# model's __dict__ so that they never reach a model file
_FACTOR_CACHE = 4
_FACTORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


# a log weight: a probability's log, -inf a zero weight
LOG_PROBABILITY = Interval(Real, None, 0, closed="both")


class _ConditionedGaussianMixture(LowLevelExpert):
    """Conditioning shared by the Gaussian mixture experts; subclasses fill the component
    arrays (:meth:`_set_components`) and weight them (:meth:`_component_log_prior`)."""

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
        chol = gaussian.noisy_cholesky(covs, noise) if chol is None else chol
        groups = gaussian.same_covariance_groups(covs) if factor_groups is None else factor_groups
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
    def _logdet_cum(self) -> np.ndarray:
        """(K, T+1) log det of each prefix block of L, from the stored factors on first
        use (a model file's own is never read)."""
        table = self.__dict__.get("_logdet_cum_cache")
        if table is None:
            table = gaussian.prefix_logdet_table(self.chol_)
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
        """(K, T, 2, 2T) :func:`~topotorch.distributions.conditioning.whitening_table` of
        the stored factors, built on first use."""
        pt = self.__dict__.get("_pt_cache")  # a model file's own is never read
        if pt is None:
            pt = self._pt_cache = gaussian.whitening_table(self.chol_)
        return pt

    @property
    def _cov_table(self) -> np.ndarray:
        """(K, T+1, T, 2, 2) per-step covariance blocks at every horizon
        (:func:`~topotorch.distributions.conditioning.step_covariance_table`), built from
        the stored factors on first use."""
        table = self.__dict__.get("_cov_table_cache")  # a model file's own is never read
        if table is None:
            k, dim = self.means_.shape
            linv = np.tril(self._pt.reshape(k, dim, dim))  # _pt holds L^{-1} on and below
            table = gaussian.step_covariance_table(self.chol_, linv, self.covariances_,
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
        fac = gaussian.future_scale_tril(self.chol_, self.covariances_, t)
        fac.flags.writeable = False
        cache[t] = fac
        while len(cache) > _FACTOR_CACHE:
            cache.popitem(last=False)
        return fac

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

    def _whiten(self, Y, horizons, class_probs, candidates, full_class_probs=None, full=False):
        """Whitened residuals of every prefix and the normalised log weights (B, H, K).

        With ``full``, also the log weights given all T points under
        ``full_class_probs`` (B, C), from the same solves.
        """
        self._check_fitted()
        hs = self._check_horizons(horizons)
        t_max = self.n_steps_ if full else int(hs.max())
        Y = self._check_Y(Y, t_max)
        b, h = Y.shape[0], len(hs)
        log_prior = self._component_log_prior(class_probs, candidates, (b, h))
        y = Y[:, :t_max].reshape(b, 2 * t_max)
        r, z = gaussian.whitened_residuals(y, self.means_, self.chol_,
                                           self._shared_factor_rows())
        ht = np.r_[hs, self.n_steps_] if full else hs
        loglik = gaussian.prefix_log_likelihoods(y, z, self._logdet_cum, ht)  # (B, H, K)
        log_w = self.combine_log_weights(log_prior, loglik[:, :h])
        log_w_full = None
        if full:
            probs = None if full_class_probs is None else np.asarray(full_class_probs)[:, None]
            prior_full = self._component_log_prior(probs, candidates, (b, 1))
            log_w_full = self.combine_log_weights(prior_full, loglik[:, h:])[:, 0]
        return hs, y, r, z, log_w, log_w_full

    def prefix_log_likelihoods(self, Y: np.ndarray, horizons) -> np.ndarray:
        """(B, H, K) log N(y_{1..t} | k) of each query's first t points under every
        component (noisy model), at each t of ``horizons``: the likelihoods alone, without
        the residuals that the conditional means need."""
        self._check_fitted()
        hs = self._check_horizons(horizons)
        t_max = int(hs.max())
        Y = self._check_Y(Y, t_max)
        y = Y[:, :t_max].reshape(len(Y), 2 * t_max)
        return gaussian.prefix_log_likelihoods_at(y, self.means_, self.chol_,
                                                  self._shared_factor_rows(),
                                                  self._logdet_cum, hs)

    def _shared_factor_rows(self) -> list[np.ndarray]:
        """The components in groups of one covariance (:meth:`_set_components`); for a
        model restored from a file, the groups of identical factors."""
        rows = self.__dict__.get("_factor_rows")
        if rows is None:
            rows = self._factor_rows = gaussian.identical_factor_groups(self.chol_)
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
        hs = self._check_horizons(horizons)
        loglik = self.prefix_log_likelihoods(Y, np.r_[hs, self.n_steps_])  # (B, H + 1, K)
        h = len(hs)
        log_prior = self._component_log_prior(class_probs, candidates, (len(loglik), h))
        log_w = self.combine_log_weights(log_prior, loglik[:, :h])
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
        """Yield ``(j, means (B, K, T, 2), covs (K, T, 2, 2))`` per horizon, in increasing
        horizon order (:func:`~topotorch.distributions.conditioning.conditional_means`)."""
        b, k, t = y.shape[0], self.means_.shape[0], self.n_steps_
        table, cov_table = self._pt, self._cov_table
        for j, means in gaussian.conditional_means(hs, y, r, z, self.means_, self.chol_,
                                                   table, float(self.obs_noise)):
            yield j, means.reshape(b, k, t, 2), cov_table[:, int(hs[j])]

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
        n = len(X)
        ll = gaussian.trajectory_log_densities(X.reshape(n, -1), self.means_, self.chol_,
                                               self._logdet_cum[:, -1])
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


