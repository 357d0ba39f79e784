"""Trajectory metrics, per query, as the paper defines them, and their all-horizon driver.

Every metric takes the truth (..., T, 2) and a mixture: a
:class:`~topotorch.lowlevel.mixture.TrajectoryMixture`, or any object with
``log_weights`` (..., K), ``means`` (..., K, T, 2) and ``covs``
(..., K, T, 2, 2) whose leading axes broadcast against the truth's. Steps
are the T points of the whole trajectory (observed ones included), as in the
paper's sums over t.

Log weights of -inf mean weight exactly 0 (a class with P(h | p) = 0): such
components add nothing to AMD or NLL and are never the top or a top-k
component. No metric returns NaN or inf.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from topotorch.topology.words import Word

__all__ = [
    "LOG_FLOOR",
    "ade",
    "amd",
    "amd_sqrt",
    "fde",
    "horizon_metrics",
    "kld",
    "min_ade_k",
    "min_fde_k",
    "nll",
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


def ade(truth: np.ndarray, mixture) -> np.ndarray:
    """Mean over the T steps of the distance to the highest-weight component's mean."""
    lw, means, _ = _arrays(mixture)
    idx = np.argmax(lw, axis=-1)[..., None]
    return _distances(truth, _top_means(means, idx))[..., 0, :].mean(-1)


def fde(truth: np.ndarray, mixture) -> np.ndarray:
    """Distance at the last step to the highest-weight component's mean."""
    lw, means, _ = _arrays(mixture)
    idx = np.argmax(lw, axis=-1)[..., None]
    return _distances(truth[..., -1:, :], _top_means(means[..., -1:, :], idx))[..., 0, 0]


def _min_over_top_k(truth, mixture, k: int, final: bool) -> np.ndarray:
    lw, means, _ = _arrays(mixture)
    idx, alive = _top_k(lw, k)
    if final:
        err = _distances(truth[..., -1:, :], _top_means(means[..., -1:, :], idx))[..., 0]
    else:
        err = _distances(truth, _top_means(means, idx)).mean(-1)
    # the top component always has weight > 0, so the minimum is finite
    return np.min(np.where(alive, err, np.inf), axis=-1)


def min_ade_k(truth: np.ndarray, mixture, k: int = 5) -> np.ndarray:
    """Smallest ADE over the k highest-weight components (those with weight > 0)."""
    return _min_over_top_k(truth, mixture, k, final=False)


def min_fde_k(truth: np.ndarray, mixture, k: int = 5) -> np.ndarray:
    """Smallest FDE over the k highest-weight components (those with weight > 0)."""
    return _min_over_top_k(truth, mixture, k, final=True)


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


def _nll_from(lw, maha, log_det) -> np.ndarray:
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
    return -lse.mean(-1)


def amd(truth: np.ndarray, mixture) -> np.ndarray:
    """The paper's AMD: sum_k w_k (1/T) sum_t theta^T Sigma_t^{-1} theta (squared form)."""
    lw, means, covs = _arrays(mixture)
    maha, _ = _step_mahalanobis(truth, means, covs)
    return _weighted(lw, maha.mean(-1))


def amd_sqrt(truth: np.ndarray, mixture) -> np.ndarray:
    """AMD with the square root of each step's Mahalanobis form (the authors' code)."""
    lw, means, covs = _arrays(mixture)
    maha, _ = _step_mahalanobis(truth, means, covs)
    return _weighted(lw, np.sqrt(maha).mean(-1))


def nll(truth: np.ndarray, mixture) -> np.ndarray:
    """Per-step negative log-likelihood of the truth under each step's mixture, averaged."""
    lw, means, covs = _arrays(mixture)
    maha, log_det = _step_mahalanobis(truth, means, covs)
    return _nll_from(lw, maha, log_det)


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


