"""TrajectoryMixture: a batched Gaussian mixture over whole trajectories, and its sampler.

A component's unobserved block (the steps ``t_obs .. T-1``) is one Gaussian
over the time-major flattened future ``[x_t, y_t, x_{t+1}, y_{t+1}, ...]`` of
``Du = 2 (T - t_obs)`` entries. Experts that know its full covariance (the
GMMs, constant velocity) store the lower Cholesky factor of it in
``future_scale_tril``, so samples are whole coherent futures rather than
independent per-step jitter; :func:`sample_mixture` is the one sampler.
:class:`GridPosterior` holds the mixtures of a batch at several horizons at once
(what an expert's ``posterior_grid`` returns).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch.distributions import (
    Categorical,
    Independent,
    LowRankMultivariateNormal,
    MixtureSameFamily,
    MultivariateNormal,
)

from topotorch.distributions.runtime import torch_threads
from topotorch.errors import ConfigError, DataError
from topotorch.topology.words import Word

__all__ = ["GridPosterior", "TrajectoryMixture", "sample_mixture"]

# floats of gathered per-query factors held at once by sample_mixture (32 MiB)
_GATHER_FLOATS = 1 << 22


def _generator(generator: torch.Generator | None, seed: int | None) -> torch.Generator:
    if generator is not None:
        if not isinstance(generator, torch.Generator):
            raise TypeError(f"generator must be a torch.Generator, got {type(generator).__name__}")
        return generator
    return torch.Generator().manual_seed(0 if seed is None else int(seed))


def _tensor(a) -> torch.Tensor:
    """float64 tensor sharing memory with ``a`` (read-only arrays included: never written)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*NumPy array is not writable.*")
        return torch.as_tensor(np.asarray(a, dtype=np.float64))


def _chol2x2(c: torch.Tensor) -> torch.Tensor:
    """(..., 2, 2) lower factors of symmetric PSD 2x2 blocks (closed form, never NaN)."""
    a = c[..., 0, 0].clamp_min(0.0)
    b = 0.5 * (c[..., 0, 1] + c[..., 1, 0])
    d = c[..., 1, 1].clamp_min(0.0)
    l11 = torch.sqrt(a)
    l21 = torch.where(l11 > 0, b / torch.where(l11 > 0, l11, torch.ones_like(l11)), 0.0)
    l22 = torch.sqrt((d - l21 * l21).clamp_min(0.0))
    zero = torch.zeros_like(l11)
    return torch.stack([torch.stack([l11, zero], -1), torch.stack([l21, l22], -1)], -2)


def _check_t_obs(t_obs: int | None, n_steps: int) -> int | None:
    if t_obs is None:
        return None
    t = int(t_obs)
    if not 0 <= t <= n_steps:
        raise DataError(f"t_obs must be in [0, T={n_steps}], got {t_obs}")
    return t


def sample_mixture(
    log_weights: np.ndarray,
    means: np.ndarray,
    future_scale_tril: np.ndarray | None = None,
    covs: np.ndarray | None = None,
    t_obs: int | None = None,
    n: int = 1,
    generator: torch.Generator | None = None,
    seed: int | None = None,
    num_threads: int | None = 1,
    future_cov_factor: np.ndarray | None = None,
    future_cov_diag: np.ndarray | None = None,
) -> np.ndarray:
    """(n, B, T, 2) samples of B mixtures over trajectories of T points.

    Each draw picks a component from the weights ``exp(log_weights)`` (B, K)
    (a weight of exactly 0, log weight -inf, is never drawn), then:

    - observed steps ``s < t_obs`` are the component mean ``means`` (B, K, T, 2);
    - with ``future_scale_tril`` (1 or B, K, Du, Du), Du = 2 (T - t_obs), the
      unobserved steps are drawn jointly: mean + L eps over the time-major
      flattened future, eps ~ N(0, I) (coherent futures). Draws are grouped by
      component, so a query-independent factor (leading axis 1, the GMMs')
      costs one matmul per component for all queries and samples;
    - with a low-rank form instead, ``future_cov_factor`` G (B, K, Du, R) and
      ``future_cov_diag`` v (B, K) (covariance G G^T + v I, the conditional MDN's),
      the unobserved steps are mean + G eps_R + sqrt(v) eps_Du, as coherent;
    - without either, each unobserved step is drawn on its own from its 2x2
      block of ``covs`` (B, K, T, 2, 2) (block-diagonal: what the MDN gives,
      whose components carry no cross-step correlation). ``t_obs=None`` then
      draws every step.

    Randomness comes from ``generator`` (a torch.Generator) or else ``seed``
    (default 0), so the same call gives the same numbers. float64 throughout.
    ``num_threads`` caps torch's intra-op threads for the call (restored
    after; None leaves them): these matmuls are small, and on a busy machine
    a second thread that waits for a free core made calls 100x slower.
    """
    with torch_threads(num_threads):
        return _sample(log_weights, means, future_scale_tril, covs, t_obs, n, generator, seed,
                       future_cov_factor, future_cov_diag)


