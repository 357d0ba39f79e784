"""The Linear baseline of the field's tables: a least-squares line through the observed
points, extrapolated.

:class:`LinearExtrapolation` fits, per query and axis, the line x(s) = a + b s in the
step index s to the observed points (all of them, or the last ``n_fit``) by least
squares and predicts the unobserved steps on it. As
:class:`~topotorch.lowlevel.constant_velocity.ConstantVelocity`, it wraps the line in a random
walk, whose variance grows linearly with the steps ahead and whose scale is the
maximum-likelihood estimate on the training tracks, so that AMD, NLL and sampling are
defined; it sees no classes and chooses nothing on validation data.
"""

from __future__ import annotations

from collections.abc import Sequence
from numbers import Integral
from typing import ClassVar

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted

from topotorch.distributions import TrajectoryMixture
from topotorch.distributions.conditioning import robust_cholesky
from topotorch.errors import DataError
from topotorch.lowlevel.base import LowLevelExpert, check_fit_extras
from topotorch.lowlevel.constant_velocity import (
    RANDOM_WALK_CONSTRAINTS,
    prefix_grid,
    random_walk_posterior,
)
from topotorch.topology.words import Word

__all__ = ["LinearExtrapolation", "line_fit"]

# tracks per chunk of the residual computation (bounds memory at N x prefixes x T)
_CHUNK = 256


