"""Fitting one class's Gaussian mixture under a chosen covariance structure.

Every structure ends as plain float64 arrays (weights (k,), means (k, D),
full covariances (k, D, D)), which is what the conditioning needs:

- ``full``, ``diag``, ``tied``, ``spherical``: scikit-learn's GaussianMixture;
- ``shrunk``: responsibilities of a diagonal GaussianMixture, then per
  component the weighted sample covariance shrunk toward its diagonal with a
  Ledoit-Wolf style intensity (estimated from the data, in [0, 1]);
- ``lowrank``: hard assignments of a diagonal GaussianMixture, then per
  component scikit-learn's FactorAnalysis (low rank plus diagonal).

Time-coarsened fits are expanded to all T steps by linear interpolation in
time (:func:`interpolation_matrix`); fits over basis weights by the basis
(:mod:`topotorch.lowlevel.basis`). Either way the fitting here sees only the
reduced features.

Pooling strength across classes (``pooling="shrink"``): each component's
covariance S_k becomes w S_k + (1 - w) S_pooled with w = n_k / (n_k + kappa),
n_k the component's effective number of tracks (its weight times the class
size) and S_pooled the pooled *within-component* covariance of all training
tracks (:func:`pooled_within_covariance`: every track's scatter around the
means of its own class's components, weighted by its responsibilities,
summed over classes and divided by N - K degrees of freedom). A component
with fewer than two tracks' worth of weight has no spread of its own and
takes S_pooled (w = 0) whatever kappa is (:func:`shrinkage_weights`).
"""

from __future__ import annotations

import hashlib
import logging
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from sklearn.decomposition import FactorAnalysis
from sklearn.mixture import GaussianMixture

from topotorch.distributions import blas_threads
from topotorch.errors import ConfigError

log = logging.getLogger(__name__)

# FactorAnalysis takes one SVD of a component's members an iteration: exact (LAPACK) up
# to this many features, where it is several times cheaper than the randomized one,
# which pays only with many features
_EXACT_SVD_DIM = 64

__all__ = [
    "AUTO_STRUCTURES",
    "STRUCTURES",
    "ComponentParams",
    "forget_fits",
    "DEFAULT_KAPPA",
    "POOLINGS",
    "POOLING_GRID",
    "component_log_densities",
    "fit_structure",
    "interpolation_matrix",
    "mixture_log_likelihood",
    "n_parameters",
    "prefix_log_densities",
    "pooled_within_covariance",
    "shrink_covariances",
    "shrinkage_weights",
]

STRUCTURES = ("full", "diag", "tied", "spherical", "shrunk", "lowrank")
# what ``covariance="auto"`` chooses from by default. ``lowrank`` is the slowest (its
# factor analysis per component is about half of the default fit on Grand Central) and
# rarely wins, but where it wins, leaving it out made the naive GMM and ours predict worse
AUTO_STRUCTURES = ("full", "diag", "tied", "shrunk", "lowrank")
_SKLEARN = ("full", "diag", "tied", "spherical")
POOLINGS = ("none", "shrink")
# kappa values (in tracks) that a validation split chooses from
POOLING_GRID = (0.0, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0)
# kappa without validation tracks: a component of 3 tracks keeps half its own covariance
# (on toy subsamples of 8, 20 and 60 tracks per class, held-out likelihood was best at
# kappa 10, 3 and 0; 3 is within 0.1, 0 and 1.1 nats of those)
DEFAULT_KAPPA = 3.0
# components with less weight than this many tracks have no spread of their own
MIN_OWN_TRACKS = 2.0


@dataclass
class ComponentParams:
    """One class's mixture: weights (k,), means (k, D), covariances (k, D, D)."""

    weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    structure: str
    gmm: GaussianMixture
    n_factors: int = 0

    @property
    def n_components(self) -> int:
        return len(self.weights)


