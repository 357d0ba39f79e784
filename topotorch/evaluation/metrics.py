"""Trajectory metrics, per query, as small pure functions over arrays.

Every mixture metric takes the truth (..., T, 2) and a mixture: a
:class:`~topotorch.distributions.TrajectoryMixture`, or any object with
``log_weights`` (..., K), ``means`` (..., K, T, 2) and ``covs``
(..., K, T, 2, 2) whose leading axes broadcast against the truth's. By
default the steps scored are the T points of the whole trajectory (observed
ones included), as in the paper's sums over t; ``steps``, a boolean
(..., T) mask, restricts them (the field's protocol scores the unobserved
steps only, and steps held at the exit point after a track ended are never
scored). A query with no step to score gets NaN: it is left out of every
summary, which counts what it kept.

Sample metrics (best-of-N) take samples (n, ..., T, 2); topology metrics
take paths (..., T, 2) and a :class:`~topotorch.topology.scene.Scene`.

Log weights of -inf mean weight exactly 0 (a class with P(h | p) = 0): such
components add nothing to AMD or NLL and are never the top or a top-k
component. No metric returns NaN or inf.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from topotorch.topology.geometry import segments_intersect
from topotorch.topology.words import Word

__all__ = [
    "LOG_FLOOR",
    "ade",
    "amd",
    "amd_sqrt",
    "class_accuracy",
    "cuts_obstacle",
    "fde",
    "kld",
    "min_ade_k",
    "min_ade_n",
    "min_fde_k",
    "min_fde_n",
    "nll",
    "step_mask",
]

LOG_FLOOR = math.log(np.finfo(np.float64).tiny)  # about -708: KLD's floor on log w_obs
_LOG_2PI = math.log(2.0 * math.pi)
_PIVOT_FLOOR = 1e-150


def _arrays(mixture):
    lw = np.asarray(mixture.log_weights, dtype=np.float64)
    means = np.asarray(mixture.means, dtype=np.float64)
    covs = np.asarray(mixture.covs, dtype=np.float64)
    return lw, means, covs


def _top_means(means: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """means (..., K, T, 2) at component indices idx (..., k) -> (..., k, T, 2)."""
    lead = np.broadcast_shapes(means.shape[:-3], idx.shape[:-1])
    means = np.broadcast_to(means, (*lead, *means.shape[-3:]))
    idx = np.broadcast_to(idx, (*lead, idx.shape[-1]))
    return np.take_along_axis(means, idx[..., None, None], axis=-3)


def _top_k(lw: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the k highest weights (..., k) and whether each has weight > 0."""
    k = max(1, min(int(k), lw.shape[-1]))
    idx = np.argsort(-lw, axis=-1, kind="stable")[..., :k]
    alive = np.isfinite(np.take_along_axis(lw, idx, axis=-1))
    return idx, alive


def _distances(truth: np.ndarray, means: np.ndarray) -> np.ndarray:
    """(..., k, T) Euclidean distances of truth (..., T, 2) to means (..., k, T, 2)."""
    d = np.asarray(truth, dtype=np.float64)[..., None, :, :] - means
    return np.sqrt(np.einsum("...i,...i->...", d, d))


