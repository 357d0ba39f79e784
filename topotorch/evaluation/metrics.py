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
    "COVERAGE_DRAWS",
    "COVERAGE_LEVELS",
    "class_accuracy",
    "coverage",
    "cuts_obstacle",
    "energy_score",
    "fde",
    "kld",
    "min_ade_k",
    "min_ade_n",
    "min_fde_k",
    "min_fde_n",
    "nll",
    "region_mass",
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


def _heaviest_components(lw, means, factors, at_least: int):
    """Each query's m heaviest components, in their order in the mixture: ``lw`` (B, m),
    ``means`` (B, m, T, 2) and the blocks' factors (each (B, m, T)) of ``lw`` (B, K),
    ``means`` (B, K, T, 2) and ``factors`` (each broadcasting to (B, K, T)).

    m is the most components of positive weight any query has, and at least
    ``at_least`` (the top-k metrics'): a component of weight exactly 0 adds exactly
    nothing to a metric's sums over components, so after a few observed steps, when
    most are ruled out, the metrics take a fraction of the work and give the same
    numbers. The arrays as they are when every component is needed.
    """
    b, k = lw.shape
    with np.errstate(under="ignore"):
        heavy = int(np.max(np.sum(np.exp(lw) > 0, axis=-1), initial=0))
    m = min(k, max(heavy, int(at_least), 1))
    if m == k:
        return lw, means, factors
    keep = np.sort(np.argsort(-lw, axis=-1, kind="stable")[:, :m], axis=-1)  # (B, m)
    rows = np.arange(b)[:, None]
    t = means.shape[-2]
    means = np.broadcast_to(means, (b, k, t, 2))[rows, keep]
    factors = tuple(np.broadcast_to(f, (b, k, t))[rows, keep] for f in factors)
    return lw[rows, keep], means, factors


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


def _step_mahalanobis(truth, means, covs=None, factors=None) -> tuple[np.ndarray, np.ndarray]:
    """Squared 2x2-block Mahalanobis distances (..., K, T) and log det of each block's factor,
    from the blocks ``covs`` or their :func:`_block_factors` ``factors``."""
    a11, a21, a22, log_det = _block_factors(covs) if factors is None else factors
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
    return _masked_mean(-_log_density(lw, maha, log_det), steps)


def _log_density(lw, maha, log_det) -> np.ndarray:
    """(..., T) log of each step's mixture density at the truth, from the blocks' forms."""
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
    return np.log(np.sum(a, axis=-2)) + top[..., 0, :]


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


# --------------------------------------------------------------------------- calibration

# importance draws per point of the Monte Carlo part of :func:`region_mass`, where the
# bounds do not decide (on the toy run the mean coverage moves by < 5e-4 from 64 to 2048)
COVERAGE_DRAWS = 64
# the central regions whose coverage the evaluation reports
COVERAGE_LEVELS = {"coverage_50": 0.5, "coverage_90": 0.9}
# exp() arguments are clamped here: beyond it a term decides every comparison alone
_EXP_CLAMP = 700.0
# points x draws x components handled at once by the Monte Carlo part
_DRAW_BLOCK = 1 << 20
# components whose terms exp(s_k - maha_k / 2) <= exp(s_k) add up to less than this at a
# point are left out of its draws' density sums: they cannot move a sum across 1 but by
# this much
_NEGLIGIBLE = 1e-12
# components lighter than this share of their query's heaviest are left out of its region
# masses; their weight and a bound on their density enter the bounds instead, so that
# these stay bounds (after a few observed steps most of a mixture's components are here)
_NEGLIGIBLE_WEIGHT = 1e-30
_MASK64 = (1 << 64) - 1


def _exclusive_sums(v: np.ndarray) -> np.ndarray:
    """sum_{k != j} v_k over the last axis, from prefix and suffix sums (no cancellation)."""
    before = np.cumsum(v, axis=-1) - v
    after = np.cumsum(v[..., ::-1], axis=-1)[..., ::-1] - v
    # a cumulative sum minus its own term can round below 0 by an ulp; the terms are >= 0
    return np.maximum(before, 0.0) + np.maximum(after, 0.0)