def _full_covariances(gmm: GaussianMixture, dim: int) -> np.ndarray:
    cov, kind, k = gmm.covariances_, gmm.covariance_type, gmm.n_components
    if kind == "full":
        return np.array(cov, dtype=np.float64)
    if kind == "tied":
        return np.repeat(np.asarray(cov, dtype=np.float64)[None], k, axis=0)
    if kind == "diag":
        return np.einsum("kd,de->kde", cov, np.eye(dim))
    return np.asarray(cov, dtype=np.float64)[:, None, None] * np.eye(dim)[None]


def _shrunk_covariance(X: np.ndarray, resp: np.ndarray, reg: float) -> tuple:
    """Weighted mean and covariance shrunk toward its diagonal (Ledoit-Wolf style)."""
    nk = resp.sum()
    mean = resp @ X / nk
    Xc = X - mean
    S = (resp[:, None] * Xc).T @ Xc / nk
    # Variance of each entry of S: weighted spread of x_i x_j around s_ij,
    # divided by the effective sample size of these weights.
    n_eff = nk**2 / max(float((resp**2).sum()), 1e-300)
    Xc2 = Xc**2
    pi = (resp[:, None] * Xc2).T @ Xc2 / nk - S**2
    off = ~np.eye(len(S), dtype=bool)
    denom = float((S[off] ** 2).sum())
    num = float(np.clip(pi[off], 0.0, None).sum()) / n_eff
    lam = 1.0 if denom <= 0.0 else float(np.clip(num / denom, 0.0, 1.0))
    cov = (1.0 - lam) * S + lam * np.diag(np.diag(S))
    cov[np.diag_indices_from(cov)] += reg
    return mean, cov


class _Kept:
    """The last results of a pure function, by key, up to ``budget`` bytes (least
    recently used first out)."""

    def __init__(self, budget: int) -> None:
        self.budget, self.used, self.items = budget, 0, OrderedDict()
        self.lock = threading.Lock()  # fits run in threads (the adapted expert's refits)

    def get(self, key):
        with self.lock:
            hit = self.items.get(key)
            if hit is not None:
                self.items.move_to_end(key)
                return hit[0]
            return None

    def put(self, key, value, nbytes: int):
        with self.lock:
            if key in self.items:  # another thread made the same fit meanwhile
                self.used -= self.items.pop(key)[1]
            self.items[key] = (value, nbytes)
            self.used += nbytes
            while self.used > self.budget and len(self.items) > 1:
                _, (_, gone) = self.items.popitem(last=False)
                self.used -= gone
        return value


# The mixtures fitted last, by their data and settings: "diag", "shrunk" and "lowrank"
# start from one diagonal EM, a class's fit at one count serves its structure choice and
# its allocation, and a basis chosen on validation is fitted again on the expert once
# chosen. Fits are pure functions of these inputs, and never mutated once made.
_FITS = _Kept(256 * 2**20)


def forget_fits() -> None:
    """Drop every kept fit, so that the next fits run their EM again (a benchmark timing
    a fit, or a caller releasing the memory)."""
    with _FITS.lock:
        _FITS.items.clear()
        _FITS.used = 0


def _digest(X: np.ndarray) -> tuple:
    return X.shape, hashlib.blake2b(np.ascontiguousarray(X).tobytes(),
                                    digest_size=16).digest()


def _em(X: np.ndarray, k: int, base: str, reg_covar: float, max_iter: int, n_init: int,
        random_state: int) -> GaussianMixture:
    """scikit-learn's EM of X (n, D), fitted once per data and settings."""
    key = ("em", _digest(X), k, base, float(reg_covar), int(max_iter), int(n_init),
           int(random_state))
    gmm = _FITS.get(key)
    if gmm is None:
        gmm = GaussianMixture(n_components=k, covariance_type=base, reg_covar=reg_covar,
                              max_iter=max_iter, n_init=n_init, random_state=random_state
                              ).fit(X)
        _FITS.put(key, gmm, sum(np.asarray(a).nbytes for a in (
            gmm.means_, gmm.covariances_, gmm.precisions_, gmm.precisions_cholesky_)))
    return gmm


