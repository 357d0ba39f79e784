"""Gaussian conditioning of whole trajectories on an observed prefix, at every horizon.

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
one triangular solve against the identity per component) is formed once; the
covariance itself is never inverted.

These are functions of the components' arrays (``means`` (K, D), ``covs`` (K, D, D),
their factors ``chol`` (K, D, D), sigma^2 ``noise``) and of the queries; they know no
class, no weighting and no estimator. The Gaussian mixture experts
(``topotorch.lowlevel``) hold the arrays and the tables built from them, and weight
the components.
"""

from __future__ import annotations

import hashlib
import logging
import math

import numpy as np
import torch
from scipy.linalg import LinAlgError, cholesky, get_lapack_funcs, solve_triangular

from topotorch.distributions.runtime import blas_threads, torch_threads
from topotorch.errors import ConfigError, DataError

__all__ = [
    "conditional_means",
    "future_scale_tril",
    "identical_factor_groups",
    "inverse_factors",
    "noisy_cholesky",
    "prefix_log_likelihoods",
    "prefix_log_likelihoods_at",
    "prefix_logdet_table",
    "robust_cholesky",
    "same_covariance_groups",
    "solve_lower",
    "step_covariance_table",
    "trajectory_log_densities",
    "whitened_residuals",
    "whitening_table",
]

log = logging.getLogger(__name__)

LOG_2PI = math.log(2.0 * math.pi)


# ---------------------------------------------------------------- factors


def noisy_cholesky(covs: np.ndarray, noise: float) -> np.ndarray:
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


def robust_cholesky(c: np.ndarray) -> np.ndarray:
    """(K, D, D) lower Cholesky factors of symmetric PSD matrices, float64.

    One LAPACK factorisation per matrix, on one BLAS thread (these are small:
    extra threads only wait for a core on a busy machine); only a matrix that
    rounding left not positive definite gets a tiny relative jitter (1e-12 ..
    1e-6 of its mean variance), and, should that fail too, its eigenvalues floored.
    """
    c = 0.5 * (c + np.swapaxes(c, -1, -2))
    out = np.zeros_like(c)
    if c.shape[-1] == 0:
        return out
    eye = np.eye(c.shape[-1])
    with blas_threads(1):
        for i, ci in enumerate(c):
            scale = float(np.mean(np.diag(ci)))
            scale = scale if scale > 0 and math.isfinite(scale) else 1.0
            for rel in (0.0, 1e-12, 1e-10, 1e-8, 1e-6):
                try:
                    out[i] = cholesky(ci + rel * scale * eye if rel else ci, lower=True,
                                      check_finite=False)
                    if rel:
                        log.debug("covariance %d: Cholesky with jitter %.0e", i, rel)
                    break
                except np.linalg.LinAlgError:
                    continue
            else:
                vals, vecs = np.linalg.eigh(ci)
                floor = 1e-6 * scale
                fixed = (vecs * np.maximum(vals, floor)) @ vecs.T
                out[i] = cholesky(0.5 * (fixed + fixed.T) + floor * eye, lower=True)
                log.debug("covariance %d: eigenvalues floored at %.3g", i, floor)
    return out


def inverse_factors(chol: np.ndarray) -> np.ndarray:
    """L^{-1} of every lower factor of ``chol`` (K, D, D), batched."""
    k, dim, _ = chol.shape
    eye = torch.from_numpy(np.eye(dim)).expand(k, dim, dim)
    with torch_threads(1):  # many small solves: a second thread only waits for a core
        return torch.linalg.solve_triangular(torch.from_numpy(chol), eye,
                                             upper=False).numpy()


def same_covariance_groups(covs: np.ndarray) -> np.ndarray:
    """(K,) one label for all when every covariance is the same (a tied fit), else each
    component its own."""
    k = len(covs)
    if k > 1 and all(np.array_equal(covs[0], covs[c]) for c in range(1, k)):
        return np.zeros(k, dtype=np.int64)
    return np.arange(k)


