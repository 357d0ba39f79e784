"""Low-dimensional trajectory bases (ProMP style) for the per-class Gaussian mixtures.

A trajectory of T planar points is written per axis as x(t) = Phi w_x + r_x,
y(t) = Phi w_y + r_y, with Phi (T, n) a fixed basis over normalised time and
r the residual off its span. The mixtures are then fitted to the weights,
2n numbers per track, and expanded back to all T steps by the linear map
``expansion_matrix(Phi)`` (2T, 2n); see :class:`~topotorch.lowlevel.gmm.ClassGMM`.

Bases (:func:`basis_matrix`):

- ``bspline``: clamped cubic B-splines on uniform knots over normalised time
  s = t / (T - 1) in [0, 1]. Non-negative, a partition of unity at every
  step, the first and last function equal to 1 at the first and last step
  (the endpoints are interpolated). Needs ``n_basis >= 4`` (a cubic piece
  has four coefficients).
- ``dct``: DCT-II cosines, Phi[t, k] = c_k cos(pi k (2t + 1) / (2T)) with
  c_0 = sqrt(1 / T), c_k = sqrt(2 / T): orthonormal columns, the first one
  constant. Needs ``n_basis >= 2`` (a constant and at least the slowest cosine).

Both need ``n_basis <= T``. ``basis="auto"`` and ``n_basis="auto"`` leave the
choice to the validation split (:func:`basis_candidates` lists what is tried;
:mod:`topotorch.selection` tries it). Everything is float64 and uses the repository's
time-major flattening (x0, y0, x1, y1, ...); the weight vector is likewise
basis-major, axis-minor (wx0, wy0, wx1, wy1, ...), so that the expansion is
``kron(Phi, I2)``, the same form as the time-stride interpolation's
``kron(A, I2)``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from topotorch._params import is_integer
from topotorch.errors import ConfigError

__all__ = [
    "AUTO_BASES",
    "BASES",
    "DEFAULT_RIDGE",
    "N_BASIS_GRID",
    "basis_candidates",
    "basis_matrix",
    "check_basis",
    "expansion_matrix",
    "project",
    "projection_matrix",
    "reconstruct",
]

BASES = ("none", "bspline", "dct")
# what basis="auto" tries by default, and the sizes n_basis="auto" tries (clipped to T)
AUTO_BASES = ("none", "bspline")
N_BASIS_GRID = (6, 10, 16)
# smallest n_basis per basis
MIN_BASIS = {"bspline": 4, "dct": 2}
# ridge of the least-squares projection, relative to the mean diagonal of Phi^T Phi
DEFAULT_RIDGE = 1e-12
_DEGREE = 3


def check_basis(basis, n_basis, time_stride=1, owner: str = "ClassGMM",
                candidates=AUTO_BASES) -> None:
    """The rules that tie ``basis``, ``n_basis``, ``time_stride`` and ``candidates``
    together; a ConfigError naming the key.

    Each value on its own is checked by the estimator's constraints first (``basis`` one
    of :data:`BASES` or ``"auto"``, chosen from ``candidates``; ``n_basis`` an integer or
    ``"auto"``, chosen from :data:`N_BASIS_GRID`). Here: ``n_basis`` is at least the
    minimum of every basis it is used with (not checked when no basis is used), and a
    basis is not combined with ``time_stride > 1``. Its upper bound (the number of steps
    T) is checked by :func:`basis_matrix` at fit time.
    """
    used = [b for b in candidates if b != "none"] if basis == "auto" else (
        [] if basis == "none" else [basis])
    if not used:
        return
    if n_basis != "auto":
        for b in used:
            if int(n_basis) < MIN_BASIS[b]:
                raise ConfigError(
                    f"{owner}: n_basis must be >= {MIN_BASIS[b]} for basis={b!r}, got {n_basis}"
                )
    if int(time_stride) != 1:
        raise ConfigError(
            f"{owner}: basis={basis!r} cannot be combined with time_stride={time_stride} "
            "(both reduce the time axis; use one, or basis: none)"
        )


def basis_candidates(basis: str, n_basis, n_steps: int,
                     candidates=AUTO_BASES) -> list[tuple[str, int | None]]:
    """The (basis, n_basis) settings a fit tries, in order of preference on ties.

    A fixed basis and size give one setting; ``basis="auto"`` tries each of
    ``candidates`` (``"none"`` once, with n_basis None), and ``n_basis="auto"``
    each size of :data:`N_BASIS_GRID` that the basis allows and that is below
    ``n_steps`` (a basis of T functions spans everything: it is ``"none"``).
    """
    bases = list(candidates) if basis == "auto" else [basis]
    out: list[tuple[str, int | None]] = []
    for b in bases:
        if b == "none":
            out.append(("none", None))
            continue
        if n_basis != "auto":
            out.append((b, int(n_basis)))
            continue
        sizes = [n for n in N_BASIS_GRID if MIN_BASIS[b] <= n < n_steps]
        if not sizes and basis != "auto":
            # too few steps for the grid: the largest size short of T, or the smallest
            # allowed (which basis_matrix refuses with a clear message when T is below it)
            sizes = [max(MIN_BASIS[b], n_steps - 1)]
        out.extend((b, n) for n in sizes)
    return out or [("none", None)]


def _clamped_knots(n_basis: int) -> np.ndarray:
    """Clamped uniform knot vector on [0, 1] of a cubic spline with ``n_basis`` functions."""
    inner = np.linspace(0.0, 1.0, n_basis - _DEGREE + 1)
    return np.concatenate([np.zeros(_DEGREE), inner, np.ones(_DEGREE)])


def _bspline(s: np.ndarray, n_basis: int) -> np.ndarray:
    """(len(s), n_basis) cubic B-splines at s in [0, 1] by the Cox-de Boor recursion."""
    knots = _clamped_knots(n_basis)
    n_knots = len(knots)
    # degree 0: the indicator of the knot span [k_i, k_{i+1}); s = 1 goes to the last
    # non-empty span, so that the right end is covered too
    span = np.searchsorted(knots, s, side="right") - 1
    span = np.minimum(span, n_knots - _DEGREE - 2)
    B = np.zeros((len(s), n_knots - 1))
    B[np.arange(len(s)), span] = 1.0
    for d in range(1, _DEGREE + 1):
        m = n_knots - 1 - d
        left_den = knots[d:d + m] - knots[:m]
        right_den = knots[d + 1:d + 1 + m] - knots[1:1 + m]
        with np.errstate(divide="ignore", invalid="ignore"):
            left = np.where(left_den > 0, (s[:, None] - knots[:m]) / left_den, 0.0)
            right = np.where(right_den > 0, (knots[d + 1:d + 1 + m] - s[:, None]) / right_den,
                             0.0)
        B = left * B[:, :m] + right * B[:, 1:m + 1]
    return B


def basis_matrix(kind: str, n_steps: int, n_basis: int) -> np.ndarray:
    """(T, n_basis) float64 basis functions at the T steps of a trajectory.

    Parameters
    ----------
    kind : {"bspline", "dct"}
        Clamped cubic B-splines on uniform knots over normalised time (a
        partition of unity that interpolates the endpoints), or DCT-II
        cosines (orthonormal columns).
    n_steps : int
        T >= 2, the number of steps.
    n_basis : int
        Functions per axis: >= 4 for ``bspline``, >= 2 for ``dct``, and <= T.

    Returns
    -------
    ndarray of shape (T, n_basis)

    Raises
    ------
    ConfigError
        For an unknown ``kind`` or an ``n_basis`` / ``n_steps`` out of range.
    """
    if kind not in BASES[1:]:
        raise ConfigError(f"basis must be one of {BASES[1:]} to build a matrix, got {kind!r}")
    if not is_integer(n_steps, 2):
        raise ConfigError(f"n_steps must be an integer >= 2, got {n_steps!r}")
    if not is_integer(n_basis):
        raise ConfigError(f"n_basis must be an integer, got {n_basis!r}")
    n_steps, n_basis = int(n_steps), int(n_basis)
    if n_basis < MIN_BASIS[kind]:
        raise ConfigError(f"n_basis must be >= {MIN_BASIS[kind]} for basis={kind!r}, "
                          f"got {n_basis}")
    if n_basis > n_steps:
        raise ConfigError(f"n_basis={n_basis} exceeds the T={n_steps} steps of the trajectories")
    if kind == "bspline":
        s = np.arange(n_steps, dtype=np.float64) / (n_steps - 1)
        return _bspline(s, n_basis)
    t = np.arange(n_steps, dtype=np.float64)[:, None]
    k = np.arange(n_basis, dtype=np.float64)[None, :]
    phi = np.cos(np.pi * k * (2.0 * t + 1.0) / (2.0 * n_steps)) * np.sqrt(2.0 / n_steps)
    phi[:, 0] = np.sqrt(1.0 / n_steps)
    return phi


def projection_matrix(phi: np.ndarray, ridge: float = DEFAULT_RIDGE) -> np.ndarray:
    """(n, T) least-squares projection P = (Phi^T Phi + lambda I)^{-1} Phi^T.

    ``lambda = ridge`` times the mean diagonal of Phi^T Phi: a tiny ridge that
    keeps the normal equations well conditioned (solved by Cholesky) without
    visibly changing the fit; ``P Phi = I`` to about ``ridge / smallest
    eigenvalue``.
    """
    phi = np.asarray(phi, dtype=np.float64)
    gram = phi.T @ phi
    lam = float(ridge) * float(np.mean(np.diag(gram)))
    gram[np.diag_indices_from(gram)] += lam
    return cho_solve(cho_factor(gram, lower=True), phi.T)


def expansion_matrix(phi: np.ndarray) -> np.ndarray:
    """(2T, 2n) map of weight vectors to time-major flattened trajectories: kron(Phi, I2)."""
    return np.kron(np.asarray(phi, dtype=np.float64), np.eye(2))


def project(X: np.ndarray, phi: np.ndarray, ridge: float = DEFAULT_RIDGE) -> np.ndarray:
    """(N, 2n) weights of trajectories X (N, T, 2): least squares per axis (see
    :func:`projection_matrix`), basis-major, axis-minor (wx0, wy0, wx1, ...)."""
    X = np.asarray(X, dtype=np.float64)
    P = projection_matrix(phi, ridge)
    return np.einsum("kt,ntd->nkd", P, X).reshape(len(X), -1)


def reconstruct(W: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """(N, T, 2) trajectories Phi w of weights W (N, 2n) as :func:`project` gives them."""
    W = np.asarray(W, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    return np.einsum("tk,nkd->ntd", phi, W.reshape(len(W), phi.shape[1], 2))


def future_basis(n_future: int, n_basis: int) -> np.ndarray:
    """(n_future, n_basis) float64 cubic B-splines over the unobserved steps of a track.

    The steps after the last observed point are put at tau = i / n_future, i = 1 ..
    n_future, so one basis serves any number of future steps; of the ``n_basis + 1``
    clamped cubic B-splines on [0, 1], the first (the only one nonzero at tau = 0) is
    left out, so every function vanishes at the last observed point: a combination of
    them is a displacement from it, and smooth in time (the conditional MDN's).
    """
    if int(n_future) < 1:
        raise ConfigError(f"future_basis: n_future must be >= 1, got {n_future}")
    if int(n_basis) + 1 < MIN_BASIS["bspline"]:
        raise ConfigError(f"future_basis: n_basis must be >= {MIN_BASIS['bspline'] - 1}, "
                          f"got {n_basis}")
    tau = np.arange(1, int(n_future) + 1, dtype=np.float64) / int(n_future)
    return _bspline(tau, int(n_basis) + 1)[:, 1:]
