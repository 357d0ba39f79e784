"""The evaluation driver: every metric, every track, every horizon, for ours and each baseline.

A *horizon* is a number of observed points t. The paper's grid is every
``step_fraction`` of T; the field's is a list of absolute counts
(``t_obs=[8]``). Each horizon is labelled by what it really is: ``"24%"``
for t = 12 of T = 50, ``"t=8"`` for an absolute count.

Two protocols decide which steps the trajectory errors score:

- ``paper``: all T points, observed ones included (the paper's sums over t);
- ``future``: the unobserved steps t+1..T only (ADE, FDE, NLL and the
  best-of-N errors); AMD and KLD keep the paper's definitions.

Steps a track did not really take (held at its exit point after it ended,
under ``time_base=fixed_rate``) are never scored.

The summary gives each continuous metric's median per method and the paired
comparisons of medians; the field's tables report means, so ADE, FDE and the
best-of-N errors also get their means (``summary["means"]``) with paired
differences of means. Best-of-N is taken per agent: each scored track (an
ETH/UCY pedestrian-window) has its own best of its N samples. Where the tracks
carry groups (the pedestrian of each ETH/UCY window) every bootstrap resamples
whole groups, so that overlapping windows are not counted as independent.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from topotorch.data.trajectories import TrajectorySet
from topotorch.distributions import TrajectoryMixture, torch_threads
from topotorch.errors import ConfigError
from topotorch.evaluation import metrics as M
from topotorch.evaluation.stats import (
    ABSOLUTE_METRICS,
    PairedComparison,
    ShareDifference,
    group_codes,
    paired_bootstrap,
    paired_mean_difference,
    paired_share_difference,
)
from topotorch.topology.signature import partial_signatures
from topotorch.topology.words import Word, reduce

__all__ = [
    "BASE_METRICS",
    "CONTINUOUS_METRICS",
    "COVERAGE_METRICS",
    "HEADLINE_METRICS",
    "MAX_SAMPLE_BYTES",
    "MEAN_METRICS",
    "PROTOCOLS",
    "SHARE_METRICS",
    "EvaluationResult",
    "check_n_samples",
    "evaluate",
    "horizon_grid",
    "horizon_labels",
    "horizon_metrics",
    "method_name",
    "mixture_metrics",
    "oracle_class_probs",
    "progress_description",
]

HEADLINE_METRICS = ("ade", "amd", "kld")  # the paper's three
# readable names of the methods by their names in EvaluationResult.methods
METHOD_NAMES = {"ours": "ours", "naive": "naive GMM", "constant_velocity": "constant velocity",
                "oracle": "ours with the true class"}
# ours with P(h | p) = 1 on each track's true class: a bound, not a baseline
ORACLE = "oracle"
# the oracle bound's metrics (summary and log)
ORACLE_METRICS = ("ade", "fde", "amd", "nll", "min_ade_k")
SUMMARY_FRACTIONS = (0.25, 0.5, 0.75)
PROTOCOLS = ("paper", "future")
# per-track values, lower is better: summarised by medians, compared paired
CONTINUOUS_METRICS = (
    "ade", "fde", "amd", "amd_sqrt", "kld", "nll", "min_ade_k", "min_fde_k", "min_ade_n",
    "min_fde_n", "energy_score",
)
# per-track shares of the future points inside each step's central p region: summarised
# by their means and compared with p, not paired (neither more nor less is better)
COVERAGE_METRICS = tuple(M.COVERAGE_LEVELS)
# per-track shares in [0, 1]: summarised by their means
SHARE_METRICS = ("obstacle_cut", "obstacle_cut_samples", "class_accuracy",
                 "class_accuracy_samples")
# per-track errors whose means the summary reports beside the medians (the field's tables)
MEAN_METRICS = ("ade", "fde", "nll", "min_ade_n", "min_fde_n", "energy_score")
# what every mixture gets, without samples or a scene
BASE_METRICS = ("ade", "fde", "amd", "amd_sqrt", "kld", "nll", "min_ade_k", "min_fde_k",
                *COVERAGE_METRICS)
SIGNATURE_SUMMARY = ("log_loss", "top1_accuracy", "brier", "fallback_rate")
# where the high level's log-loss of the true class is reported, whatever the grid
CLASS_LOSS_FRACTIONS = (0.1, 0.25, 0.5)
# the bound on one query's best-of-N samples, n_samples x T x 2 float64 (1 GiB): the
# driver draws them a chunk of queries at a time, but never fewer than one query's, and
# holds a few arrays of that size at once (the draws, their noise, their errors)
MAX_SAMPLE_BYTES = 2**30
# with the seed and the horizon, what seeds each point's coverage draws (apart from the
# samples' stream, which they leave as it was)
COVERAGE_STREAM = 36

log = logging.getLogger(__name__)


def horizon_grid(n_steps: int, step_fraction: float = 0.05,
                 t_obs: Sequence[int] | None = None) -> np.ndarray:
    """Observed point counts: every ``step_fraction`` of T, or the absolute ``t_obs`` list."""
    if t_obs is not None:
        hs = np.asarray(list(t_obs) if not np.isscalar(t_obs) else [t_obs])
        if hs.size == 0 or not np.issubdtype(hs.dtype, np.integer):
            raise ConfigError(f"evaluation.t_obs must be a non-empty list of ints, got {t_obs!r}")
        if hs.min() < 1 or hs.max() > n_steps:
            raise ConfigError(
                f"evaluation.t_obs must lie in [1, T={n_steps}], got {hs.tolist()}"
            )
        return np.unique(hs.astype(int))
    if not 0 < step_fraction <= 1:
        raise ConfigError(f"evaluation.step_fraction must be in (0, 1], got {step_fraction}")
    if step_fraction * n_steps <= 1:
        # a step of at most one point: the rounded fractions hit every t from 1 to T (the
        # last fraction is within step_fraction / 2 of 1), and there are at most T
        # horizons, so 1 / step_fraction of them are never made (1e-12: 7.28 TiB)
        return np.arange(1, n_steps + 1)
    fractions = np.arange(1, int(round(1 / step_fraction)) + 1) * step_fraction
    return np.unique(np.clip(np.round(fractions * n_steps).astype(int), 1, n_steps))


def check_n_samples(n_samples: int, n_steps: int) -> None:
    """ConfigError naming ``evaluation.n_samples`` when one query's samples of T points
    exceed :data:`MAX_SAMPLE_BYTES`.

    That is the least the best-of-N metrics hold at once: the chunks of queries shrink
    as ``n_samples`` grows (to 2e5 sampled points, one query at the least), so neither
    the number of tracks scored nor the experts' components (their means are gathered
    into the samples' shape) raise it.
    """
    need = int(n_samples) * int(n_steps) * 2 * 8
    if need > MAX_SAMPLE_BYTES:
        raise ConfigError(
            f"evaluation.n_samples={n_samples}: one track's samples of T={n_steps} points take "
            f"{need / 2**30:.3g} GiB, above the bound of {MAX_SAMPLE_BYTES / 2**30:g} GiB; "
            f"use at most {MAX_SAMPLE_BYTES // (16 * int(n_steps))} samples (0: no best-of-N)")


def horizon_labels(horizons: Sequence[int], n_steps: int, absolute: bool = False) -> list[str]:
    """What each horizon is: ``"24%"`` (t of T, as a percentage) or ``"t=8"``."""
    if absolute:
        return [f"t={int(t)}" for t in horizons]
    return [f"{100.0 * int(t) / n_steps:.3g}%" for t in horizons]


def _mixture_of(lw, means, covs, t, factors):
    """A TrajectoryMixture at one horizon, with the expert's coherent future factor.

    ``covs`` (K, T, 2, 2) are the query-independent blocks that the expert's
    ``iter_posterior_grid`` yields; the
    metrics broadcast them over the queries, and sampling uses the factor.
    """
    factor = None if factors is None else factors(int(t))[None]
    k = lw.shape[1]
    return TrajectoryMixture(
        log_weights=lw, means=means, covs=covs, component_class=np.full(k, -1),
        t_obs=int(t), future_scale_tril=factor,
    )


def _per_horizon(expert, y, hs, cp, candidates, fcp, factors):
    """(log weights given all T points, iterator of (j, t, mixture)) for one chunk.

    Through the expert's ``iter_posterior_grid`` where it has one (the all-horizon
    hook of :class:`~topotorch.lowlevel.base.LowLevelExpert`), else ``posterior`` at
    each horizon.
    """
    if hasattr(expert, "iter_posterior_grid"):
        lw_grid, full, it = expert.iter_posterior_grid(y, hs, cp, candidates, fcp)

        def gen():
            for j, means, covs in it:
                yield j, int(hs[j]), _mixture_of(lw_grid[:, j], means, covs, hs[j], factors)

        return full, gen()
    full = expert.posterior(y, expert.n_steps_, fcp, candidates).log_weights

    def gen():
        for j, t in enumerate(hs):
            mix = expert.posterior(y, int(t), None if cp is None else cp[:, j], candidates)
            yield j, int(t), mix

    return full, gen()


def mixture_metrics(y, words, valid, t, mix, full_lw, *, protocol="paper", k=5, n_samples=0,
                    generator=None, scene=None, coverage_key=(0,),
                    queries=None) -> dict[str, np.ndarray]:
    """Every metric of a batch of queries y (B, T, 2) under their mixture at horizon t.

    ``full_lw`` (B, K) are the weights given all T points (KLD's reference);
    ``valid`` (B, T) or None; ``words`` and ``scene`` for the topology metrics.
    ``generator`` draws the samples (best-of-N, the energy score); the coverage's Monte
    Carlo draws are a hash of the ints ``coverage_key``, the query's index in ``queries``
    (B,) (default 0 .. B-1) and the step, so that neither moves the other and no point's
    coverage depends on the others in its batch.
    The metrics without samples or scene are :data:`BASE_METRICS`. Their torch kernels
    run on one thread (on these arrays more threads only wait for a core on a busy
    machine); the caller's count is restored on return.
    """
    with torch_threads(1):
        return _mixture_metrics(y, words, valid, t, mix, full_lw, protocol=protocol, k=k,
                                n_samples=n_samples, generator=generator, scene=scene,
                                coverage_key=coverage_key, queries=queries)


def _mixture_metrics(y, words, valid, t, mix, full_lw, *, protocol, k, n_samples, generator,
                     scene, coverage_key=(0,), queries=None) -> dict[str, np.ndarray]:
    n_steps = y.shape[1]
    if valid is None:
        valid = np.ones(y.shape[:2], dtype=bool)
    future = M.step_mask(n_steps, t, valid, future_only=True)
    scored = future if protocol == "future" else M.step_mask(n_steps, t, valid)
    lw_all, means, covs = M._arrays(mix)
    # the blocks' factors once per mixture (their (K, T) are shared by the queries), then
    # each query's components of positive weight: the others add nothing but work
    lw, means, factors = M._heaviest_components(lw_all, means, M._block_factors(covs), k)
    maha, log_det = M._step_mahalanobis(y, means, factors=factors)
    idx, alive = M._top_k(lw, k)
    err = M._distances(y, M._top_means(means, idx))  # (B, k, T)
    per_k = M._masked_mean(err, scored[:, None])
    last_k = M._last_step_error(err, scored[:, None])
    full_valid = M.step_mask(n_steps, t, valid)
    log_f = M._log_density(lw, maha, log_det)  # (B, T)
    out = {
        "ade": per_k[:, 0],
        "fde": last_k[:, 0],
        "amd": M._weighted(lw, M._masked_mean(maha, full_valid[:, None])),
        "amd_sqrt": M._weighted(lw, M._masked_mean(np.sqrt(maha), full_valid[:, None])),
        "kld": M.kld(full_lw, lw_all),
        "nll": M._masked_mean(-log_f, scored),
        "min_ade_k": np.min(np.where(alive, per_k, np.inf), axis=-1),
        "min_fde_k": np.min(np.where(alive, last_k, np.inf), axis=-1),
    }
    # coverage always of the future points (the observed ones are conditioned on)
    covered = M._covered_from(lw, means, factors, log_f, future,
                              list(M.COVERAGE_LEVELS.values()), M.COVERAGE_DRAWS,
                              tuple(coverage_key),
                              np.arange(len(y)) if queries is None else queries)
    for name, inside in zip(COVERAGE_METRICS, covered, strict=True):
        out[name] = M._masked_mean(np.nan_to_num(inside), future)
    top = M._top_means(means, idx[:, :1])[:, 0]  # (B, T, 2)
    if scene is not None:
        out["obstacle_cut"] = M.cuts_obstacle(top, scene, future).astype(float)
        out["class_accuracy"] = M.class_accuracy(top, words, scene).astype(float)
    if n_samples:
        samples = mix.sample(int(n_samples), generator=generator)  # (n, B, T, 2)
        out["min_ade_n"] = M.min_ade_n(y, samples, scored)
        out["min_fde_n"] = M.min_fde_n(y, samples, scored)
        if int(n_samples) >= 2:
            out["energy_score"] = M.energy_score(y, samples, future)
        if scene is not None:
            out["obstacle_cut_samples"] = M.cuts_obstacle(samples, scene, future).mean(0)
            out["class_accuracy_samples"] = M.class_accuracy(samples, words, scene).mean(0)
    if lw_all.shape[-1] == 1:
        # one component (constant velocity): the weights cannot move, KLD says nothing
        out["kld"] = np.full(len(y), np.nan)
    # a query with no step to score stays NaN; nothing else may be
    for name in ("amd", "amd_sqrt", "kld"):
        out[name] = np.where(np.isfinite(out[name]), out[name], np.nan)
    return out


def method_name(method: str) -> str:
    """A method's readable name: ``naive`` -> ``naive GMM``, other underscores as spaces."""
    return METHOD_NAMES.get(method, method.replace("_", " "))


def progress_description(method: str) -> str:
    """The progress bar's description while ``method`` is scored, e.g.
    ``naive GMM: horizon metrics``."""
    return f"{method_name(method)}: horizon metrics"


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
    *,
    protocol: str = "paper",
    valid: np.ndarray | None = None,
    n_samples: int = 0,
    seed: int = 0,
    words: Sequence[Word] | None = None,
    scene=None,
    method: str = "ours",
) -> dict[str, np.ndarray]:
    """Every metric of every query at every horizon: a dict of (N, H) arrays.

    Y (N, T, 2) is the truth, also observed (noisily) up to each horizon.
    ``class_probs`` (N, H, C) is P(h | p) over ``candidates`` at each horizon
    and ``full_class_probs`` (N, C) once the whole signature is known (the
    reference of KLD); None means the expert's training class frequencies.
    Experts with ``iter_posterior_grid`` (the Gaussian mixtures and the MDN) do
    all horizons of a chunk at once; any other expert is asked ``posterior`` per
    horizon.
    ``protocol`` and ``valid`` (N, T) choose the steps scored (see the module
    docstring); ``n_samples`` > 0 adds the best-of-N errors from coherent
    samples (seeded by ``seed``), and from 2 samples on their energy score; the
    coverage of the central regions (:data:`COVERAGE_METRICS`, of the future points
    whatever the protocol) draws from its own stream, seeded by ``seed`` too;
    ``scene`` and ``words`` add the topology metrics (``obstacle_cut`` and
    ``class_accuracy``, of the top component's mean path and of the samples).
    ``method`` names what is scored in the progress bar (``progress=True``).
    """
    Y = np.asarray(Y, dtype=np.float64)
    hs = np.asarray(horizons, dtype=np.int64)
    n_steps = int(expert.n_steps_)
    if protocol not in PROTOCOLS:
        raise ConfigError(f"evaluation.protocol must be one of {PROTOCOLS}, got {protocol!r}")
    if Y.ndim != 3 or Y.shape[1:] != (n_steps, 2):
        raise ValueError(f"Y must have shape (N, T={n_steps}, 2), got {Y.shape}")
    if hs.ndim != 1 or hs.size == 0:
        raise ValueError(f"horizons must be a non-empty 1-D list of ints, got {horizons!r}")
    check_n_samples(n_samples, n_steps)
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
    valid = np.ones((n, n_steps), bool) if valid is None else np.asarray(valid, dtype=bool)
    if scene is not None and (words is None or len(words) != n):
        raise ValueError("the topology metrics need one true word per query")
    fast = hasattr(expert, "iter_posterior_grid")
    if chunk_size is None:
        if fast:
            # a handful of (B, K, T, 2) arrays per horizon, kept near cache size
            per_query = int(expert.n_components_) * n_steps * 2 * 8
            chunk_size = int(np.clip(3e6 // max(per_query, 1), 1, 256))
        else:
            chunk_size = 64
        if n_samples:
            chunk_size = max(1, min(chunk_size, int(2e5 // (int(n_samples) * n_steps))))
    factors = None
    if n_samples and fast and hasattr(expert, "future_scale_tril"):
        # the coherent future factors do not depend on the query: one per horizon, kept
        # across chunks (the expert's own cache holds only a few)
        table = {int(t): expert.future_scale_tril(int(t)) for t in hs}
        factors = table.__getitem__
    out: dict[str, np.ndarray] = {}
    generator = torch.Generator().manual_seed(int(seed))
    starts = range(0, n, int(chunk_size))
    if progress:
        from tqdm.auto import tqdm

        starts = tqdm(starts, desc=progress_description(method), unit="chunk")
    for lo in starts:
        sl = slice(lo, min(lo + int(chunk_size), n))
        y = Y[sl]
        cp = None if class_probs is None else class_probs[sl]
        fcp = None if full_class_probs is None else full_class_probs[sl]
        w = None if words is None else list(words[sl])
        full, per_horizon = _per_horizon(expert, y, hs, cp, candidates, fcp, factors)
        for j, t, mix in per_horizon:
            res = mixture_metrics(y, w, valid[sl], t, mix, full, protocol=protocol, k=k,
                                 n_samples=n_samples, generator=generator, scene=scene,
                                 coverage_key=(int(seed), COVERAGE_STREAM, j),
                                 queries=np.arange(sl.start, sl.stop))
            for name, values in res.items():
                if name not in out:
                    out[name] = np.full((n, h), np.nan)
                out[name][sl, j] = values
    return out


def _number(value: float) -> float | None:
    """A comparison's figure for the CSV; None (an empty cell) where nothing was scored."""
    return None if value is None or np.isnan(value) else float(value)


@dataclass
class EvaluationResult:
    """Per-track metrics (N, H) per method, the signature metrics of ours, and their labels.

    ``methods`` holds ``"ours"`` and every baseline by name. NaN marks a track
    with no step to score at that horizon (the summaries leave it out and count
    what they kept).
    """

    horizons: np.ndarray
    n_steps: int
    methods: dict[str, dict[str, np.ndarray]]
    labels: list[str] = field(default_factory=list)
    protocol: str = "paper"
    signature: dict[str, np.ndarray] = field(default_factory=dict)
    class_probs: np.ndarray | None = None  # (N, H, C) P(h | p) of ours
    candidates: list[Word] = field(default_factory=list)
    partials: list[list[Word]] = field(default_factory=list)  # (N, H)
    ids: list[str] = field(default_factory=list)
    words: list[Word] = field(default_factory=list)
    absolute: bool = False
    # (N, 3) -log P(true class | p) at CLASS_LOSS_FRACTIONS of T, per track
    class_log_loss: np.ndarray | None = None
    # (N,) what each track is not independent of (an ETH/UCY window's pedestrian): the
    # bootstraps resample whole groups; None: every track its own
    groups: list[str] | None = None
    n_samples: int = 0  # N of the best-of-N errors (0: none)

    def __post_init__(self) -> None:
        if not self.labels:
            self.labels = horizon_labels(self.horizons, self.n_steps, self.absolute)
        if self.groups is not None:
            self.groups = [str(g) for g in self.groups]

    @property
    def fractions(self) -> np.ndarray:
        return np.asarray(self.horizons) / self.n_steps

    @property
    def baselines(self) -> list[str]:
        return [m for m in self.methods if m not in ("ours", ORACLE)]

    @property
    def n_tracks(self) -> int:
        return len(next(iter(self.methods["ours"].values())))

    def column(self, fraction: float) -> int:
        """Index of the horizon nearest ``fraction`` of T."""
        return int(np.argmin(np.abs(self.fractions - fraction)))

    def summary_columns(self, fractions: Sequence[float] = SUMMARY_FRACTIONS) -> list[int]:
        """The horizons the summary reports: every given one when absolute and few, else
        those nearest ``fractions`` of T."""
        if self.absolute and len(self.horizons) <= 5:
            return list(range(len(self.horizons)))
        return sorted({self.column(f) for f in fractions})

    def paired(self, baseline: str, metric: str, columns: Sequence[int] | None = None,
               n_resamples: int = 2000, seed: int = 0,
               method: str = "ours") -> list[PairedComparison]:
        """Paired comparisons of ``method`` (default ours) against ``baseline`` at each of
        ``columns`` (default all)."""
        cols = range(len(self.horizons)) if columns is None else columns
        base = self.methods[baseline][metric]
        ours = self.methods[method][metric]
        relative = metric not in ABSOLUTE_METRICS
        return [paired_bootstrap(base[:, j], ours[:, j], n_resamples, seed + j,
                                 relative=relative, groups=self.groups) for j in cols]

    def mean_differences(self, baseline: str, metric: str,
                         columns: Sequence[int] | None = None, n_resamples: int = 2000,
                         seed: int = 0, method: str = "ours") -> list:
        """Paired differences of the means (``baseline - method``) at each of ``columns``
        (default all), each a :class:`~topotorch.evaluation.stats.MeanDifference`."""
        cols = range(len(self.horizons)) if columns is None else columns
        base = self.methods[baseline][metric]
        ours = self.methods[method][metric]
        return [paired_mean_difference(base[:, j], ours[:, j], n_resamples, seed + j,
                                       groups=self.groups) for j in cols]

    def share_differences(self, baseline: str, metric: str, columns: Sequence[int] | None = None,
                          n_resamples: int = 2000, seed: int = 0) -> list[ShareDifference]:
        """Ours minus ``baseline`` of a topology share at each of ``columns`` (default all)."""
        cols = range(len(self.horizons)) if columns is None else columns
        base = self.methods[baseline][metric]
        ours = self.methods["ours"][metric]
        return [paired_share_difference(base[:, j], ours[:, j], n_resamples, seed + j,
                                        groups=self.groups) for j in cols]

    def _comparable(self, baseline: str, metric: str, cols: Sequence[int]) -> bool:
        """Whether ours and ``baseline`` both score ``metric`` on some track at one of
        ``cols``: a baseline without it (constant velocity has no KLD) gets no
        comparison, rather than one of NaNs."""
        if metric not in self.methods[baseline] or metric not in self.methods["ours"]:
            return False
        both = (np.isfinite(self.methods[baseline][metric][:, cols])
                & np.isfinite(self.methods["ours"][metric][:, cols]))
        return bool(both.any())

    def _means(self, cols: Sequence[int], n_resamples: int, seed: int) -> dict:
        """The means of :data:`MEAN_METRICS` per method, and ours against each baseline."""
        out: dict = {"methods": {}, "paired": {}}
        for method, metrics in self.methods.items():
            for name in MEAN_METRICS:
                if name not in metrics:
                    continue
                row = out["methods"].setdefault(method, {}).setdefault(name, {})
                for j in cols:
                    v = metrics[name][:, j]
                    ok = np.isfinite(v)
                    row[self.labels[j]] = float(np.mean(v[ok])) if ok.any() else None
        for b in self.baselines:
            for name in MEAN_METRICS:
                if not self._comparable(b, name, cols):
                    continue
                diffs = self.mean_differences(b, name, cols, n_resamples, seed)
                out["paired"].setdefault(b, {})[name] = {
                    self.labels[j]: d.to_dict() for j, d in zip(cols, diffs, strict=True)}
        return out

    def bootstrap_unit(self) -> dict:
        """What the bootstraps resample: ``groups`` (the tracks' groups, e.g. pedestrians)
        or ``tracks``, and how many of them there are."""
        if self.groups is None:
            return {"resamples": "tracks", "n_groups": self.n_tracks}
        return {"resamples": "groups", "n_groups": group_codes(self.groups)[1]}

    def summary(self, fractions: Sequence[float] = SUMMARY_FRACTIONS,
                n_resamples: int = 2000, seed: int = 0) -> dict:
        """Medians (shares for the topology metrics), paired comparisons with 95% CIs."""
        cols = self.summary_columns(fractions)
        out: dict = {"protocol": self.protocol, "n_steps": int(self.n_steps),
                     "horizons": {self.labels[j]: int(self.horizons[j]) for j in cols},
                     "baselines": self.baselines, "methods": {}, "n_scored": {},
                     "paired": {}, "improvement": {}}
        for method, metrics in self.methods.items():
            med = out["methods"].setdefault(method, {})
            for name, values in metrics.items():
                for j in cols:
                    v = values[:, j]
                    ok = np.isfinite(v)
                    stat = (float(np.median(v[ok])) if name in CONTINUOUS_METRICS
                            else float(np.mean(v[ok]))) if ok.any() else None
                    med.setdefault(name, {})[self.labels[j]] = stat
            out["n_scored"][method] = {
                self.labels[j]: int(np.isfinite(metrics["ade"][:, j]).sum()) for j in cols
            }
        for b in self.baselines:
            for name in CONTINUOUS_METRICS:
                if not self._comparable(b, name, cols):
                    continue
                comps = self.paired(b, name, cols, n_resamples, seed)
                out["paired"].setdefault(b, {})[name] = {
                    self.labels[j]: c.to_dict() for j, c in zip(cols, comps, strict=True)
                }
                out["improvement"].setdefault(b, {})[name] = {
                    self.labels[j]: c.improvement for j, c in zip(cols, comps, strict=True)
                }
            for name in SHARE_METRICS:
                if name not in self.methods[b] or name not in self.methods["ours"]:
                    continue
                diffs = self.share_differences(b, name, cols, n_resamples, seed)
                out.setdefault("share_difference", {}).setdefault(b, {})[name] = {
                    self.labels[j]: d.to_dict() for j, d in zip(cols, diffs, strict=True)
                }
        if any(name in m for m in self.methods.values() for name in COVERAGE_METRICS):
            # the level each coverage is to be read against: a calibrated forecaster's share
            out["coverage_levels"] = dict(M.COVERAGE_LEVELS)
        out["means"] = self._means(cols, n_resamples, seed)
        out["bootstrap"] = {**self.bootstrap_unit(), "n_tracks": self.n_tracks}
        if self.n_samples:
            # each scored track's own best of its N samples, not a scene-joint minimum
            out["best_of_n"] = {"n": int(self.n_samples), "minimum": "per agent"}
        if ORACLE in self.methods:
            out["oracle"] = self._oracle_summary(cols, n_resamples, seed)
        if self.class_log_loss is not None:
            out["class_log_loss"] = {
                f"{round(100 * f)}%": float(np.mean(self.class_log_loss[:, j]))
                for j, f in enumerate(CLASS_LOSS_FRACTIONS)}
            # a true class outside the candidates is floored alike for every high level
            # (about 708 nats) and dominates the mean: the same over the named ones
            known = set(self.candidates)
            named = np.array([w in known for w in self.words], dtype=bool)
            out["class_log_loss_named"] = {
                "n_tracks": int(named.sum()), "n_unnamed": int((~named).sum()),
                **{f"{round(100 * f)}%": (float(np.mean(self.class_log_loss[named, j]))
                                          if named.any() else None)
                   for j, f in enumerate(CLASS_LOSS_FRACTIONS)}}
        if self.signature:
            sig = out.setdefault("signature", {})
            for name in SIGNATURE_SUMMARY:
                for j in cols:
                    sig.setdefault(name, {})[self.labels[j]] = float(self.signature[name][j])
        return out

    def _oracle_summary(self, cols, n_resamples: int, seed: int) -> dict:
        """The gap to each baseline split in two: ``bound`` (the oracle against the baseline:
        what the class split could add with this expert) and ``ours_vs_oracle`` (ours
        against the oracle: what the high level gives away, <= 0 when it gives some)."""
        out: dict = {"bound": {}, "ours_vs_oracle": {}}
        for name in ORACLE_METRICS:
            if name not in self.methods[ORACLE] or name not in self.methods["ours"]:
                continue
            for b in self.baselines:
                if name not in self.methods[b]:
                    continue
                comps = self.paired(b, name, cols, n_resamples, seed, method=ORACLE)
                out["bound"].setdefault(b, {})[name] = {
                    self.labels[j]: c.to_dict() for j, c in zip(cols, comps, strict=True)}
            comps = self.paired(ORACLE, name, cols, n_resamples, seed)
            out["ours_vs_oracle"][name] = {
                self.labels[j]: c.to_dict() for j, c in zip(cols, comps, strict=True)}
        return out

    def curves(self, metrics: Sequence[str] = HEADLINE_METRICS, n_resamples: int = 2000,
               seed: int = 0) -> dict[str, dict[str, list]]:
        """Paired comparisons at every horizon: {baseline: {metric: [H comparisons]}}
        (:class:`ShareDifference` for the topology shares)."""
        out = {}
        for b in self.baselines:
            out[b] = {}
            for m in metrics:
                if not self._comparable(b, m, range(len(self.horizons))):
                    continue
                out[b][m] = (self.share_differences(b, m, None, n_resamples, seed)
                             if m in SHARE_METRICS else self.paired(b, m, None, n_resamples, seed))
        return out

    def by_horizon(self, curves: Mapping | None = None) -> list[dict]:
        """Rows for ``metrics_by_horizon.csv``: per horizon and method, median and quartiles
        (shares for the topology metrics), and the paired improvement over each baseline
        with its CI where ``curves`` (from :meth:`curves`) gives it."""
        rows = []
        for j, t in enumerate(self.horizons):
            for method, metrics in self.methods.items():
                row = {"t": int(t), "label": self.labels[j],
                       "fraction": round(float(t / self.n_steps), 4), "method": method,
                       "protocol": self.protocol}
                for name, values in metrics.items():
                    v = values[:, j]
                    v = v[np.isfinite(v)]
                    # a metric the method does not score (constant velocity's KLD) is
                    # left empty, not NaN
                    if name in CONTINUOUS_METRICS:
                        q25, q50, q75 = (map(float, np.quantile(v, [0.25, 0.5, 0.75]))
                                         if v.size else (None,) * 3)
                        row[f"{name}_median"], row[f"{name}_q25"], row[f"{name}_q75"] = (
                            q50, q25, q75)
                        row[f"{name}_mean"] = float(v.mean()) if v.size else None
                    else:
                        row[name] = float(v.mean()) if v.size else None
                row["n_scored"] = int(np.isfinite(metrics["ade"][:, j]).sum())
                if curves and method in curves:
                    for name, comps in curves[method].items():
                        c = comps[j]
                        if isinstance(c, ShareDifference):
                            row[f"{name}_ours_minus_this"] = _number(c.difference)
                            row[f"{name}_difference_ci_low"], row[f"{name}_difference_ci_high"] = (
                                map(_number, c.ci))
                        else:
                            row[f"{name}_improvement_of_ours"] = _number(c.improvement)
                            (row[f"{name}_improvement_ci_low"],
                             row[f"{name}_improvement_ci_high"]) = map(_number, c.ci)
                if method == "ours" and self.signature:
                    for name in SIGNATURE_SUMMARY:
                        row[f"sig_{name}"] = float(self.signature[name][j])
                rows.append(row)
        return rows

    @classmethod
    def concat(cls, results: Sequence[EvaluationResult]) -> EvaluationResult:
        """One result over the tracks of several (cross-validation folds: same horizons)."""
        first = results[0]
        for r in results[1:]:
            if not np.array_equal(r.horizons, first.horizons) or r.protocol != first.protocol:
                raise ValueError("results to concatenate need the same horizons and protocol")
        methods = {
            m: {name: np.concatenate([r.methods[m][name] for r in results])
                for name in first.methods[m]}
            for m in first.methods
        }
        sizes = np.array([r.n_tracks for r in results], dtype=float)
        sig = {}
        if all(r.signature for r in results):
            for name in SIGNATURE_SUMMARY:
                stack = np.stack([r.signature[name] for r in results])
                sig[name] = (stack * sizes[:, None]).sum(0) / sizes.sum()
            sig["log_loss_per_query"] = np.concatenate(
                [r.signature["log_loss_per_query"] for r in results])
        losses = [r.class_log_loss for r in results]
        class_loss = None if any(c is None for c in losses) else np.concatenate(losses)
        groups = None
        if any(r.groups is not None for r in results):
            groups = [g for r in results
                      for g in (r.groups if r.groups is not None else r.ids)]
        return cls(
            horizons=first.horizons, n_steps=first.n_steps, methods=methods,
            labels=list(first.labels), protocol=first.protocol, signature=sig,
            class_probs=None, candidates=list(results[-1].candidates),
            partials=[p for r in results for p in r.partials],
            ids=[i for r in results for i in r.ids], words=[w for r in results for w in r.words],
            absolute=first.absolute, class_log_loss=class_loss, groups=groups,
            n_samples=first.n_samples,
        )


def oracle_class_probs(words: Sequence[Word], candidates: Sequence[Word],
                       fallback: np.ndarray) -> np.ndarray:
    """(N, C) P(h | p) = 1 on each track's true (reduced) class among ``candidates``.

    A track whose class is no candidate (never seen in training) keeps its row of
    ``fallback`` (N, C): no model of it exists to be told about.
    """
    index = {reduce(w): j for j, w in enumerate(candidates)}
    out = np.array(fallback, dtype=np.float64, copy=True)
    for i, w in enumerate(words):
        j = index.get(reduce(w))
        if j is not None:
            out[i] = 0.0
            out[i, j] = 1.0
    return out


def evaluate(
    model,
    baselines: Mapping[str, object] | None,
    data: TrajectorySet,
    horizons: Sequence[int],
    progress: bool = False,
    k: int = 5,
    *,
    protocol: str = "paper",
    n_samples: int = 20,
    seed: int = 0,
    absolute: bool = False,
    topology: bool = True,
    oracle: bool = True,
) -> EvaluationResult:
    """Every metric, every track of ``data``, every horizon, for ours and each baseline.

    ``baselines`` maps a name to a predictor with an ``expert`` (NaivePredictor).
    With ``oracle``, ours is also scored told each track's true class
    (:func:`oracle_class_probs`), as ``methods["oracle"]``. The tracks' groups
    (``data.groups``, e.g. the pedestrian of each window) go to the result, whose
    bootstraps then resample whole groups.
    """
    from topotorch.evaluation.signature_metrics import signature_metrics

    if len(data) == 0:
        raise ConfigError("nothing to evaluate: the split is empty")
    model.check_scene(data.scene)
    Y = data.trajectories
    horizons = np.asarray(horizons, dtype=int)
    partials_all = partial_signatures(Y, data.scene)  # N lists of T words
    partials = [[p[t - 1] for t in horizons] for p in partials_all]
    flat = [w for row in partials for w in row]
    known = set(model.candidates_)
    unseen = [w for w in data.words if w not in known]
    if unseen:
        # their P(h | p) falls back to the longest known prefix (counted in n_fallbacks_)
        log.info(
            "%d of %d evaluated trajectories have a word never seen in training (first: %s); "
            "they can only be predicted through the fallback", len(unseen), len(data.words),
            unseen[0],
        )
    distinct = list(dict.fromkeys(flat + [p[-1] for p in partials_all]))
    table = dict(zip(distinct, model.class_probs(distinct), strict=True))
    class_probs = np.array([[table[w] for w in row] for row in partials])  # (N, H, C)
    full = np.array([table[p[-1]] for p in partials_all])
    common = dict(k=k, progress=progress, protocol=protocol, valid=data.valid_mask,
                  n_samples=n_samples, words=data.words,
                  scene=data.scene if topology else None)
    methods = {"ours": horizon_metrics(model.lowlevel, Y, horizons, class_probs,
                                       model.candidates_, full, seed=seed, method="ours",
                                       **common)}
    if oracle:
        truth = oracle_class_probs(data.words, model.candidates_, full)
        methods[ORACLE] = horizon_metrics(
            model.lowlevel, Y, horizons, np.repeat(truth[:, None], len(horizons), axis=1),
            model.candidates_, truth, seed=seed, method=ORACLE, **common)
    for i, (name, baseline) in enumerate((baselines or {}).items()):
        methods[name] = horizon_metrics(baseline.expert, Y, horizons, seed=seed + 1 + i,
                                        method=name, **common)
    sig = signature_metrics(model.highlevel, data.words, partials)
    loss_ts = [max(1, min(data.n_steps, int(round(f * data.n_steps))))
               for f in CLASS_LOSS_FRACTIONS]
    class_loss = signature_metrics(model.highlevel, data.words,
                                   [[p[t - 1] for t in loss_ts] for p in partials_all])
    return EvaluationResult(
        horizons=horizons,
        n_steps=data.n_steps,
        methods=methods,
        protocol=protocol,
        signature=sig,
        class_probs=class_probs,
        candidates=list(model.candidates_),
        partials=partials,
        ids=list(data.ids),
        words=list(data.words),
        absolute=absolute,
        class_log_loss=class_loss["log_loss_per_query"],
        groups=None if data.groups is None else list(data.groups),
        n_samples=int(n_samples),
    )