def _mass_bounds(lw, log_peak, log_f, log_rest_peak):
    """What bounds the mass P(f(X) > c), c = f(y), of each point, per component j.

    ``lw`` (P, K) log weights, ``log_peak`` (P, K) log of each component's peak
    density w_j / (2 pi |L_j|), ``log_f`` (P,) log f(y), ``log_rest_peak`` (P,) log of
    a bound on the density of the mixture's components left out of ``lw`` (-inf if
    none). With s_j = log(peak_j / c),
    the part of N_j where w_j N_j alone exceeds c has mass A_j = 1 - exp(-s_j^+)
    (a 2-D Gaussian's r^2 / 2 is Exp(1)); beyond it, the others' densities add at most
    rho_j c = sum_{k != j} peak_k, so f > c needs r^2 / 2 - s_j^+ < delta_j =
    min(s_j, 0) - log(1 - rho_j) (inf where rho_j >= 1). Returns s, A, delta and the
    gap_j = w_j (1 - A_j)(1 - exp(-delta_j)): L = sum w A <= P <= L + sum gap (plus
    the left-out weight).
    """
    s = np.minimum(log_peak - log_f[:, None], _EXP_CLAMP)
    own = -np.expm1(-np.maximum(s, 0.0))
    rest = np.exp(np.minimum(log_rest_peak - log_f, _EXP_CLAMP))
    rho = _exclusive_sums(np.exp(s)) + rest[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(rho < 1.0, np.minimum(s, 0.0) - np.log1p(-np.minimum(rho, 1.0)),
                         np.inf)
    w = np.exp(lw)
    gap = np.where(w > 0, w * (1.0 - own) * -np.expm1(-np.maximum(delta, 0.0)), 0.0)
    lower = np.sum(np.where(w > 0, w * own, 0.0), axis=-1)
    return s, own, delta, gap, lower


_GOLDEN = 0x9E3779B97F4A7C15


def _mix64(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser over uint64 arrays (wrapping arithmetic)."""
    z = z ^ (z >> np.uint64(30))
    z = z * np.uint64(0xBF58476D1CE4E5B9)
    z = z ^ (z >> np.uint64(27))
    z = z * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _uniforms(queries: np.ndarray, steps: np.ndarray, n_draws: int,
              key: Sequence[int]) -> torch.Tensor:
    """(P, n_draws, 3) uniforms in [0, 1) for the points (``queries``, ``steps``) (P,).

    Counter-based: each is a hash of the ints ``key``, its point and its own index, so
    that a point's draws depend on nothing else, neither the other queries scored nor
    which of its query's other points need draws.
    """
    with np.errstate(over="ignore"):
        state = np.uint64(0)
        for v in key:
            state = _mix64(np.uint64((int(state) + _GOLDEN + int(v)) & _MASK64))
        point = _mix64(state + np.uint64(_GOLDEN) + np.asarray(queries, dtype=np.uint64))
        point = _mix64(point + np.uint64(_GOLDEN) + np.asarray(steps, dtype=np.uint64))
        count = np.arange(1, 2 * int(n_draws) + 1, dtype=np.uint64) * np.uint64(_GOLDEN)
        bits = _mix64(point[:, None] + count).reshape(len(point), int(n_draws), 2)
    # two hashes a draw: the radius's uniform from 53 bits of one, the component's and
    # the angle's from 32 bits each of the other (finer than either needs)
    u = np.empty((len(point), int(n_draws), 3))
    u[..., 1] = (bits[..., 0] >> np.uint64(11)).astype(np.float64) * 2.0**-53
    u[..., 0] = (bits[..., 1] >> np.uint64(32)).astype(np.float64) * 2.0**-32
    u[..., 2] = (bits[..., 1] & np.uint64(0xFFFFFFFF)).astype(np.float64) * 2.0**-32
    return torch.from_numpy(u)


def _blocks(needed: np.ndarray, n_draws: int):
    """(lo, hi) runs of the sorted ``needed`` whose draws hold at most _DRAW_BLOCK terms."""
    lo, n = 0, len(needed)
    while lo < n:
        hi = min(n, lo + max(1, _DRAW_BLOCK // (n_draws * int(needed[lo]))))
        while hi > lo + 1 and (hi - lo) * n_draws * int(needed[hi - 1]) > _DRAW_BLOCK:
            hi = lo + (hi - lo) // 2
        yield lo, hi
        lo = hi


def _mc_share(s, delta, gap, means, l11, l21, l22, a11, a21, a22, u):
    """Share of the importance draws per point that land where f(X) > c.

    All arguments are per point and component, (P, K) (``means`` (P, K, 2)); ``u``
    (P, n, 3) uniforms. Component j is drawn with probability gap_j / sum(gap), then
    X = m_j + L_j z with z at angle theta ~ U(0, 2 pi) and r^2 / 2 = s_j^+ + E,
    E ~ Exp(1) truncated to [0, delta_j]: the part of N_j outside its own level set
    where f can still exceed c.
    """
    p_all, k = s.shape
    n_draws = u.shape[1]
    out = np.empty(p_all)
    cum = np.cumsum(gap, axis=-1)
    # the last component with a gap: where a rounded-up draw of the inverse CDF must stop
    last = k - 1 - np.argmax(gap[:, ::-1] > 0, axis=-1)
    # per point, its components by s, and how many of them the density sums need: the rest
    # add less than _NEGLIGIBLE together
    order = np.argsort(-s, axis=-1, kind="stable")
    ranked = np.take_along_axis(s, order, -1)
    tail = np.cumsum(np.exp(ranked[:, ::-1]), axis=-1)[:, ::-1]  # sum from rank m on
    needed = np.maximum(1, np.sum(tail >= _NEGLIGIBLE, axis=-1))
    by_need = np.argsort(needed, kind="stable")  # blocks of alike needs
    # what a draw reads of its component, gathered at once: expm1(-delta), s^+, L, mean
    drawn = np.stack([np.expm1(-delta), np.maximum(s, 0.0), l11, l21, l22,
                      means[..., 0], means[..., 1]], axis=-1)  # (P, K, 7)
    # what the density sums read of every component: mean, L^-1, s
    summed = np.stack([means[..., 0], means[..., 1], a11, a21, a22, s], axis=-1)  # (P, K, 6)
    for lo, hi in _blocks(needed[by_need], n_draws):
        sl = by_need[lo:hi]
        m_k = int(needed[sl].max())
        ui = u[torch.from_numpy(sl)]
        c = torch.from_numpy(cum[sl])
        pick = torch.searchsorted(c, ui[:, :, 0] * c[:, -1:], right=True)
        pick = torch.minimum(pick, torch.from_numpy(last[sl])[:, None])  # (P, n)
        at = torch.gather(torch.from_numpy(drawn[sl]), 1,
                          pick[..., None].expand(-1, -1, drawn.shape[-1])).unbind(-1)
        q, s_plus, f11, f21, f22, m0, m1 = at
        e = -torch.log1p(ui[:, :, 1] * q)
        r = torch.sqrt(2.0 * (s_plus + e))
        theta = ui[:, :, 2] * (2 * math.pi)
        z0, z1 = r * torch.cos(theta), r * torch.sin(theta)
        x0 = m0 + f11 * z0
        x1 = m1 + f21 * z0 + f22 * z1
        # (P, 1, m_k) each: the components the sums need
        km0, km1, k11, k21, k22, ks = torch.from_numpy(np.take_along_axis(
            summed[sl], order[sl, :m_k, None], 1)).unsqueeze(1).unbind(-1)

        # f(X) / c = sum_k exp(s_k - maha_k(X) / 2) over the components that can matter
        d0 = x0[..., None] - km0
        d1 = x1[..., None] - km1
        d1.mul_(k22)
        d1.addcmul_(d0, k21)
        d0.mul_(k11)
        d0.square_().add_(d1.square_()).mul_(-0.5)
        # s <= _EXP_CLAMP and maha >= 0: no overflow, and zero weights (s = -inf) add 0
        d0.add_(ks)
        above = d0.exp_().sum(-1) > 1.0
        out[sl] = above.to(torch.float64).mean(-1).numpy()
    return out


def _component_groups(lw):
    """Queries grouped by how many components their region masses need.

    Yields (queries (G,), components (G, m)): each query's m heaviest components, in
    their order in the mixture (so that the draws pick the same ones as over all K), m
    the power of 2 (or K) at or above its count of components of at least
    _NEGLIGIBLE_WEIGHT times its heaviest's weight.
    """
    n_comp = lw.shape[-1]
    top = np.max(lw, axis=-1, keepdims=True)
    heavy = np.sum(lw >= top + math.log(_NEGLIGIBLE_WEIGHT), axis=-1)
    size = np.minimum(n_comp, 2 ** np.ceil(np.log2(np.maximum(heavy, 1))).astype(int))
    order = np.argsort(-lw, axis=-1, kind="stable")
    for m in np.unique(size):
        queries = np.flatnonzero(size == m)
        yield queries, np.sort(order[queries, :m], axis=-1)


def _left_out(lw, log_det, steps, queries, comps):
    """The weight (G,) of the components of ``queries`` not in ``comps``, and the log of
    a bound (G,) on their density at any scored step: their peak densities' sum, each
    peak at its narrowest block from the query's first scored step on."""
    rest = np.ones((len(queries), lw.shape[-1]), dtype=bool)
    np.put_along_axis(rest, comps, False, axis=-1)
    if not rest.any():
        return np.zeros(len(queries)), np.full(len(queries), -np.inf)
    lw_rest = np.where(rest, lw[queries], -np.inf)
    # per component, the largest -log det from the query's first scored step on
    t = steps.shape[-1]
    after = np.arange(t) >= np.argmax(steps[queries], axis=-1)[:, None]  # (G, T)
    log_det = np.broadcast_to(log_det, (*lw.shape, t))[queries]
    sharpest = np.max(np.where(after[:, None], -log_det, -np.inf), axis=-1)
    with np.errstate(divide="ignore"):
        weight = np.sum(np.exp(lw_rest), axis=-1)
        top = np.max(lw_rest + sharpest, axis=-1)
        finite = np.isfinite(top)
        safe = np.where(finite, top, 0.0)
        log_peak = safe + np.log(np.sum(np.exp(lw_rest + sharpest - safe[:, None]), axis=-1))
    return weight, np.where(finite, log_peak - _LOG_2PI, -np.inf)


def _region_masses(lw, means, factors, log_f, steps, need, n_draws, key, queries):
    """Bounds and estimates of P(f(X) > f(y)) at the scored points.

    ``lw`` (B, K), ``means`` (B, K, T, 2), ``factors`` the blocks' :func:`_block_factors`
    (each broadcasting to (B, K, T)), ``log_f`` (B, T) log f(y); ``steps``
    (B, T) the points scored; ``need(lower, upper)`` which of them to estimate;
    ``key`` and ``queries`` (B,) the ints that seed each query's draws. Returns
    (lower, upper, estimate), each (B, T), NaN off ``steps`` (and the estimate NaN
    where not needed).
    """
    b, k, t = means.shape[:3]
    a11, a21, a22, log_det = factors
    steps = np.broadcast_to(np.asarray(steps, dtype=bool), (b, t))
    shape = (b, k, t)
    grids = [np.full((b, t), np.nan) for _ in range(3)]
    for group, comps in _component_groups(lw):
        bi, ti = np.nonzero(steps[group])
        if not bi.size:
            continue
        rest_w, rest_peak = _left_out(lw, log_det, steps, group, comps)
        pc = comps[bi]  # (P, m) each point's components
        qi = group[bi]

        def points(a, pc=pc, qi=qi, ti=ti):  # (B, K, T)-broadcastable -> (P, m)
            return np.broadcast_to(a, shape)[qi[:, None], pc, ti[:, None]]

        lw_p = lw[qi[:, None], pc]
        log_peak = lw_p - (points(log_det) + _LOG_2PI)
        s, own, delta, gap, lower = _mass_bounds(lw_p, log_peak, log_f[qi, ti], rest_peak[bi])
        width = gap.sum(-1)
        upper = lower + width + rest_w[bi]
        est = np.full(len(bi), np.nan)
        todo = np.flatnonzero(need(lower, upper))
        exact = todo[width[todo] == 0]
        est[exact] = lower[exact]
        todo = todo[width[todo] > 0]
        if todo.size:
            at = (qi[todo, None], pc[todo], ti[todo, None])
            f11, f21, f22 = (np.broadcast_to(a, shape)[at] for a in (a11, a21, a22))
            l11, l22 = 1.0 / f11, 1.0 / f22
            u = _uniforms(np.asarray(queries)[qi[todo]], ti[todo], int(n_draws), key)
            m = np.broadcast_to(means, (*shape, 2))[at]
            share = _mc_share(s[todo], delta[todo], gap[todo], m,
                              l11, -f21 * l11 * l22, l22, f11, f21, f22, u)
            est[todo] = np.clip(lower[todo] + width[todo] * share, 0.0, 1.0)
        for grid, v in zip(grids, (lower, np.minimum(upper, 1.0), est), strict=True):
            grid[qi, ti] = v
    return tuple(grids)


def _mixture_parts(truth, mixture):
    """(lead, truth, lw, means, factors, maha) with the leading axes flattened to one;
    ``factors`` the blocks' :func:`_block_factors`."""
    lw, means, covs = _arrays(mixture)
    truth = np.asarray(truth, dtype=np.float64)
    lead = np.broadcast_shapes(truth.shape[:-2], lw.shape[:-1], means.shape[:-3],
                               covs.shape[:-4])
    k, t = means.shape[-3], means.shape[-2]
    # copies: torch shares (and may not share read-only) broadcast views
    truth = np.array(np.broadcast_to(truth, (*lead, t, 2)).reshape(-1, t, 2))
    lw = np.broadcast_to(lw, (*lead, k)).reshape(-1, k)
    means = np.array(np.broadcast_to(means, (*lead, k, t, 2)).reshape(-1, k, t, 2))
    covs = np.broadcast_to(covs, (*lead, k, t, 2, 2)).reshape(-1, k, t, 2, 2)
    factors = _block_factors(covs)
    maha, _ = _step_mahalanobis(truth, means, factors=factors)
    return lead, truth, lw, means, factors, maha


def region_mass(truth: np.ndarray, mixture, steps=None, n_draws: int = COVERAGE_DRAWS,
                seed: int = 0) -> np.ndarray:
    """(..., T) the mass of the highest-density region whose edge passes through each truth
    point: P_X(f(X) > f(y_t)) under the step's 2-D mixture f (its marginal at step t).

    The point is in the central p region of its step iff this is <= p (see
    :func:`coverage`). One component: exactly 1 - exp(-d^2 / 2), d the Mahalanobis
    distance. Several: L + (U - L) q, where L <= P <= U are the closed-form bounds of
    :func:`_mass_bounds` and q is the share of ``n_draws`` seeded importance draws of
    the region between them that lands in {f > f(y)} (an unbiased estimate of P with
    standard error at most (U - L) / (2 sqrt(n_draws)); exact where U = L). Each point's
    draws are a hash of ``seed``, its query (a flattened leading index) and its step, so
    they do not depend on which other points are scored. Components lighter than 1e-30
    of their query's heaviest are left out, their weight and a bound on their density
    added to the bounds. NaN where ``steps`` (..., T) is False.
    """
    lead, truth, lw, means, factors, maha = _mixture_parts(truth, mixture)
    steps = step_mask(truth.shape[1]) if steps is None else steps
    steps = np.broadcast_to(np.asarray(steps, dtype=bool), (*lead, truth.shape[1]))
    log_f = _log_density(lw, maha, factors[3])
    _, _, est = _region_masses(lw, means, factors, log_f, steps.reshape(len(lw), -1),
                               lambda lo, hi: np.ones(lo.shape, dtype=bool), int(n_draws),
                               (int(seed),), np.arange(len(lw)))
    return est.reshape(*lead, truth.shape[1])


def _covered_from(lw, means, factors, log_f, steps, levels, n_draws, key, queries):
    """(len(levels), B, T) whether each scored point is in each central region (NaN off
    ``steps``), estimating P(f(X) > f(y)) only where its bounds straddle a level; ``key``
    and ``queries`` as for :func:`_region_masses`."""
    levels = np.asarray(levels, dtype=np.float64)

    def undecided(lower, upper):
        return ((lower[:, None] <= levels) & (upper[:, None] > levels)).any(-1)

    lower, upper, est = _region_masses(lw, means, factors, log_f, steps, undecided,
                                       int(n_draws), key, queries)
    out = []
    for p in levels:
        inside = np.where(lower > p, 0.0, np.where(upper <= p, 1.0, (est <= p) * 1.0))
        out.append(np.where(np.isnan(lower), np.nan, inside))
    return np.stack(out)


def coverage(truth: np.ndarray, mixture, level: float = 0.9, steps=None,
             n_draws: int = COVERAGE_DRAWS, seed: int = 0) -> np.ndarray:
    """Share of the scored steps whose truth lies in the step's central ``level`` region.

    The central p region of a step's 2-D mixture f is its highest-density region of
    mass p: y is covered iff P_X(f(X) > f(y)) <= p (:func:`region_mass`). A calibrated
    forecaster covers a share p of the points. Mixtures of several components use the
    Monte Carlo estimate of :func:`region_mass` only at points whose closed-form bounds
    lie on both sides of ``level``; elsewhere the answer is exact. NaN where no step is
    scored.
    """
    if not 0.0 < float(level) < 1.0:
        raise ValueError(f"coverage level must be in (0, 1), got {level!r}")
    lead, truth, lw, means, factors, maha = _mixture_parts(truth, mixture)
    steps = step_mask(truth.shape[1]) if steps is None else steps
    steps = np.broadcast_to(np.asarray(steps, dtype=bool), (*lead, truth.shape[1]))
    log_f = _log_density(lw, maha, factors[3])
    inside = _covered_from(lw, means, factors, log_f, steps.reshape(len(lw), -1),
                           [float(level)], n_draws, (int(seed),), np.arange(len(lw)))[0]
    return _masked_mean(np.nan_to_num(inside), steps.reshape(len(lw), -1)).reshape(lead)


def energy_score(truth: np.ndarray, samples: np.ndarray, steps=None) -> np.ndarray:
    """The energy score of m sampled trajectories (m, ..., T, 2) at the truth (..., T, 2).

    ES = (1/m) sum_i ||X_i - y|| - 1/(2 m^2) sum_{i,j} ||X_i - X_j||, the norms over
    the scored steps (``steps`` (..., T)) flattened into one vector: the V-statistic
    form, the energy score of the samples' empirical distribution (>= 0 by the triangle
    inequality; its mean exceeds the predictive distribution's score by
    E||X - X'|| / (2m)). Lower is better; a proper score of the whole joint future.
    NaN where no step is scored or m < 2.
    """
    x = np.asarray(samples, dtype=np.float64)
    m = x.shape[0]
    truth = np.asarray(truth, dtype=np.float64)
    lead = np.broadcast_shapes(x.shape[1:-2], truth.shape[:-2])
    t = x.shape[-2]
    mask = step_mask(t) if steps is None else np.asarray(steps, dtype=bool)
    mask = np.broadcast_to(mask, (*lead, t))
    # residuals to the truth, zero off the scored steps: (..., m, D)
    d = (np.broadcast_to(x, (m, *lead, t, 2)) - truth) * mask[..., None]
    d = torch.from_numpy(np.ascontiguousarray(np.moveaxis(d, 0, -3).reshape(*lead, m, 2 * t)))
    sq = (d * d).sum(-1)  # (..., m)
    to_truth = sq.sqrt().mean(-1)
    gram = d @ d.transpose(-1, -2)
    pair = (sq[..., :, None] + sq[..., None, :] - 2.0 * gram).clamp_(min=0.0).sqrt_()
    pair.diagonal(dim1=-2, dim2=-1).zero_()
    out = (to_truth - pair.sum((-1, -2)) / (2.0 * m * m)).numpy()
    if m < 2:
        return np.full(lead, np.nan)
    return np.where(mask.any(-1), out, np.nan)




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