def _metrics_of(truth, lw, means, covs, lw_full, k) -> dict[str, np.ndarray]:
    maha, log_det = _step_mahalanobis(truth, means, covs)
    idx, alive = _top_k(lw, k)
    err = _distances(truth, _top_means(means, idx))  # (..., k, T)
    ade_k = err.mean(-1)
    return {
        "ade": ade_k[..., 0],
        "fde": err[..., 0, -1],
        "amd": _weighted(lw, maha.mean(-1)),
        "amd_sqrt": _weighted(lw, np.sqrt(maha).mean(-1)),
        "kld": kld(lw_full, lw),
        "nll": _nll_from(lw, maha, log_det),
        "min_ade": np.min(np.where(alive, ade_k, np.inf), axis=-1),
        "min_fde": np.min(np.where(alive, err[..., -1], np.inf), axis=-1),
    }


METRIC_NAMES = ("ade", "fde", "amd", "amd_sqrt", "kld", "nll", "min_ade", "min_fde")


def horizon_metrics(
    expert,
    Y: np.ndarray,
    horizons: Sequence[int],
    class_probs: np.ndarray | None = None,
    candidates: Sequence[Word] | None = None,
    full_class_probs: np.ndarray | None = None,
    k: int = 5,
    chunk_size: int | None = None,
    progress: bool = False,
) -> dict[str, np.ndarray]:
    """Every metric of every query at every horizon: a dict of (N, H) arrays.

    Y (N, T, 2) is the truth, also observed (noisily) up to each horizon.
    ``class_probs`` (N, H, C) is P(h | p) over ``candidates`` at each horizon
    and ``full_class_probs`` (N, C) once the whole signature is known (the
    reference of KLD); None means the expert's training class frequencies.
    Experts with ``condition_grid`` (ClassGMM, NaiveGMM) do all horizons of
    a chunk at once; any other LowLevelExpert is asked ``posterior`` per horizon.
    """
    Y = np.asarray(Y, dtype=np.float64)
    hs = np.asarray(horizons, dtype=np.int64)
    n_steps = int(expert.n_steps_)
    if Y.ndim != 3 or Y.shape[1:] != (n_steps, 2):
        raise ValueError(f"Y must have shape (N, T={n_steps}, 2), got {Y.shape}")
    if hs.ndim != 1 or hs.size == 0:
        raise ValueError(f"horizons must be a non-empty 1-D list of ints, got {horizons!r}")
    n, h = len(Y), len(hs)
    if class_probs is not None:
        class_probs = np.asarray(class_probs, dtype=np.float64)
        if class_probs.ndim != 3 or class_probs.shape[:2] != (n, h):
            raise ValueError(
                f"class_probs must have shape (N={n}, H={h}, C), got {class_probs.shape}"
            )
    if full_class_probs is not None:
        full_class_probs = np.asarray(full_class_probs, dtype=np.float64)
        if full_class_probs.ndim != 2 or full_class_probs.shape[0] != n:
            raise ValueError(
                f"full_class_probs must have shape (N={n}, C), got {full_class_probs.shape}"
            )
    fast = hasattr(expert, "stream_grid")
    if chunk_size is None:
        if fast:
            # a handful of (B, K, T, 2) arrays per horizon, kept near cache size
            per_query = int(expert.n_components_) * n_steps * 2 * 8
            chunk_size = int(np.clip(3e6 // max(per_query, 1), 1, 256))
        else:
            chunk_size = 64
    out = {name: np.empty((n, h)) for name in METRIC_NAMES}
    starts = range(0, n, int(chunk_size))
    if progress:
        from tqdm.auto import tqdm

        starts = tqdm(starts, desc="horizon metrics", unit="chunk")
    for lo in starts:
        sl = slice(lo, min(lo + int(chunk_size), n))
        y = Y[sl]
        cp = None if class_probs is None else class_probs[sl]
        fcp = None if full_class_probs is None else full_class_probs[sl]
        if fast:
            lw_grid, full, per_horizon = expert.stream_grid(y, hs, cp, candidates, fcp)
            for j, means, covs in per_horizon:
                res = _metrics_of(y, lw_grid[:, j], means, covs, full, k)
                for name in METRIC_NAMES:
                    out[name][sl, j] = res[name]
        else:
            full = expert.posterior(y, n_steps, fcp, candidates).log_weights
            for j, t in enumerate(hs):
                mix = expert.posterior(y, int(t), None if cp is None else cp[:, j], candidates)
                res = _metrics_of(y, mix.log_weights, mix.means, mix.covs, full, k)
                for name in METRIC_NAMES:
                    out[name][sl, j] = res[name]
    return out