def line_fit(Y: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares lines through weighted points, per row and axis.

    Parameters
    ----------
    Y : ndarray of shape (..., S, 2)
        Points at step indices 0..S-1.
    weights : ndarray of shape (..., S)
        Weight of each point (0 leaves it out; 1 for an ordinary fit).

    Returns
    -------
    intercept, slope : ndarray of shape (..., 2)
        The line ``intercept + slope * s``. With one point of positive weight the
        slope is 0 and the line passes through it (constant position); with none
        both are NaN.
    """
    Y = np.asarray(Y, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    s = np.arange(Y.shape[-2], dtype=np.float64)
    s0 = w.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s_mean = (w * s).sum(-1) / s0
        y_mean = (w[..., None] * Y).sum(-2) / s0[..., None]
        ds = s - s_mean[..., None]  # (..., S)
        sxx = (w * ds**2).sum(-1)
        sxy = (w[..., None] * ds[..., None] * (Y - y_mean[..., None, :])).sum(-2)
        slope = np.where(sxx[..., None] > 0, sxy / np.where(sxx > 0, sxx, 1.0)[..., None], 0.0)
    intercept = y_mean - slope * s_mean[..., None]
    return intercept, slope


class LinearExtrapolation(LowLevelExpert, BaseEstimator):
    """The Linear baseline: a least-squares line through the observed points, extrapolated,
    with random-walk uncertainty.

    Parameters
    ----------
    n_fit : int or None, default=None
        Observed points the line is fitted to: the last ``n_fit`` of them (at least
        2), or all of them (None; 8 under the field's 8 + 12 protocol, the Linear row
        of Social-GAN's Table 1).
    obs_noise : float, default=0.1
        Variance (m^2) reported for each observed step, ``obs_noise * I``, as the
        other experts assume.
    n_prefixes : int, default=8
        Prefixes per training track in the fit of ``scale_``: one seeded draw of the
        observed count t in each of ``n_prefixes`` equal strata of [2, T - 1].
    min_scale : float, default=1e-6
        Floor (m^2 per step) of ``scale_``, so the covariance stays positive definite
        on exactly straight training tracks.
    random_state : int, default=0
        Seeds the prefix grid.

    Attributes
    ----------
    scale_ : float
        Random-walk variance per step and coordinate (m^2): maximum likelihood on the
        residuals of the training prefixes around their lines.
    n_residuals_ : int
        Residual steps that entered ``scale_``.
    mean_ : ndarray of shape (T, 2)
        Mean training trajectory (the t_obs = 0 prediction).
    prior_covariance_ : ndarray of shape (2T, 2T)
        Sample covariance of the flattened training tracks plus a small diagonal.
    n_steps_ : int
        T.
    n_components_ : int
        Always 1.
    classes_ : list
        Always empty (no homotopy classes).

    Notes
    -----
    Given t >= 1 observed points y, the line m(s) = a + b s is the least-squares fit
    to the points fitted (see ``n_fit``; with one point, b = 0). Observed steps s < t
    have mean y[s] and covariance ``obs_noise * I``; step s >= t has mean m(s) and,
    with h = s - t + 1 steps ahead, covariance ``scale_ * h * I``: the deviation from
    the line is a random walk started at 0 at the last observed step, whose joint
    factor is :func:`~topotorch.lowlevel.constant_velocity.random_walk_scale_tril`. Its
    increments are independent N(0, ``scale_`` I), which makes ``scale_`` the mean
    squared increment per coordinate over the training prefixes (an increment over
    g steps, where steps between are not real, counts with variance g ``scale_``).
    """

    def __init__(
        self,
        n_fit: int | None = None,
        obs_noise: float = 0.1,
        n_prefixes: int = 8,
        min_scale: float = 1e-6,
        random_state: int = 0,
    ) -> None:
        self.n_fit = n_fit
        self.obs_noise = obs_noise
        self.n_prefixes = n_prefixes
        self.min_scale = min_scale
        self.random_state = random_state

    # -- fitting --------------------------------------------------------------------

    _parameter_constraints: ClassVar[dict] = {
        **RANDOM_WALK_CONSTRAINTS,
        # the last n_fit observed points (None: every one)
        "n_fit": [Interval(Integral, 2, None, closed="left"), None],
    }
    min_steps: ClassVar[int] = 3  # a line through two observed points, one to predict

    def _fitted_steps(self, t: np.ndarray, n_steps: int) -> np.ndarray:
        """(..., T) bool: the observed steps the line is fitted to, for observed counts t."""
        s = np.arange(n_steps)
        t = np.asarray(t)[..., None]
        low = 0 if self.n_fit is None else t - int(self.n_fit)
        return (s < t) & (s >= low)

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
    ) -> LinearExtrapolation:
        """Fit ``scale_`` (and the t_obs = 0 prior) on training tracks ``X``.

        Parameters
        ----------
        X : ndarray of shape (N, T, 2)
            Training trajectories in metres, T >= 3.
        words : ignored
            Accepted for the common interface.
        X_val, words_val : ignored
            Accepted for the common interface (checked for shape).
        valid : bool ndarray of shape (N, T), optional
            False at steps that are not real: they are left out of the line fits,
            and of the residuals (the random walk is marginalised over them). A
            prefix is used when its line rests on at least two real points.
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
        _, _, mask = check_fit_extras(X, X_val, words_val, valid, "LinearExtrapolation",
                                      need_words=False)
        n, t, _ = X.shape
        if mask is None:
            mask = np.ones((n, t), dtype=bool)
        grid = prefix_grid(n, t, self.n_prefixes, self.random_state)
        steps = np.arange(t)
        total, count = 0.0, 0
        for lo in range(0, n, _CHUNK):
            x, m, g = X[lo : lo + _CHUNK], mask[lo : lo + _CHUNK], grid[lo : lo + _CHUNK]
            fitted = self._fitted_steps(g, t) & m[:, None, :]  # (n, P, T)
            a, b = line_fit(np.broadcast_to(x[:, None], (*g.shape, t, 2)), fitted)
            ok = fitted.sum(-1) >= 2  # (n, P)
            resid = x[:, None] - (a[..., None, :] + b[..., None, :] * steps[:, None])
            future = (steps >= g[..., None]) & m[:, None, :] & ok[..., None]  # (n, P, T)
            # the previous used step of each step: a real future one, else t - 1 (where
            # the walk starts at 0)
            idx = np.where(future, steps, -1)
            prev = np.concatenate([np.full((*g.shape, 1), -1),
                                   np.maximum.accumulate(idx, axis=-1)[..., :-1]], axis=-1)
            prev = np.maximum(prev, g[..., None] - 1)
            at_prev = np.take_along_axis(resid, np.maximum(prev, 0)[..., None], axis=-2)
            start = (prev == g[..., None] - 1)[..., None]
            d = resid - np.where(start, 0.0, at_prev)
            gap = np.maximum(steps - prev, 1).astype(np.float64)
            total += float(np.sum((d**2).sum(-1) / gap, where=future))
            count += int(future.sum())
        if count == 0:
            raise DataError("LinearExtrapolation: no training prefix has two real observed "
                            "steps and a real step after them (check the valid mask)")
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

    def predict_future(self, Y: np.ndarray, t_obs: int) -> np.ndarray:
        """(B, T - t_obs, 2) the line's points at the unobserved steps of queries ``Y``
        (B, >= t_obs, 2), t_obs >= 1."""
        Y = np.asarray(Y, dtype=np.float64)
        t = int(t_obs)
        obs = Y[:, :t]
        a, b = line_fit(obs, np.broadcast_to(self._fitted_steps(t, t), obs.shape[:2]))
        s = np.arange(t, self.n_steps_, dtype=np.float64)
        with np.errstate(over="ignore", invalid="ignore"):
            return a[:, None] + b[:, None] * s[None, :, None]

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
            Accepted for the common interface (``class_probs`` must still be finite
            and >= 0).

        Returns
        -------
        TrajectoryMixture
            log_weights 0, ``component_class = [-1]``, ``classes = []``, with
            ``t_obs`` and ``future_scale_tril`` (1, 1, Du, Du) set.
        """
        self._check_fitted()
        return random_walk_posterior(self, Y, t_obs, class_probs, self.predict_future)