def _low_rank_noise(factor, diag, rows, comp, t_obs, t, gen) -> torch.Tensor:
    """(n, B, T - t_obs, 2) draws of G eps_R + sqrt(v) eps_Du for the drawn components."""
    g, v = _tensor(factor), _tensor(diag)
    n, b = comp.shape
    du = 2 * (t - t_obs)
    if g.ndim != 4 or g.shape[:3] != (b, v.shape[1], du) or v.shape != (b, g.shape[1]):
        raise DataError(f"future_cov_factor must have shape (B={b}, K, {du}, R) and "
                        f"future_cov_diag (B, K) for t_obs={t_obs}, T={t}; got "
                        f"{tuple(g.shape)} and {tuple(v.shape)}")
    picked = g[rows, comp]  # (n, B, Du, R)
    eps_r = torch.randn((n, b, g.shape[-1], 1), generator=gen, dtype=torch.float64)
    eps_d = torch.randn((n, b, du), generator=gen, dtype=torch.float64)
    noise = (picked @ eps_r)[..., 0] + v[rows, comp].clamp_min(0.0).sqrt()[..., None] * eps_d
    return noise.reshape(n, b, t - t_obs, 2)


def _sample(log_weights, means, future_scale_tril, covs, t_obs, n, generator, seed,
            future_cov_factor=None, future_cov_diag=None) -> np.ndarray:
    lw = np.asarray(log_weights, dtype=np.float64)
    mu = np.asarray(means, dtype=np.float64)
    if lw.ndim != 2 or mu.ndim != 4 or mu.shape[:2] != lw.shape or mu.shape[-1] != 2:
        raise DataError(
            f"log_weights (B, K) and means (B, K, T, 2) do not match: {lw.shape}, {mu.shape}"
        )
    if int(n) < 1:
        raise ConfigError(f"the number of samples n must be >= 1, got {n}")
    n = int(n)
    b, k, t, _ = mu.shape
    t_obs = _check_t_obs(t_obs, t)
    bad = np.flatnonzero(np.isnan(lw).any(1) | np.isposinf(lw).any(1) | ~np.isfinite(lw).any(1))
    if bad.size:
        raise DataError(
            f"log_weights of queries {bad[:10].tolist()} are NaN, +inf or all -inf"
        )
    gen = _generator(generator, seed)
    w = np.exp(lw - lw.max(axis=1, keepdims=True))  # exactly 0 where lw = -inf
    comp = torch.multinomial(torch.from_numpy(w), n, replacement=True, generator=gen).T  # (n, B)
    mu_t = _tensor(mu)
    rows = torch.arange(b)[None, :].expand(n, b)
    out = mu_t[rows, comp].clone()  # (n, B, T, 2)
    start = 0 if t_obs is None else t_obs
    if start >= t:
        return out.numpy()
    if future_scale_tril is None and future_cov_factor is not None:
        if t_obs is None or future_cov_diag is None:
            raise DataError("future_cov_factor needs t_obs and future_cov_diag")
        out[:, :, t_obs:] += _low_rank_noise(future_cov_factor, future_cov_diag, rows, comp,
                                             t_obs, t, gen)
        return out.numpy()
    if future_scale_tril is not None:
        if t_obs is None:
            raise DataError("future_scale_tril needs t_obs (the number of observed steps)")
        fac = _tensor(future_scale_tril)
        du = 2 * (t - t_obs)
        if fac.ndim != 4 or fac.shape[0] not in (1, b) or fac.shape[1:] != (k, du, du):
            raise DataError(
                f"future_scale_tril must have shape (1 or B={b}, K={k}, {du}, {du}) for "
                f"t_obs={t_obs}, T={t}; got {tuple(fac.shape)}"
            )
        flat_comp = comp.reshape(-1)
        m = flat_comp.numel()
        eps = torch.randn((m, du), generator=gen, dtype=torch.float64)
        noise = torch.empty_like(eps)
        order = torch.argsort(flat_comp, stable=True)
        counts = torch.bincount(flat_comp, minlength=k).tolist()
        lo = 0
        for c, cnt in enumerate(counts):
            if cnt == 0:
                continue
            idx = order[lo : lo + cnt]
            lo += cnt
            if fac.shape[0] == 1:
                noise[idx] = eps[idx] @ fac[0, c].T
            else:
                # per-query factors: gather them in bounded chunks (Du^2 floats per draw)
                q = rows.reshape(-1)[idx]  # the query of each draw
                step = max(1, _GATHER_FLOATS // (du * du))
                for j in range(0, cnt, step):
                    sl = idx[j : j + step]
                    noise[sl] = (fac[q[j : j + step], c] @ eps[sl, :, None])[..., 0]
        out[:, :, t_obs:] += noise.reshape(n, b, t - t_obs, 2)
        return out.numpy()
    if covs is None:
        raise DataError("sample_mixture needs future_scale_tril or covs")
    cv = torch.as_tensor(np.asarray(covs, dtype=np.float64))
    if cv.shape != (b, k, t, 2, 2):
        raise DataError(f"covs must have shape {(b, k, t, 2, 2)}, got {tuple(cv.shape)}")
    chol = _chol2x2(cv[:, :, start:])  # (B, K, Tu, 2, 2)
    lt = chol[rows, comp]  # (n, B, Tu, 2, 2)
    eps = torch.randn((n, b, t - start, 2), generator=gen, dtype=torch.float64)
    out[:, :, start:] += (lt @ eps[..., None])[..., 0]
    return out.numpy()


@dataclass
class TrajectoryMixture:
    """B queries, K components each, over trajectories of T points in the plane.

    Attributes:
        log_weights: (B, K) log mixture weights; each row log-sums to 0
            (-inf only as an exact zero weight).
        means: (B, K, T, 2) component mean trajectories.
        covs: (B, K, T, 2, 2) per-step covariance blocks (each step's marginal).
        component_class: (K,) index into ``classes`` of each component's
            homotopy class, -1 where a component has no class (naive GMM).
        classes: the words that ``component_class`` indexes.
        t_obs: the number of observed steps the mixture was conditioned on
            (None: unknown, every step is treated as unobserved).
        future_scale_tril: (1 or B, K, Du, Du), Du = 2 (T - t_obs): the lower
            Cholesky factor of each component's covariance of the whole
            unobserved block, time-major flattened ``[x_t, y_t, x_{t+1}, ...]``
            (leading axis 1 when it is the same for every query). None where
            the expert keeps only per-step blocks (the MDN); then samples and
            :meth:`to_distribution` treat the steps as independent. A
            zero-argument callable may stand in for the array: it is called on
            first access (the GMM experts pass one, so that a posterior whose
            samples nobody draws never pays for the Cholesky factors).
        future_cov_factor: (B, K, Du, R), with ``future_cov_diag`` (B, K): the
            unobserved block's covariance as G G^T + v I, low rank plus white noise
            (the conditional MDN's); samples and :meth:`to_distribution` use it
            directly, and ``future_scale_tril`` is its Cholesky factor, computed
            when first asked for.
    """

    log_weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    component_class: np.ndarray
    classes: list[Word] = field(default_factory=list)
    t_obs: int | None = None
    future_scale_tril: np.ndarray | None = None
    future_cov_factor: np.ndarray | None = None
    future_cov_diag: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.t_obs is not None:
            self.t_obs = _check_t_obs(self.t_obs, self.means.shape[2])
        if self.future_cov_factor is not None:
            if self.t_obs is None or self.future_cov_diag is None:
                raise DataError("future_cov_factor needs t_obs and future_cov_diag")
            if self.__dict__.get("_future_scale_tril") is None:
                self.__dict__["_future_scale_tril"] = self._low_rank_tril
        factor = self.__dict__.get("_future_scale_tril")
        if factor is not None:
            if self.t_obs is None:
                raise DataError("future_scale_tril needs t_obs (the number of observed steps)")
            if not callable(factor):
                self._check_factor(factor)

    def _check_factor(self, factor) -> None:
        du = 2 * (self.n_steps - self.t_obs)
        shape = np.shape(factor)
        if len(shape) != 4 or shape[0] not in (1, self.batch_size) or shape[1:] != (
            self.n_components,
            du,
            du,
        ):
            raise DataError(
                f"future_scale_tril must have shape (1 or B, K={self.n_components}, "
                f"{du}, {du}) for t_obs={self.t_obs}, T={self.n_steps}; got {shape}"
            )

    def _low_rank_tril(self) -> np.ndarray:
        """(B, K, Du, Du) Cholesky factors of G G^T + v I."""
        g = _tensor(self.future_cov_factor)
        v = _tensor(self.future_cov_diag)
        cov = g @ g.transpose(-1, -2) + v[..., None, None] * torch.eye(g.shape[2],
                                                                         dtype=g.dtype)
        return torch.linalg.cholesky(cov).numpy()

    @property
    def weights(self) -> np.ndarray:
        return np.exp(self.log_weights)

    @property
    def batch_size(self) -> int:
        return self.log_weights.shape[0]

    @property
    def n_components(self) -> int:
        return self.log_weights.shape[1]

    @property
    def n_steps(self) -> int:
        return self.means.shape[2]

    @property
    def is_coherent(self) -> bool:
        """True when the unobserved block has a joint factor (and at least one step)."""
        return (
            self.__dict__.get("_future_scale_tril") is not None
            and self.t_obs is not None
            and self.t_obs < self.n_steps
        )

    def top_component(self) -> np.ndarray:
        """(B,) index of the highest-weight component of each query."""
        return np.argmax(self.log_weights, axis=1)

    def class_log_probs(self) -> np.ndarray:
        """(B, len(classes)) log P(class) summed over each class's components."""
        out = np.full((self.batch_size, len(self.classes)), -np.inf)
        for c in range(len(self.classes)):
            sel = self.component_class == c
            if sel.any():
                out[:, c] = np.logaddexp.reduce(self.log_weights[:, sel], axis=1)
        return out

    def flatten_future(self, x: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, Du) the unobserved steps of trajectories ``x`` (B, T, 2), time-major flattened.

        The argument :meth:`to_distribution`'s ``log_prob`` takes when the mixture
        is coherent.
        """
        if self.t_obs is None:
            raise DataError("flatten_future needs t_obs (the number of observed steps)")
        x = torch.as_tensor(x, dtype=torch.float64)
        if x.ndim != 3 or x.shape[1:] != (self.n_steps, 2):
            raise DataError(f"x must have shape (B, T={self.n_steps}, 2), got {tuple(x.shape)}")
        return x[:, self.t_obs :].reshape(x.shape[0], -1)

    def to_distribution(self) -> MixtureSameFamily:
        """Per-query torch mixture: over the flattened future when coherent.

        When ``t_obs < T`` and ``future_scale_tril`` are set, a
        MixtureSameFamily over MultivariateNormal(scale_tril=...) of dimension
        Du = 2 (T - t_obs): ``log_prob`` takes the (B, Du) unobserved block
        (:meth:`flatten_future`) and gives its joint log-density, cross-step
        correlations included. Otherwise (no factor, e.g. the MDN, or nothing
        unobserved) the old form: a mixture over whole (T, 2) trajectories with
        independent steps within each component, ``log_prob`` of an x of shape
        (B, T, 2). :meth:`step_distribution` gives per-step log-likelihoods.
        """
        mix = Categorical(logits=torch.as_tensor(self.log_weights))
        if self.is_coherent and self.future_cov_factor is not None:
            b, k = self.batch_size, self.n_components
            loc = torch.as_tensor(self.means)[:, :, self.t_obs :].reshape(b, k, -1)
            diag = _tensor(self.future_cov_diag)[..., None].expand(b, k, loc.shape[-1])
            return MixtureSameFamily(mix, LowRankMultivariateNormal(
                loc, _tensor(self.future_cov_factor), diag.contiguous(), validate_args=False))
        if self.is_coherent:
            b, k = self.batch_size, self.n_components
            loc = torch.as_tensor(self.means)[:, :, self.t_obs :].reshape(b, k, -1)
            tril = _tensor(self.future_scale_tril)
            tril = tril.expand(b, k, *tril.shape[2:])
            return MixtureSameFamily(
                mix, MultivariateNormal(loc, scale_tril=tril, validate_args=False)
            )
        comp = Independent(
            MultivariateNormal(
                torch.as_tensor(self.means), covariance_matrix=torch.as_tensor(self.covs)
            ),
            1,
        )
        return MixtureSameFamily(mix, comp)

    def step_distribution(self) -> MixtureSameFamily:
        """Batch (B, T) of 2-D mixtures: the marginal of each step."""
        logits = torch.as_tensor(self.log_weights)[:, None, :].expand(-1, self.n_steps, -1)
        means = torch.as_tensor(self.means).permute(0, 2, 1, 3)
        covs = torch.as_tensor(self.covs).permute(0, 2, 1, 3, 4)
        return MixtureSameFamily(
            Categorical(logits=logits), MultivariateNormal(means, covariance_matrix=covs)
        )

    def moved(self, origin: np.ndarray, rotation: np.ndarray) -> TrajectoryMixture:
        """The mixture of ``origin[b] + rotation[b] @ x`` for each query b's trajectories x:
        a rigid motion per query (the way back from an agent-centric frame,
        :mod:`topotorch.data.frames`).

        Means are moved, every covariance rotated (the per-step blocks R C R^T, the
        unobserved block's low-rank factor row-block by row-block; its Cholesky factor
        refactored from the rotated covariance, on first use); weights are unchanged,
        so are log-densities of points moved alike.

        Parameters
        ----------
        origin : ndarray of shape (B, 2)
        rotation : ndarray of shape (B, 2, 2)
            Orthogonal matrices.
        """
        origin = np.asarray(origin, dtype=np.float64)
        rot = np.asarray(rotation, dtype=np.float64)
        b = self.batch_size
        if origin.shape != (b, 2) or rot.shape != (b, 2, 2):
            raise DataError(f"moved: origin (B={b}, 2) and rotation (B={b}, 2, 2) expected, "
                            f"got {origin.shape} and {rot.shape}")
        means = np.einsum("bij,bktj->bkti", rot, self.means) + origin[:, None, None, :]
        covs = np.einsum("bij,bktjl,bml->bktim", rot, self.covs, rot)

        def rotate_rows(a: np.ndarray) -> np.ndarray:  # (B, K, Du, R): (I kron R_b) a
            shape = a.shape
            a = np.broadcast_to(a, (b, *shape[1:])).reshape(b, shape[1], -1, 2, shape[-1])
            return np.einsum("bij,bknjr->bknir", rot, a).reshape(b, *shape[1:])

        factor = cov_factor = None
        if self.future_cov_factor is not None:
            cov_factor = rotate_rows(np.asarray(self.future_cov_factor, dtype=np.float64))
        elif self.__dict__.get("_future_scale_tril") is not None:
            def factor():
                root = _tensor(rotate_rows(np.asarray(self.future_scale_tril)))
                return torch.linalg.cholesky(root @ root.transpose(-1, -2)).numpy()
        return TrajectoryMixture(
            self.log_weights.copy(), means, covs, np.asarray(self.component_class).copy(),
            list(self.classes), self.t_obs, future_scale_tril=factor,
            future_cov_factor=cov_factor,
            future_cov_diag=None if self.future_cov_diag is None
            else np.asarray(self.future_cov_diag).copy())

    def sample(
        self, n: int, generator: torch.Generator | None = None, seed: int | None = None
    ) -> np.ndarray:
        """(n, B, T, 2) samples; see :func:`sample_mixture`.

        Coherent futures when ``future_scale_tril`` is set (observed steps at
        the component means); otherwise steps drawn independently from their
        2x2 blocks. ``generator`` or ``seed`` (default 0) makes it repeatable.
        """
        low_rank = self.future_cov_factor is not None  # drawn from directly, never factored
        return sample_mixture(
            self.log_weights,
            self.means,
            None if low_rank else self.future_scale_tril,
            self.covs,
            self.t_obs,
            n,
            generator=generator,
            seed=seed,
            future_cov_factor=self.future_cov_factor,
            future_cov_diag=self.future_cov_diag,
        )


def _get_future_scale_tril(self: TrajectoryMixture):
    factor = self.__dict__.get("_future_scale_tril")
    if callable(factor):  # computed on first use, then kept
        factor = np.asarray(factor())
        self._check_factor(factor)
        self.__dict__["_future_scale_tril"] = factor
    return factor


def _set_future_scale_tril(self: TrajectoryMixture, value) -> None:
    self.__dict__["_future_scale_tril"] = value


# a property over the dataclass field: the generated __init__ assigns through the setter
TrajectoryMixture.future_scale_tril = property(
    _get_future_scale_tril, _set_future_scale_tril,
    doc="(1 or B, K, Du, Du) lower Cholesky factor of the unobserved block, or None.",
)


@dataclass
class GridPosterior:
    """The posteriors of B queries at H horizons, as arrays over (query, horizon).

    What every expert's ``posterior_grid`` returns; :meth:`mixture` gives the
    :class:`TrajectoryMixture` of one horizon, the one ``posterior`` gives there.
    The arrays broadcast over their leading axes: the Gaussian mixtures' covariance
    blocks do not depend on the query, so their ``covs`` has a leading axis of 1.

    Attributes
    ----------
    horizons : ndarray of shape (H,)
        The observed steps of each horizon.
    log_weights : ndarray of shape (B, H, K)
        Normalised log weights (-inf only as an exact zero weight).
    means : ndarray of shape (B, H, K, T, 2)
        The components' conditional mean trajectories.
    covs : ndarray of shape (1 or B, H, K, T, 2, 2)
        Per-step covariance blocks.
    component_class : ndarray of shape (K,)
        Class index of each component, -1 for none.
    classes : list of Word
        The words ``component_class`` indexes.
    factors : callable or None
        ``t_obs -> (1 or B, K, Du, Du)``, the lower Cholesky factors of the
        unobserved block's covariance at that horizon (a mixture's
        ``future_scale_tril``), asked for when a mixture's samples are drawn; None
        where the expert keeps only per-step blocks.
    """

    horizons: np.ndarray
    log_weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    component_class: np.ndarray
    classes: list[Word]
    factors: Callable[[int], np.ndarray] | None = None

    def mixture(self, h: int) -> TrajectoryMixture:
        """The TrajectoryMixture of horizon index ``h`` (a copy; the factor is a read-only view)."""
        b = self.log_weights.shape[0]
        t_obs = int(self.horizons[h])
        fac = None
        if self.factors is not None:
            factors = self.factors
            fac = lambda: factors(t_obs)  # noqa: E731 - computed when first used
        return TrajectoryMixture(
            log_weights=self.log_weights[:, h].copy(),
            means=np.ascontiguousarray(self.means[:, h]),
            covs=np.broadcast_to(self.covs[:, h], (b, *self.covs.shape[2:])).copy(),
            component_class=self.component_class.copy(),
            classes=list(self.classes),
            t_obs=t_obs,
            future_scale_tril=fac,
        )
