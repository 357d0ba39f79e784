"""Constant velocity, the field's sanity check beside every evaluation, and the random walk
it shares with :class:`~topotorch.lowlevel.linear.LinearExtrapolation`.

:class:`ConstantVelocity` extrapolates the last observed displacement and
wraps it in a random walk: the position h steps ahead is Gaussian around
``y[t-1] + h v`` with covariance ``scale_ * min(h1, h2) * I`` between steps
h1 and h2 ahead, so its variance grows linearly with h and its samples are
whole coherent futures. It sees no classes and has nothing to choose on
validation data; ``scale_`` is the maximum-likelihood estimate of that
random walk on the training tracks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Integral, Real
from typing import ClassVar

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted

from topotorch._params import SEED, is_whole
from topotorch.distributions import TrajectoryMixture
from topotorch.distributions.conditioning import robust_cholesky
from topotorch.errors import DataError
from topotorch.lowlevel.base import LowLevelExpert, check_fit_extras
from topotorch.topology.words import Word

__all__ = ["RANDOM_WALK_CONSTRAINTS", "ConstantVelocity", "prefix_grid", "random_walk_scale_tril"]

# the settings of the random-walk baselines (ConstantVelocity, LinearExtrapolation)
RANDOM_WALK_CONSTRAINTS: dict[str, list] = {
    "obs_noise": [Interval(Real, 0, None, closed="neither")],  # a variance, m^2
    "n_prefixes": [Interval(Integral, 1, None, closed="left")],
    "min_scale": [Interval(Real, 0, None, closed="neither")],  # m^2 per step
    "random_state": [SEED],
}

# tracks per chunk of the residual computation (bounds memory at N x prefixes x T)
_CHUNK = 256


def random_walk_scale_tril(n_ahead: int, scale: float) -> np.ndarray:
    """(2 n, 2 n) lower factor of ``scale * min(h1, h2) * I2`` over h = 1..n, time-major.

    ``sqrt(scale)`` times the lower-triangular ones matrix, Kronecker I2.
    """
    tri = np.tril(np.ones((int(n_ahead), int(n_ahead))))
    return math.sqrt(float(scale)) * np.kron(tri, np.eye(2))


def prefix_grid(n: int, t: int, n_prefixes: int, random_state: int) -> np.ndarray:
    """(N, P) observed counts in [2, T-1] the random-walk baselines fit their scale at:
    ``n_prefixes`` strata of [2, T), one seeded draw per stratum per track."""
    n_p = min(int(n_prefixes), t - 2)
    edges = np.linspace(2.0, float(t), n_p + 1)
    u = np.random.default_rng(int(random_state)).random((n, n_p))
    grid = np.floor(edges[None, :-1] + u * np.diff(edges)[None, :]).astype(np.int64)
    return np.clip(grid, 2, t - 1)


class ConstantVelocity(LowLevelExpert, BaseEstimator):
    """Constant-velocity extrapolation with random-walk uncertainty.

    Parameters
    ----------
    obs_noise : float, default=0.1
        Variance (m^2) reported for each observed step, ``obs_noise * I``: the
        observation noise sigma^2 the GMM experts assume by default, so the
        observed steps are scored alike.
    n_prefixes : int, default=8
        Prefixes per training track in the fit of ``scale_``: one seeded draw
        of the observed count t in each of ``n_prefixes`` equal strata of
        [2, T - 1] (t = 1 has no velocity and is not used).
    min_scale : float, default=1e-6
        Floor (m^2 per step) of ``scale_``, so the covariance stays positive
        definite on exactly straight training tracks.
    random_state : int, default=0
        Seeds the prefix grid.

    Attributes
    ----------
    scale_ : float
        Random-walk variance per step and coordinate (m^2): maximum likelihood
        of the model on the extrapolation residuals of the training prefixes.
    n_residuals_ : int
        Residual steps (points) that entered ``scale_``.
    mean_ : ndarray of shape (T, 2)
        Mean training trajectory (the t_obs = 0 prediction).
    prior_covariance_ : ndarray of shape (2T, 2T)
        Sample covariance of the flattened training tracks plus a small
        diagonal (the t_obs = 0 prediction's covariance).
    n_steps_ : int
        T.
    n_components_ : int
        Always 1.
    classes_ : list
        Always empty (no homotopy classes).

    Notes
    -----
    Given t >= 1 observed points y, the prediction is one Gaussian component:
    observed steps s < t have mean y[s] and covariance ``obs_noise * I``; the
    step h = s - t + 1 ahead has mean ``y[t-1] + h v`` with
    v = y[t-1] - y[t-2] (zero when t = 1) and covariance ``scale_ * h * I``;
    the unobserved block's joint factor is :func:`random_walk_scale_tril`.
    With t = 0 nothing is observed: the prediction is the training mean
    trajectory with the training covariance (its per-step blocks, and the
    Cholesky factor of the whole of it for coherent samples).
    """

    def __init__(
        self,
        obs_noise: float = 0.1,
        n_prefixes: int = 8,
        min_scale: float = 1e-6,
        random_state: int = 0,
    ) -> None:
        self.obs_noise = obs_noise
        self.n_prefixes = n_prefixes
        self.min_scale = min_scale
        self.random_state = random_state

    # -- fitting --------------------------------------------------------------------

    _parameter_constraints: ClassVar[dict] = RANDOM_WALK_CONSTRAINTS
    min_steps: ClassVar[int] = 3  # two observed points give the velocity, one to predict

    def fit(
        self,
        X: np.ndarray,
        words: Sequence[Word] | None = None,
        *,
        valid: np.ndarray | None = None,
        X_val: np.ndarray | None = None,
        words_val: Sequence[Word] | None = None,
        class_probs_val: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
        horizons_val: Sequence[int] | None = None,
        class_probs_train: np.ndarray | None = None,
        horizons_train: Sequence[int] | None = None,
    ) -> ConstantVelocity:
        """Fit ``scale_`` (and the t_obs = 0 prior) on training tracks ``X``.

        Parameters
        ----------
        X : ndarray of shape (N, T, 2)
            Training trajectories in metres, T >= 3.
        words : ignored
            Accepted for the common interface.
        X_val, words_val : ignored
            Accepted for the common interface (checked for shape): the model
            chooses nothing, and ``scale_`` is a training-split estimate.
        valid : bool ndarray of shape (N, T), optional
            False at steps that are not real (held at the exit point in the
            fixed time base). A prefix is used only when its last two observed
            steps are valid; invalid future steps are left out of its
            likelihood (the random walk is marginalised over them).
        class_probs_val, candidates, horizons_val, class_probs_train, horizons_train : ignored
            Accepted for the common interface (:meth:`LowLevelExpert.fit`): nothing
            is chosen or scored by prediction.

        Returns
        -------
        self
        """
        self._validate_params()
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[-1] != 2 or X.shape[1] < self.min_steps or X.shape[0] < 1:
            raise DataError(f"X must have shape (N >= 1, T >= {self.min_steps}, 2), got "
                            f"{X.shape}")
        bad = np.flatnonzero(~np.isfinite(X).all(axis=(1, 2)))
        if bad.size:
            raise DataError(f"X has non-finite points in trajectories {bad[:10].tolist()}")
        if words is not None and len(words) != len(X):
            raise DataError(f"{len(words)} words for {len(X)} trajectories")
        _, _, mask = check_fit_extras(
            X, X_val, words_val, valid, "ConstantVelocity", need_words=False
        )
        n, t, _ = X.shape
        if mask is None:
            mask = np.ones((n, t), dtype=bool)
        grid = prefix_grid(n, t, self.n_prefixes, self.random_state)
        total, count = 0.0, 0
        steps = np.arange(t)
        for lo in range(0, n, _CHUNK):
            x, m, g = X[lo : lo + _CHUNK], mask[lo : lo + _CHUNK], grid[lo : lo + _CHUNK]
            # prev[i, s]: the last valid step before s (-1 if none)
            idx = np.where(m, steps[None, :], -1)
            prev = np.concatenate(
                [np.full((len(x), 1), -1), np.maximum.accumulate(idx, axis=1)[:, :-1]], axis=1
            )
            rows = np.arange(len(x))[:, None]
            ok = m[rows, g - 1] & m[rows, g - 2]  # (n, P): the velocity is real
            v = x[rows, g - 1] - x[rows, g - 2]  # (n, P, 2)
            use = (steps[None, None, :] >= g[:, :, None]) & m[:, None, :] & ok[:, :, None]
            gap = (steps[None, :] - prev).astype(np.float64)  # (n, T), >= 1 where used
            gap = np.where(prev >= 0, gap, 1.0)
            x_prev = x[rows, np.maximum(prev, 0)]  # (n, T, 2)
            d = (x - x_prev)[:, None] - gap[:, None, :, None] * v[:, :, None, :]  # (n, P, T, 2)
            terms = (d**2).sum(-1) / gap[:, None, :]
            total += float(np.sum(terms, where=use))
            count += int(use.sum())
        if count == 0:
            raise DataError(
                "ConstantVelocity: no training prefix has two valid observed steps and a valid "
                "step after them (check the valid mask)"
            )
        self.scale_ = max(total / (2.0 * count), float(self.min_scale))
        self.n_residuals_ = count
        flat = X.reshape(n, 2 * t)
        self.mean_ = X.mean(axis=0)
        cov = np.cov(flat, rowvar=False, bias=True) if n > 1 else np.zeros((2 * t, 2 * t))
        cov = np.atleast_2d(cov)
        jitter = max(1e-6 * float(np.mean(np.diag(cov))), float(self.min_scale))
        self.prior_covariance_ = cov + jitter * np.eye(2 * t)
        self._prior_tril = robust_cholesky(self.prior_covariance_[None])[0]
        self.n_steps_ = t
        self.n_components_ = 1
        self.classes_: list[Word] = []
        return self

    # -- prediction -----------------------------------------------------------------

    def _check_fitted(self) -> None:
        check_is_fitted(self, "scale_", msg="%(name)s is not fitted: call fit(X) first")

    def posterior(
        self,
        Y: np.ndarray,
        t_obs: int,
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> TrajectoryMixture:
        """One-component mixture (B, K=1) over whole trajectories given ``t_obs`` points of ``Y``.

        Parameters
        ----------
        Y : ndarray of shape (B, >= t_obs, 2) or (>= t_obs, 2)
            Queries; only the first ``t_obs`` points are read.
        t_obs : int
            Observed points, 0 <= t_obs <= T.
        class_probs, candidates : ignored
            Accepted for the common interface (``class_probs`` must still be
            finite and >= 0).

        Returns
        -------
        TrajectoryMixture
            log_weights 0, ``component_class = [-1]``, ``classes = []``, with
            ``t_obs`` and ``future_scale_tril`` (1, 1, Du, Du) set.
        """
        self._check_fitted()

        def extrapolate(Y, t):
            last = Y[:, t - 1]
            h = np.arange(1, self.n_steps_ - t + 1, dtype=np.float64)
            with np.errstate(over="ignore", invalid="ignore"):
                v = last - Y[:, t - 2] if t >= 2 else np.zeros_like(last)
                return last[:, None] + h[None, :, None] * v[:, None]

        return random_walk_posterior(self, Y, t_obs, class_probs, extrapolate)


def random_walk_posterior(expert, Y: np.ndarray, t_obs, class_probs,
                          extrapolate) -> TrajectoryMixture:
    """The one-component mixture of a fitted random-walk baseline (``n_steps_``,
    ``obs_noise``, ``scale_``, ``mean_``, ``prior_covariance_``, ``_prior_tril``): the
    observed points, then ``extrapolate(Y, t)`` ((B, T - t, 2), the mean future) with a
    random walk of step variance ``scale_`` around it; checks the query first."""
    t_all = expert.n_steps_
    if not is_whole(t_obs):
        raise DataError(f"t_obs must be an int, got {t_obs!r}")
    t = int(t_obs)
    if not 0 <= t <= t_all:
        raise DataError(f"t_obs must be in [0, T={t_all}], got {t_obs}")
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 2:
        Y = Y[None]
    if Y.ndim != 3 or Y.shape[-1] != 2 or Y.shape[1] < t or Y.shape[0] < 1:
        raise DataError(f"Y must have shape (B, >= t_obs={t}, 2), got {Y.shape}")
    b = Y.shape[0]
    bad = np.flatnonzero(~np.isfinite(Y[:, :t]).all(axis=(1, 2)))
    if bad.size:
        raise DataError(f"Y has non-finite observed points in queries {bad[:10].tolist()}")
    if class_probs is not None:
        probs = np.asarray(class_probs, dtype=np.float64)
        if not (np.isfinite(probs).all() and (probs >= 0).all()):
            raise DataError("class_probs must be finite and >= 0")
    eye = np.eye(2)
    if t == 0:
        means = np.broadcast_to(expert.mean_, (b, 1, t_all, 2)).copy()
        idx = np.arange(t_all)
        blocks = expert.prior_covariance_.reshape(t_all, 2, t_all, 2)[idx, :, idx, :]
        covs = np.broadcast_to(blocks, (b, 1, t_all, 2, 2)).copy()
        factor = expert._prior_tril[None, None]
    else:
        h = np.arange(1, t_all - t + 1, dtype=np.float64)
        future = extrapolate(Y, t)
        far = np.flatnonzero(~np.isfinite(future).all(axis=(1, 2)))
        if far.size:
            raise DataError(
                f"Y: observed points of queries {far[:10].tolist()} are too large to "
                "extrapolate (the extrapolation overflows)"
            )
        means = np.concatenate([Y[:, :t], future], axis=1)[:, None]
        step_var = np.concatenate([np.full(t, float(expert.obs_noise)), expert.scale_ * h])
        covs = np.broadcast_to(step_var[:, None, None] * eye, (b, 1, t_all, 2, 2)).copy()
        factor = random_walk_scale_tril(t_all - t, expert.scale_)[None, None]
    return TrajectoryMixture(
        log_weights=np.zeros((b, 1)),
        means=means,
        covs=covs,
        component_class=np.array([-1]),
        classes=[],
        t_obs=t,
        future_scale_tril=factor,
    )