def fit_structure(
    X: np.ndarray,
    n_components: int,
    structure: str,
    *,
    reg_covar: float = 1e-6,
    max_iter: int = 100,
    n_init: int = 1,
    random_state: int = 0,
    n_factors: int = 5,
) -> ComponentParams:
    """Fit a ``n_components`` mixture with covariance ``structure`` to X (n, D), once
    per data and settings (the fit asked for again is the one kept: read it, never
    change it)."""
    if structure not in STRUCTURES:
        raise ConfigError(f"covariance must be one of {STRUCTURES}, got {structure!r}")
    X = np.asarray(X, dtype=np.float64)
    key = ("params", _digest(X), int(n_components), structure, float(reg_covar),
           int(max_iter), int(n_init), int(random_state), int(n_factors))
    params = _FITS.get(key)
    if params is None:
        # one BLAS thread: a class's EM and factor analysis are many small products and
        # factorisations, for which a second thread costs more than it gives (on all of
        # Grand Central the factor analyses took 16.4 s with two threads, 2.0 s with
        # one; a 200-coordinate full EM 7.1 s and 5.9 s) and makes the fit depend on it
        with blas_threads(1):
            params = _fit_structure(X, n_components, structure, reg_covar, max_iter,
                                    n_init, random_state, n_factors)
        _FITS.put(key, params, params.means.nbytes + params.covs.nbytes)
    return params


def _fit_structure(X: np.ndarray, n_components: int, structure: str, reg_covar: float,
                   max_iter: int, n_init: int, random_state: int, n_factors: int
                   ) -> ComponentParams:
    n, dim = X.shape
    k = int(min(n_components, n))
    if k < 1:
        raise ValueError(f"cannot fit a mixture to {n} samples")
    if n == 1:
        # no EM on one sample (scikit-learn needs two): its mean is the sample, its
        # covariance reg_covar * I, for the caller to replace by a pooled one
        return ComponentParams(np.ones(1), X.copy(), reg_covar * np.eye(dim)[None],
                               structure, None)
    base = structure if structure in _SKLEARN else "diag"
    gmm = _em(X, k, base, reg_covar, max_iter, n_init, random_state)
    # copies: the EM is shared (``_em``), and "shrunk" and "lowrank" rewrite the means
    weights = np.array(gmm.weights_, dtype=np.float64)
    means = np.array(gmm.means_, dtype=np.float64)
    covs = _full_covariances(gmm, dim)
    rank = 0
    if structure == "shrunk":
        resp = gmm.predict_proba(X)
        for c in range(k):
            if resp[:, c].sum() > 1e-8:
                means[c], covs[c] = _shrunk_covariance(X, resp[:, c], reg_covar)
    elif structure == "lowrank":
        labels = gmm.predict(X)
        counts = np.bincount(labels, minlength=k)
        for c in range(k):
            members = X[labels == c]
            if len(members) < 2:
                continue  # too few to fit factors: keep the diagonal component
            rank = max(rank, min(n_factors, len(members) - 1))
            fa = FactorAnalysis(
                n_components=min(n_factors, len(members) - 1), random_state=random_state,
                svd_method="lapack" if dim <= _EXACT_SVD_DIM else "randomized",
            ).fit(members)
            means[c] = fa.mean_
            covs[c] = fa.get_covariance() + reg_covar * np.eye(dim)
        if counts.sum() > 0:
            weights = np.maximum(counts, 0) / counts.sum()
            # an empty component keeps a tiny weight rather than log(0)
            weights = np.where(counts > 0, weights, 1e-12)
            weights = weights / weights.sum()
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    return ComponentParams(weights, means, covs, structure, gmm, n_factors=rank)


