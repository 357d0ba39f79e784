"""The one criterion every choice is scored by: how well a candidate predicts.

The mean log-likelihood of each held-out track's unobserved points given its
observed ones, at 25, 50 and 75% of T (or the protocol's observed counts), per
coordinate predicted. :func:`prediction_scores` scores a fitted expert (the
whole model, with P(h | p)); :func:`mixture_prediction_scores` scores the same
quantity for one mixture's raw components (a class's own mixture on its own
validation tracks, a structure before the expert is assembled). Both give a
score per track, so that a choice can weigh its margin against its noise
(:func:`~topotorch.selection.rule.one_standard_error_choice`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "PREDICTION_FRACTIONS",
    "mixture_prediction_scores",
    "prediction_horizons",
    "prediction_scores",
]

# the shares of T a validation track is observed for when a choice is scored
PREDICTION_FRACTIONS = (0.25, 0.5, 0.75)


def prediction_horizons(n_steps: int, fractions: Sequence[float] = PREDICTION_FRACTIONS
                        ) -> list[int]:
    """The observed counts of :func:`prediction_scores`: ``fractions`` of T, each in [1, T-1]."""
    return sorted({max(1, min(int(n_steps) - 1, int(round(f * n_steps)))) for f in fractions})


def prediction_scores(expert, X: np.ndarray, horizons: Sequence[int],
                      class_probs: np.ndarray | None = None,
                      candidates: Sequence | None = None) -> np.ndarray:
    """(M,) how well a fitted mixture expert predicts each track of ``X`` (M, T, 2).

    Per track, the mean over ``horizons`` of log p(x_{t+1..T} | y_{1..t}) divided by
    the 2 (T - t) coordinates predicted, so every horizon weighs alike
    (``expert.future_log_likelihood``; ``class_probs`` (M, H, C) over
    ``candidates``, None for the training class frequencies). Higher is better.
    """
    hs = np.asarray(horizons, dtype=np.int64)
    ll = expert.future_log_likelihood(X, hs, class_probs, candidates)  # (M, H)
    return np.mean(ll / (2.0 * (X.shape[1] - hs))[None, :], axis=1)


def mixture_prediction_scores(X: np.ndarray, weights: np.ndarray, means: np.ndarray,
                              covs: np.ndarray, noise: float, horizons: Sequence[int]
                              ) -> np.ndarray:
    """(M,) the prediction score of :func:`prediction_scores` for one Gaussian mixture.

    ``X`` (M, T, 2) tracks; the mixture is over time-major flattened
    trajectories: ``weights`` (K,), ``means`` (K, 2T), ``covs`` (K, 2T, 2T), with
    ``noise`` (sigma^2) on every coordinate. Per track, the mean over ``horizons``
    of log p(x_{t+1..T} | x_{1..t}) = log p(x_{1..T}) - log p(x_{1..t}), divided by
    the 2 (T - t) coordinates predicted. Higher is better.
    """
    # imported here: the low level's modules import this package, which must load
    # first without the low level's package (whose __init__ imports every expert)
    from topotorch.lowlevel.covariance import prefix_log_densities

    X = np.asarray(X, dtype=np.float64)
    m, t_all = X.shape[0], X.shape[1]
    hs = np.asarray(horizons, dtype=np.int64)
    with np.errstate(divide="ignore"):
        log_w = np.log(np.asarray(weights, dtype=np.float64))
    dens = prefix_log_densities(X.reshape(m, 2 * t_all), log_w, means, covs, noise,
                                np.r_[hs, t_all])  # (M, H + 1, K)
    top = dens.max(axis=-1, keepdims=True)
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        marg = np.log(np.exp(dens - safe).sum(axis=-1)) + safe[..., 0]  # (M, H + 1)
    future = marg[:, -1:] - marg[:, :-1]
    return np.mean(future / (2.0 * (t_all - hs))[None, :], axis=1)