def step_mask(n_steps: int, t_obs: int = 0, valid=None, future_only: bool = False) -> np.ndarray:
    """Which steps a metric scores: (..., T) bool.

    ``valid`` (..., T) marks real steps (None: all); ``future_only`` keeps the
    unobserved steps ``t_obs .. T-1`` (0-based) of the field's protocol.
    """
    mask = np.ones(int(n_steps), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    if future_only:
        mask = mask & (np.arange(int(n_steps)) >= int(t_obs))
    return mask


def _masked_mean(values: np.ndarray, steps) -> np.ndarray:
    """Mean over the last axis of the steps in ``steps`` (broadcast); NaN where none."""
    if steps is None:
        return values.mean(-1)
    w = np.broadcast_to(np.asarray(steps, dtype=bool), values.shape)
    count = w.sum(-1)
    total = np.where(w, values, 0.0).sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _last_step_error(err: np.ndarray, steps) -> np.ndarray:
    """err (..., T) at the last step in ``steps``; NaN where none."""
    if steps is None:
        return err[..., -1]
    w = np.broadcast_to(np.asarray(steps, dtype=bool), err.shape)
    t = err.shape[-1]
    last = t - 1 - np.argmax(w[..., ::-1], axis=-1)
    out = np.take_along_axis(err, last[..., None], axis=-1)[..., 0]
    return np.where(w.any(-1), out, np.nan)


def _step_arg(steps, lead_axes: int):
    """Insert component/sample axes into a (..., T) mask so it broadcasts against (..., k, T)."""
    if steps is None:
        return None
    m = np.asarray(steps, dtype=bool)
    return m.reshape(m.shape[:-1] + (1,) * lead_axes + m.shape[-1:])


def ade(truth: np.ndarray, mixture, steps=None) -> np.ndarray:
    """Mean over the scored steps of the distance to the highest-weight component's mean."""
    lw, means, _ = _arrays(mixture)
    idx = np.argmax(lw, axis=-1)[..., None]
    return _masked_mean(_distances(truth, _top_means(means, idx))[..., 0, :], steps)


def fde(truth: np.ndarray, mixture, steps=None) -> np.ndarray:
    """Distance at the last scored step to the highest-weight component's mean."""
    lw, means, _ = _arrays(mixture)
    idx = np.argmax(lw, axis=-1)[..., None]
    return _last_step_error(_distances(truth, _top_means(means, idx))[..., 0, :], steps)


def _min_over_top_k(truth, mixture, k: int, final: bool, steps) -> np.ndarray:
    lw, means, _ = _arrays(mixture)
    idx, alive = _top_k(lw, k)
    err = _distances(truth, _top_means(means, idx))  # (..., k, T)
    m = _step_arg(steps, 1)
    per = _last_step_error(err, m) if final else _masked_mean(err, m)
    # the top component always has weight > 0, so the minimum is finite (or NaN: no steps)
    return np.min(np.where(alive, per, np.inf), axis=-1)


def min_ade_k(truth: np.ndarray, mixture, k: int = 5, steps=None) -> np.ndarray:
    """Smallest ADE over the means of the k highest-weight components (weight > 0)."""
    return _min_over_top_k(truth, mixture, k, final=False, steps=steps)


def min_fde_k(truth: np.ndarray, mixture, k: int = 5, steps=None) -> np.ndarray:
    """Smallest FDE over the means of the k highest-weight components (weight > 0)."""
    return _min_over_top_k(truth, mixture, k, final=True, steps=steps)


def min_ade_n(truth: np.ndarray, samples: np.ndarray, steps=None) -> np.ndarray:
    """Best-of-N ADE: the smallest ADE over N sampled trajectories (n, ..., T, 2)."""
    s = np.asarray(samples, dtype=np.float64)
    d = s - np.asarray(truth, dtype=np.float64)[None]
    err = np.sqrt(np.einsum("...i,...i->...", d, d))  # (n, ..., T)
    return np.min(_masked_mean(err, steps), axis=0)


def min_fde_n(truth: np.ndarray, samples: np.ndarray, steps=None) -> np.ndarray:
    """Best-of-N FDE: the smallest distance at the last scored step over N samples."""
    s = np.asarray(samples, dtype=np.float64)
    d = s - np.asarray(truth, dtype=np.float64)[None]
    err = np.sqrt(np.einsum("...i,...i->...", d, d))
    return np.min(_last_step_error(err, steps), axis=0)


def _block_factors(covs: np.ndarray):
    """Closed-form 2x2 Cholesky of each block: 1/l11, -l21/(l11 l22), 1/l22 and log det L.

    The pivots are floored so that a rounding-level non-positive block
    cannot give NaN.
    """
    l11 = np.sqrt(np.maximum(covs[..., 0, 0], _PIVOT_FLOOR))
    l21 = 0.5 * (covs[..., 1, 0] + covs[..., 0, 1]) / l11
    l22 = np.sqrt(np.maximum(covs[..., 1, 1] - l21**2, _PIVOT_FLOOR))
    return 1.0 / l11, -l21 / (l11 * l22), 1.0 / l22, np.log(l11) + np.log(l22)


def _step_mahalanobis(truth, means, covs) -> tuple[np.ndarray, np.ndarray]:
    """Squared 2x2-block Mahalanobis distances (..., K, T) and log det of each block's factor."""
    a11, a21, a22, log_det = _block_factors(covs)
    truth = torch.from_numpy(np.asarray(truth, dtype=np.float64))
    means = torch.from_numpy(np.ascontiguousarray(means, dtype=np.float64))
    # whitened residual u = L^{-1} (x - m), one step at a time; torch for its
    # threaded, allocation-free in-place kernels on these large (..., K, T) arrays
    d0 = truth[..., None, :, 0] - means[..., 0]
    d1 = truth[..., None, :, 1] - means[..., 1]
    d1.mul_(torch.from_numpy(np.ascontiguousarray(a22)))
    d1.addcmul_(d0, torch.from_numpy(np.ascontiguousarray(a21)))
    d0.mul_(torch.from_numpy(np.ascontiguousarray(a11)))
    d0.square_().add_(d1.square_())
    return d0.numpy(), log_det


def _weighted(lw: np.ndarray, per_component: np.ndarray) -> np.ndarray:
    w = np.exp(lw)
    return np.sum(np.where(w > 0, w * per_component, 0.0), axis=-1)


def _nll_from(lw, maha, log_det, steps=None) -> np.ndarray:
    # log of w_k N(x_t | m_kt, S_kt), then a stable log-sum-exp over k
    a = maha * -0.5
    a += lw[..., None] - (log_det + _LOG_2PI)
    top = np.max(a, axis=-2, keepdims=True)
    a -= top
    # Terms more than 700 nats below the largest are clamped there: they add at most
    # K * 1e-304 to a sum that is >= 1, far below float64 resolution, and it keeps
    # exp and the sum off subnormal numbers (a slow path, and the bulk of this
    # metric's time). torch's float64 exp is several times faster than numpy's on
    # CPUs without AVX-512; from_numpy shares the buffer, so this is in place.
    ta = torch.from_numpy(a)
    ta.clamp_(min=-700.0).exp_()
    lse = np.log(np.sum(a, axis=-2)) + top[..., 0, :]
    return _masked_mean(-lse, steps)


def amd(truth: np.ndarray, mixture, steps=None) -> np.ndarray:
    """The paper's AMD: sum_k w_k (1/T) sum_t theta^T Sigma_t^{-1} theta (squared form)."""
    lw, means, covs = _arrays(mixture)
    maha, _ = _step_mahalanobis(truth, means, covs)
    return _weighted(lw, _masked_mean(maha, _step_arg(steps, 1)))


def amd_sqrt(truth: np.ndarray, mixture, steps=None) -> np.ndarray:
    """AMD with the square root of each step's Mahalanobis form (the authors' code)."""
    lw, means, covs = _arrays(mixture)
    maha, _ = _step_mahalanobis(truth, means, covs)
    return _weighted(lw, _masked_mean(np.sqrt(maha), _step_arg(steps, 1)))


def nll(truth: np.ndarray, mixture, steps=None) -> np.ndarray:
    """Per-step negative log-likelihood of the truth under each step's mixture, averaged."""
    lw, means, covs = _arrays(mixture)
    maha, log_det = _step_mahalanobis(truth, means, covs)
    return _nll_from(lw, maha, log_det, steps)


def kld(log_w_full: np.ndarray, log_w_obs: np.ndarray) -> np.ndarray:
    """KL(w_full || w_obs) over the last axis, from log weights.

    Components with w_full = 0 contribute 0; log w_obs is floored at
    :data:`LOG_FLOOR`, so a component ruled out by the prefix but not by the
    full trajectory costs about 708 nats per unit of weight instead of inf.
    """
    lf = np.asarray(log_w_full, dtype=np.float64)
    lo = np.maximum(np.asarray(log_w_obs, dtype=np.float64), LOG_FLOOR)
    p = np.exp(lf)
    safe_lf = np.where(p > 0, lf, 0.0)
    return np.maximum(np.sum(np.where(p > 0, p * (safe_lf - lo), 0.0), axis=-1), 0.0)




# --------------------------------------------------------------------------- topology


def cuts_obstacle(paths: np.ndarray, scene, steps=None) -> np.ndarray:
    """Whether each path (..., T, 2) enters or crosses an obstacle polygon: (...,) bool.

    With ``steps`` (..., T), only the scored part counts: its points, and the
    segments that end at a scored step (so the step from the last observed
    point into the future is included).
    """
    x = np.asarray(paths, dtype=np.float64)
    lead, t = x.shape[:-2], x.shape[-2]
    flat = x.reshape(-1, t, 2)
    n = len(flat)
    if steps is None:
        m = np.ones((n, t), dtype=bool)
    else:
        m = np.broadcast_to(np.asarray(steps, dtype=bool), (*lead, t)).reshape(n, t)
    out = np.zeros(n, dtype=bool)
    if not scene.n_obstacles or n == 0:
        return out.reshape(lead)
    out |= (scene.in_obstacle(flat) & m).any(-1)
    if t < 2:
        return out.reshape(lead)
    seg_a, seg_b = flat[:, :-1], flat[:, 1:]
    seg_on = m[:, 1:]
    for obs in scene.obstacles:
        poly = obs.polygon
        lo, hi = poly.min(0), poly.max(0)
        smin, smax = np.minimum(seg_a, seg_b), np.maximum(seg_a, seg_b)
        near = seg_on & (smin[..., 0] <= hi[0]) & (smax[..., 0] >= lo[0])
        near &= (smin[..., 1] <= hi[1]) & (smax[..., 1] >= lo[1])
        rows, cols = np.nonzero(near & ~out[:, None])
        if rows.size == 0:
            continue
        e1, e2 = poly, np.roll(poly, -1, axis=0)
        hit = segments_intersect(seg_a[rows, cols], seg_b[rows, cols], e1, e2).any(-1)
        out[rows[hit]] = True
    return out.reshape(lead)


def class_accuracy(paths: np.ndarray, words: Sequence[Word], scene) -> np.ndarray:
    """Whether each path's h-signature equals the true word: (..., N) bool for paths (..., N, T, 2).

    The trailing path axis matches ``words``; leading axes (samples) broadcast.
    """
    from topotorch.topology.signature import signatures
    from topotorch.topology.words import reduce

    x = np.asarray(paths, dtype=np.float64)
    lead, n, t = x.shape[:-3], x.shape[-3], x.shape[-2]
    if len(words) != n:
        raise ValueError(f"{len(words)} words for {n} paths")
    flat = x.reshape(-1, t, 2)
    got = signatures(flat, scene, on_collision="ignore") if len(flat) else []
    truth = [reduce(tuple(w)) for w in words]
    ok = np.array([g == truth[i % n] for i, g in enumerate(got)], dtype=bool)
    return ok.reshape(*lead, n)