def n_parameters(params: ComponentParams) -> int:
    """Free parameters of a fitted mixture, for BIC."""
    k, dim = params.means.shape
    per_cov = {
        "full": dim * (dim + 1) // 2,
        "shrunk": dim * (dim + 1) // 2,
        "diag": dim,
        "spherical": 1,
        "tied": 0,
        "lowrank": dim * params.n_factors + dim - params.n_factors * (params.n_factors - 1) // 2,
    }[params.structure]
    total = (k - 1) + k * dim + k * per_cov
    if params.structure == "tied":
        total += dim * (dim + 1) // 2
    return int(total)


def mixture_log_likelihood(
    X: np.ndarray, weights: np.ndarray, means: np.ndarray, covs: np.ndarray,
    noise: float | np.ndarray = 0.0,
) -> np.ndarray:
    """(n,) log density of X (n, D) under sum_k w_k N(m_k, C_k + noise I), via Cholesky.

    ``noise`` is a variance (times I) or a (D, D) noise covariance.
    """
    out = component_log_densities(X, weights, means, covs, noise)
    top = out.max(axis=0)
    return top + np.log(np.exp(out - top).sum(axis=0))


def component_log_densities(
    X: np.ndarray, weights: np.ndarray, means: np.ndarray, covs: np.ndarray,
    noise: float | np.ndarray = 0.0,
) -> np.ndarray:
    """(K, n) log w_k + log N(x_i | m_k, C_k + noise I), via Cholesky.

    ``noise`` is a variance (times I) or a (D, D) noise covariance.
    """
    X = np.asarray(X, dtype=np.float64)
    n, dim = X.shape
    out = np.empty((len(weights), n))
    with np.errstate(divide="ignore"):
        log_w = np.log(weights)
    if np.ndim(noise) == 0:
        extra = noise * np.eye(dim)
    else:
        extra = np.asarray(noise, dtype=np.float64)
        if extra.shape != (dim, dim):
            raise ValueError(f"noise must be a scalar or ({dim}, {dim}), got {extra.shape}")
    for c in range(len(weights)):
        L = cholesky(covs[c] + extra, lower=True)
        z = solve_triangular(L, (X - means[c]).T, lower=True)
        out[c] = (
            log_w[c]
            - 0.5 * (z**2).sum(axis=0)
            - np.log(np.diag(L)).sum()
            - 0.5 * dim * math.log(2.0 * math.pi)
        )
    return out


def prefix_log_densities(
    X: np.ndarray, log_weights: np.ndarray, means: np.ndarray, covs: np.ndarray,
    noise: float, steps: np.ndarray,
) -> np.ndarray:
    """(n, S, K) log w_k + log N(x_{1..t} | m_k, C_k + noise I) at every t of ``steps``.

    ``X`` (n, 2T) and ``means`` (K, 2T) are time-major flattened trajectories,
    ``covs`` (K, 2T, 2T). The first t points' density comes from the leading
    2t block, whose Cholesky factor is the leading block of the whole one: one
    factorisation and one triangular solve per component serve every t.
    """
    X = np.asarray(X, dtype=np.float64)
    n, dim = X.shape
    t_all = dim // 2
    steps = np.asarray(steps, dtype=np.int64)
    out = np.empty((n, len(steps), len(log_weights)))
    eye = np.eye(dim)
    with blas_threads(1):
        for c in range(len(log_weights)):
            L = cholesky(covs[c] + float(noise) * eye, lower=True)
            z = solve_triangular(L, (X - means[c]).T, lower=True, check_finite=False)
            zz = np.concatenate([np.zeros((1, n)),
                                 np.cumsum((z**2).reshape(t_all, 2, n).sum(1), axis=0)])
            logdet = np.concatenate([[0.0], np.cumsum(np.log(np.diag(L)).reshape(t_all, 2)
                                                      .sum(1))])
            out[:, :, c] = (log_weights[c] - 0.5 * zz[steps].T - logdet[steps][None]
                            - steps[None] * math.log(2.0 * math.pi))
    return out