def identical_factor_groups(chol: np.ndarray) -> list[np.ndarray]:
    """The components in groups of identical factors, by their digests (not a copy of
    each factor's bytes), in order of first appearance."""
    groups: dict[bytes, list[int]] = {}
    for c, factor in enumerate(chol):
        key = hashlib.blake2b(np.ascontiguousarray(factor)).digest()
        groups.setdefault(key, []).append(c)
    return [np.array(g) for g in groups.values()]


# ---------------------------------------------------------------- tables


def prefix_logdet_table(chol: np.ndarray) -> np.ndarray:
    """(K, T+1) log det of each prefix block of L (column t: the first t steps); an
    entry is -inf or not finite where a diagonal of L is zero or not finite."""
    k, dim, _ = chol.shape
    with np.errstate(divide="ignore"):
        steps = np.log(np.diagonal(chol, axis1=1, axis2=2)).reshape(k, dim // 2, 2).sum(-1)
    return np.concatenate([np.zeros((k, 1)), np.cumsum(steps, axis=1)], axis=1)


def whitening_table(chol: np.ndarray) -> np.ndarray:
    """(K, T, 2, 2T): ``[k, j, i]`` holds L[i, j] where j < i (the unobserved means)
    and L^{-1}[j, i] where j >= i (the observed posterior), so one cumulative sum
    serves both."""
    k, dim, _ = chol.shape
    linv = inverse_factors(chol)
    return (np.triu(np.swapaxes(chol, 1, 2), 1) + np.tril(linv)).reshape(k, dim // 2, 2, dim)


def _floor_blocks(c: np.ndarray, floor: float) -> np.ndarray:
    """Keep 2x2 blocks symmetric positive definite against rounding."""
    a = np.maximum(c[..., 0, 0], floor)
    d = np.maximum(c[..., 1, 1], floor)
    lim = np.sqrt(a * d) * (1.0 - 1e-9)
    b = np.clip(0.5 * (c[..., 0, 1] + c[..., 1, 0]), -lim, lim)
    return np.stack([np.stack([a, b], -1), np.stack([b, d], -1)], -2)


def step_covariance_table(chol: np.ndarray, linv: np.ndarray, covs: np.ndarray,
                          noise: float) -> np.ndarray:
    """(K, T+1, T, 2, 2) per-step covariance blocks for every horizon t = 0..T: the
    conditional covariance of step s given the first t noisy points (``linv``: L^{-1},
    lower)."""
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


def future_scale_tril(chol: np.ndarray, covs: np.ndarray, t_obs: int) -> np.ndarray:
    """(K, Du, Du) lower Cholesky factors of Cov(X_u | Y_o), Du = 2 (T - t_obs):
    Sigma_uu - L_uo L_uo^T, the same for every query (:func:`robust_cholesky`: a tiny
    relative jitter only where rounding left it not positive definite)."""
    o = 2 * int(t_obs)
    l_uo = chol[:, o:, :o]
    with blas_threads(1):
        cond = covs[:, o:, o:] - l_uo @ np.swapaxes(l_uo, 1, 2)
    return robust_cholesky(cond)


# ---------------------------------------------------------------- queries

_TRTRS = get_lapack_funcs("trtrs", dtype=np.float64)


def solve_lower(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """L^{-1} rhs for a lower-triangular float64 ``factor`` (D, D) and ``rhs`` (D, N):
    the LAPACK call scipy's ``solve_triangular(factor, rhs, lower=True)`` makes, without
    its checks, which cost about as much as the solve in the per-component loops of a
    one-query posterior (90 solves at T = 100, some 20 us of checks each).
    A C-ordered factor is passed as the upper factor of its transpose, as scipy does."""
    if factor.flags.f_contiguous:
        x, info = _TRTRS(factor, rhs, lower=1, trans=0)
    else:
        x, info = _TRTRS(factor.T, rhs, lower=0, trans=1)
    if info > 0:
        raise LinAlgError(f"singular matrix: resolution failed at diagonal {info - 1}")
    if info < 0:
        raise ValueError(f"illegal value in the {-info}-th argument of LAPACK's trtrs")
    return x


def whitened_residuals(y: np.ndarray, means: np.ndarray, chol: np.ndarray,
                       factor_groups: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(r, z), each (B, K, Dy): the residuals y - M_k of the flattened prefixes ``y``
    (B, Dy) and their whitening z = L_k^{-1} r by the leading Dy block of each factor.

    ``factor_groups`` lists the components that share one factor
    (:func:`identical_factor_groups`): one solve whitens the queries for all of them,
    L^{-1} (y - M_c) = L^{-1} y - L^{-1} M_c.
    """
    b, dy = y.shape
    # component-major so that each solve sees a Fortran-ordered right-hand side
    rk = np.ascontiguousarray(y[None, :, :] - means[:, None, :dy])  # (K, B, Dy)
    zk = np.empty_like(rk)
    if dy:
        # small solves: BLAS threads only add overhead (and stall on a busy machine)
        with blas_threads(1):
            for rows in factor_groups:
                factor = chol[rows[0], :dy, :dy]
                if len(rows) == 1:
                    zk[rows[0]] = solve_lower(factor, rk[rows[0]].T).T
                    continue
                rhs = np.concatenate([y.T, means[rows, :dy].T], axis=1)
                w = solve_lower(factor, rhs)
                wy, wmu = w[:, :b].T, w[:, b:].T
                for i in range(0, len(rows), 64):  # bounded temporaries
                    zk[rows[i:i + 64]] = wy[None] - wmu[i:i + 64, None]
    return np.swapaxes(rk, 0, 1), np.swapaxes(zk, 0, 1)  # (B, K, Dy) views


def prefix_log_likelihoods(y: np.ndarray, z: np.ndarray, logdet: np.ndarray,
                           horizons: np.ndarray) -> np.ndarray:
    """(B, H, K) log N(Y_o | M_o, Sigma_oo + sigma^2 I) of the first t points of each
    query, for every t of ``horizons`` (H,), from the whitened residuals ``z`` (B, K, Dy)
    of the prefixes ``y`` (B, Dy) and :func:`prefix_logdet_table` ``logdet``. A query
    too far from every component for its squared residual to be finite is a DataError
    naming it."""
    b, k, dy = z.shape
    with np.errstate(over="ignore", invalid="ignore"):
        zz = np.concatenate(
            [np.zeros((b, k, 1)), np.cumsum((z**2).reshape(b, k, dy // 2, 2).sum(-1), axis=2)],
            axis=2,
        )
    far = np.flatnonzero(~np.isfinite(zz[:, :, -1]).all(axis=1))
    if far.size:
        raise DataError(
            f"Y: observed points of queries {far[:10].tolist()} are too far from every "
            f"component to condition on (largest |coordinate| {np.abs(y[far]).max():.3g} m)"
        )
    loglik = -0.5 * zz[:, :, horizons] - logdet[None, :, horizons] - horizons * LOG_2PI
    return np.swapaxes(loglik, 1, 2)


def prefix_log_likelihoods_at(y: np.ndarray, means: np.ndarray, chol: np.ndarray,
                              factor_groups: list[np.ndarray], logdet: np.ndarray,
                              horizons: np.ndarray) -> np.ndarray:
    """(B, H, K) :func:`prefix_log_likelihoods` of the prefixes ``y`` (B, Dy) at
    ``horizons`` (H,) only, without forming the residuals.

    Per group of components sharing a factor, one solve whitens the queries and the
    means, both centred on the group's first mean (so that the norms below are of the
    size of the residuals, not of the coordinates); each component's squared residual
    over a block of steps is then |w_y|^2 - 2 w_y . w_k + |w_k|^2, the cross term one
    matrix product, instead of a pass over (B, K, Dy) residuals. What selection's scores
    need: the likelihoods at a few horizons, not the residuals every horizon's means do.
    """
    b, dy = y.shape
    k = len(means)
    hs = np.asarray(horizons, dtype=np.int64)
    cuts = np.unique(np.r_[0, 2 * hs])  # prefix lengths in coordinates, 0 first
    zz = np.zeros((b, k, len(cuts)))
    with blas_threads(1), np.errstate(over="ignore", invalid="ignore"):
        for rows in factor_groups:
            centre = means[rows[0], :dy]
            rhs = np.concatenate([(y - centre).T, (means[rows, :dy] - centre).T], axis=1)
            w = solve_lower(chol[rows[0], :dy, :dy], rhs)
            wy, wm = w[:, :b], w[:, b:]
            for j in range(1, len(cuts)):
                blk = slice(int(cuts[j - 1]), int(cuts[j]))
                part = (wy[blk] ** 2).sum(0)[:, None] - 2.0 * (wy[blk].T @ wm[blk])
                part += (wm[blk] ** 2).sum(0)[None]
                zz[:, rows, j] = np.maximum(part, 0.0)  # rounding below 0 at a mean
        zz = np.cumsum(zz, axis=2)
    far = np.flatnonzero(~np.isfinite(zz[:, :, -1]).all(axis=1))
    if far.size:
        raise DataError(
            f"Y: observed points of queries {far[:10].tolist()} are too far from every "
            f"component to condition on (largest |coordinate| {np.abs(y[far]).max():.3g} m)"
        )
    at = np.searchsorted(cuts, 2 * hs)
    loglik = -0.5 * zz[:, :, at] - logdet[None, :, hs] - hs * LOG_2PI
    return np.swapaxes(loglik, 1, 2)


def conditional_means(horizons: np.ndarray, y: np.ndarray, r: np.ndarray, z: np.ndarray,
                      means: np.ndarray, chol: np.ndarray, table: np.ndarray,
                      noise: float):
    """Yield ``(j, means (B, K, D))`` per horizon ``horizons[j]``, in increasing horizon
    order: every component's conditional mean of each query given its first t points
    (the observed steps the posterior of the noise-free positions). The array is reused
    between yields (copy to keep).

    ``table`` is :func:`whitening_table`. The running sum over observed entries j' of
    table[k, j'] z[b, k, j'] gives both the unobserved means (L_uo z_o) and the observed
    posterior (L_oo^-T z_o); each horizon adds the steps since the one before in one
    batched product: one horizon is one direct product, and a grid of horizons costs
    what its longest one does alone.
    """
    b, (k, dim) = y.shape[0], means.shape
    # sum_{j<i} L_ij z_j = r_i - L_ii z_i: the part of the running sum that
    # is not the observed-step sum
    offset = r - np.diagonal(chol, axis1=1, axis2=2)[None, :, : r.shape[2]] * z
    # component-major (k, b, .) so that each horizon's update is one batched matmul
    # accumulated in place (torch's baddbmm: no temporaries)
    zp = torch.from_numpy(np.ascontiguousarray(np.swapaxes(z, 0, 1)))
    pt = torch.from_numpy(table.reshape(k, dim, dim))
    running = torch.zeros((k, b, dim), dtype=torch.float64)
    run_v = running.permute(1, 0, 2)  # (b, k, dim) view of the same memory
    out = np.empty((b, k, dim))
    out_t, prior_t = torch.from_numpy(out), torch.from_numpy(means)[None]
    offset_t, y_t = torch.from_numpy(offset), torch.from_numpy(y)[:, None]
    done = 0
    for j in np.argsort(horizons, kind="stable"):
        o = 2 * int(horizons[j])
        # small products: one thread (more only wait for a core on a busy machine);
        # set per horizon, so the caller's count holds between the yields
        with torch_threads(1):
            if o > done:
                running.baddbmm_(zp[:, :, done:o], pt[:, done:o])
                done = o
            torch.add(run_v[..., o:], prior_t[..., o:], out=out_t[..., o:])
            if o:
                obs = out_t[..., :o]
                torch.sub(run_v[..., :o], offset_t[..., :o], out=obs)
                obs.mul_(-noise).add_(y_t[..., :o])
        yield int(j), out


def trajectory_log_densities(flat: np.ndarray, means: np.ndarray, chol: np.ndarray,
                             logdet: np.ndarray) -> np.ndarray:
    """(N, K) log N(x | M_k, Sigma_k + sigma^2 I) of whole flattened trajectories
    ``flat`` (N, D); ``logdet`` (K,) the log det of each whole factor."""
    n, k = len(flat), means.shape[0]
    z = np.empty((n, k, flat.shape[1]))
    for c in range(k):
        z[:, c] = solve_triangular(chol[c], (flat - means[c]).T, lower=True).T
    return -0.5 * (z**2).sum(-1) - logdet[None, :] - flat.shape[1] // 2 * LOG_2PI