def pooled_within_covariance(
    blocks: list[tuple[np.ndarray, ComponentParams]], reg_covar: float
) -> tuple[np.ndarray, str]:
    """The pooled within-component covariance (D, D) of every block's tracks, and its basis.

    ``blocks`` holds, per class, its tracks X_c (n_c, D) and its fitted mixture.
    S = sum_c sum_i sum_k r_ik (x_i - m_k)(x_i - m_k)^T / (N - K), r the
    responsibilities of the class's own fitted components (K of them in all).
    Where the components leave no degrees of freedom (N <= K: every component a
    single track) the scatter is taken around each class's mean (N - C), and
    failing that around the mean of all tracks (N - 1); ``reg_covar`` is added
    to the diagonal, so S is positive definite (reg_covar * I for one track).
    The basis is ``"components"``, ``"classes"``, ``"all"`` or ``"none"``.
    """
    dim = blocks[0][0].shape[1]
    n = sum(len(x) for x, _ in blocks)
    k = sum(p.n_components for _, p in blocks)
    scatter = np.zeros((dim, dim))
    if n > k:
        basis, dof = "components", n - k
        for x, p in blocks:
            if len(x) == 1:
                continue  # one track on its own mean: no scatter
            logd = component_log_densities(x, p.weights, p.means, p.covs)
            resp = np.exp(logd - logd.max(axis=0, keepdims=True))
            resp /= resp.sum(axis=0, keepdims=True)
            for c in range(p.n_components):
                xc = x - p.means[c]
                scatter += (resp[c][:, None] * xc).T @ xc
    elif n > len(blocks):
        basis, dof = "classes", n - len(blocks)
        for x, _ in blocks:
            xc = x - x.mean(axis=0)
            scatter += xc.T @ xc
    elif n > 1:
        basis, dof = "all", n - 1
        allx = np.concatenate([x for x, _ in blocks])
        xc = allx - allx.mean(axis=0)
        scatter = xc.T @ xc
    else:
        basis, dof = "none", 1
    cov = scatter / dof
    cov = 0.5 * (cov + cov.T)
    cov[np.diag_indices_from(cov)] += reg_covar
    return cov, basis


def shrinkage_weights(n_tracks: np.ndarray, kappa: float) -> np.ndarray:
    """w = n_k / (n_k + kappa) per component; 0 below two tracks' worth of weight."""
    n_tracks = np.asarray(n_tracks, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(kappa > 0, n_tracks / (n_tracks + kappa), 1.0)
    return np.where(n_tracks < MIN_OWN_TRACKS, 0.0, w)


def shrink_covariances(covs: np.ndarray, pooled: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(K, D, D) w_k C_k + (1 - w_k) S_pooled, exactly C_k where w_k = 1."""
    w = np.asarray(w, dtype=np.float64)[:, None, None]
    out = w * covs + (1.0 - w) * pooled[None]
    return np.where(w == 1.0, covs, out)


def interpolation_matrix(n_steps: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Coarse step indices and the (T, T') matrix interpolating them linearly to all T steps.

    The coarse steps are every ``stride``-th step plus the last one, so the
    endpoints are always modelled directly.
    """
    if stride < 1:
        raise ConfigError(f"time_stride must be >= 1, got {stride}")
    idx = np.unique(np.r_[np.arange(0, n_steps, stride), n_steps - 1])
    A = np.zeros((n_steps, len(idx)))
    for s in range(n_steps):
        j = int(np.searchsorted(idx, s, side="right")) - 1
        if idx[j] == s:
            A[s, j] = 1.0
        else:
            frac = (s - idx[j]) / (idx[j + 1] - idx[j])
            A[s, j], A[s, j + 1] = 1.0 - frac, frac
    return idx, A
