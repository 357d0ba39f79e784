"""Paired comparisons over tracks: median differences and improvements with bootstrap CIs.

Every comparison topotorch reports is paired: the same test track scored by a
baseline and by ours. The per-track difference is ``baseline - ours`` (so a
positive difference means ours is better for error-like metrics), and its
uncertainty comes from resampling tracks with replacement (a seeded
percentile bootstrap). An interval that contains zero is a tie, and is
reported as one.

Where the scored items are not independent (the overlapping windows of one
pedestrian, ETH/UCY's protocol), ``groups`` labels them and the bootstrap
resamples whole groups: each resample draws as many groups as there are, with
replacement, and takes every item of each drawn group (as often as it was
drawn). With one item per group this is the plain bootstrap, draw for draw.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

# metrics whose improvement is reported as a difference (nats), not relative to the baseline
ABSOLUTE_METRICS = ("nll",)

__all__ = [
    "ABSOLUTE_METRICS",
    "MeanDifference",
    "PairedComparison",
    "ShareDifference",
    "format_comparison",
    "format_mean_difference",
    "format_number",
    "format_percent",
    "group_codes",
    "grouped_resample_counts",
    "paired_bootstrap",
    "paired_bootstrap_columns",
    "paired_mean_difference",
    "paired_share_difference",
    "resampled_medians",
    "weighted_medians",
]

# resamples per block of the grouped bootstrap (bounds memory at block x items)
_BLOCK_ITEMS = 2_000_000


@dataclass(frozen=True)
class PairedComparison:
    """One metric at one horizon: ours against one baseline, paired per track.

    Attributes:
        n: tracks scored by both (non-finite pairs, e.g. a fully masked future, are left out).
        baseline_median, ours_median: the two medians.
        improvement: (median(baseline) - median(ours)) / median(baseline), the paper's
            relative improvement; 0 when both medians are 0. For a metric without a
            natural zero (NLL, whose sign is arbitrary) it is the difference of the
            medians in the metric's units (``relative=False``).
        ci: its 95% bootstrap interval (low, high).
        median_diff: median over tracks of baseline - ours, in the metric's units.
        median_diff_ci: its bootstrap interval.
        better_share: share of tracks on which ours is better by more than rounding
            (a relative 1e-9: two predictions equal but for the last bits tie).
        tie: True when the improvement's interval contains 0.
    """

    n: int
    baseline_median: float
    ours_median: float
    improvement: float
    ci: tuple[float, float]
    median_diff: float
    median_diff_ci: tuple[float, float]
    better_share: float
    tie: bool

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ci"], d["median_diff_ci"] = list(self.ci), list(self.median_diff_ci)
        return d


# relative difference below which a track's two values are the same prediction, rounded
_SAME = 1e-9


def _relative(base: np.ndarray, ours: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = (base - ours) / np.abs(base)
    # both medians 0: no difference; a zero baseline with a worse ours: -inf is not
    # informative, so it is clipped to -100% per unit, i.e. "ours worse by all of it"
    rel = np.where((base == 0) & (ours == 0), 0.0, rel)
    return np.where(np.isfinite(rel), rel, np.where(ours > base, -1.0, 1.0))


def group_codes(groups) -> tuple[np.ndarray, int]:
    """``(codes, n_groups)``: each item's group numbered from 0 in order of first appearance.

    Parameters
    ----------
    groups : sequence of hashable, length N
        A label per item (compared as text).

    Returns
    -------
    codes : ndarray of int, shape (N,)
    n_groups : int
    """
    labels = np.asarray([str(g) for g in groups], dtype=object)
    if labels.size == 0:
        return np.zeros(0, dtype=np.int64), 0
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inverse.reshape(-1)], len(first)


def grouped_resample_counts(codes: np.ndarray, n_groups: int, n_resamples: int,
                            rng: np.random.Generator):
    """Blocks of (r, N) resample counts of N items in groups, for a group bootstrap.

    Each resample draws ``n_groups`` groups with replacement (one
    ``rng.integers(0, n_groups, (n_resamples, n_groups))`` draw for all of them,
    the draw the plain bootstrap makes when every group holds one item); an item
    counts as often as its group was drawn. Yields the rows in blocks.
    """
    codes = np.asarray(codes, dtype=np.int64)
    draws = rng.integers(0, n_groups, size=(int(n_resamples), int(n_groups)))
    block = max(1, _BLOCK_ITEMS // max(len(codes), 1))
    for lo in range(0, len(draws), block):
        d = draws[lo : lo + block]
        offset = n_groups * np.arange(len(d))[:, None]
        counts = np.bincount((d + offset).ravel(), minlength=len(d) * n_groups)
        yield counts.reshape(len(d), n_groups)[:, codes]


def weighted_medians(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The median of each row's multiset: ``values`` (N,), item i taken ``counts[r, i]`` times.

    Exactly ``np.median`` of the expanded sample (the mean of the two middle values
    when its size is even). ``counts`` (R, N) are integers >= 0, each row's sum > 0.
    """
    values = np.asarray(values, dtype=np.float64)
    order = np.argsort(values, kind="stable")
    v = values[order]
    cum = np.cumsum(np.asarray(counts)[:, order], axis=1)
    total = cum[:, -1]
    lo = np.argmax(cum > ((total - 1) // 2)[:, None], axis=1)
    hi = np.argmax(cum > (total // 2)[:, None], axis=1)
    return (v[lo] + v[hi]) / 2.0


def resampled_medians(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The median of each resample ``values[idx[r]]``: ``np.median(values[idx], axis=1)``.

    Exactly that (the mean of the two middle values when a resample's size is even),
    read from the sorted ranks of the drawn items: integers sort several times faster
    than the gathered values partition, and a bootstrap takes thousands of medians.
    """
    values = np.asarray(values, dtype=np.float64)
    idx = np.asarray(idx, dtype=np.int64)
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values), dtype=np.int64)
    ranks[order] = np.arange(len(values))
    drawn = np.sort(ranks[idx], axis=1)
    mid = idx.shape[1] // 2
    upper = values[order[drawn[:, mid]]]
    if idx.shape[1] % 2:
        return upper
    return (values[order[drawn[:, mid - 1]]] + upper) / 2.0


def _grouped(groups, ok: np.ndarray, n_all: int) -> tuple[np.ndarray, int] | None:
    """Group codes of the kept items, or None without groups; a ValueError on a bad length."""
    if groups is None:
        return None
    labels = list(groups)
    if len(labels) != n_all:
        raise ValueError(f"groups needs one label per item: {len(labels)} for {n_all}")
    return group_codes([g for g, keep in zip(labels, ok, strict=True) if keep])


def _nan_comparison() -> PairedComparison:
    nan = float("nan")
    return PairedComparison(0, nan, nan, nan, (nan, nan), nan, (nan, nan), nan, True)


def _same_as_baseline(base: np.ndarray, mine: np.ndarray) -> np.ndarray:
    """``mine`` with every value equal to the baseline's but for the last bits (a relative
    :data:`_SAME`) set to it exactly, so that two predictions that differ by rounding alone
    (the same mixture summed in another order) pair as equal rather than as a difference
    of 1e-16 whose interval need not hold 0."""
    return np.where(np.isclose(mine, base, rtol=_SAME, atol=0), base, mine)


def paired_bootstrap(
    baseline,
    ours,
    n_resamples: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
    relative: bool = True,
    groups=None,
) -> PairedComparison:
    """Compare per-track values of ``ours`` and ``baseline`` (both (N,), lower is better).

    Pairs where either value is NaN or inf are left out (``n`` counts the rest).
    The interval is the percentile bootstrap over ``n_resamples`` resamples of
    the tracks, drawn from ``numpy.random.default_rng(seed)``; with ``groups``
    (N labels) it resamples whole groups (see the module docstring).
    """
    base = np.asarray(baseline, dtype=np.float64).ravel()
    mine = np.asarray(ours, dtype=np.float64).ravel()
    if base.shape != mine.shape:
        raise ValueError(f"paired values need equal shapes, got {base.shape} and {mine.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if int(n_resamples) < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples}")
    ok = np.isfinite(base) & np.isfinite(mine)
    coded = _grouped(groups, ok, len(ok))
    base, mine = base[ok], mine[ok]
    mine = _same_as_baseline(base, mine)
    n = len(base)
    if n == 0:
        return _nan_comparison()
    diff = base - mine
    rng = np.random.default_rng(seed)
    if coded is None:
        idx = rng.integers(0, n, size=(int(n_resamples), n))
        mb, mo, md = (resampled_medians(v, idx) for v in (base, mine, diff))
    else:
        parts = [(weighted_medians(base, c), weighted_medians(mine, c),
                  weighted_medians(diff, c))
                 for c in grouped_resample_counts(*coded, int(n_resamples), rng)]
        mb, mo, md = (np.concatenate(col) for col in zip(*parts, strict=True))
    alpha = (1.0 - confidence) / 2.0
    q = [alpha, 1.0 - alpha]
    rel_lo, rel_hi = np.quantile(_relative(mb, mo) if relative else mb - mo, q)
    d_lo, d_hi = np.quantile(md, q)
    base_med, ours_med = float(np.median(base)), float(np.median(mine))
    improvement = (float(_relative(np.array(base_med), np.array(ours_med))) if relative
                   else base_med - ours_med)
    return PairedComparison(
        n=int(n),
        baseline_median=base_med,
        ours_median=ours_med,
        improvement=improvement,
        ci=(float(rel_lo), float(rel_hi)),
        median_diff=float(np.median(diff)),
        median_diff_ci=(float(d_lo), float(d_hi)),
        better_share=float(np.mean((mine < base) & ~np.isclose(mine, base, rtol=_SAME, atol=0))),
        tie=bool(rel_lo <= 0.0 <= rel_hi),
    )


def paired_bootstrap_columns(
    baseline, ours, n_resamples: int = 2000, seed: int = 0, confidence: float = 0.95,
    relative: bool = True,
) -> list[PairedComparison]:
    """:func:`paired_bootstrap` of every column of (N, H) arrays (one seed for all columns)."""
    base = np.asarray(baseline, dtype=np.float64)
    mine = np.asarray(ours, dtype=np.float64)
    if base.ndim != 2 or base.shape != mine.shape:
        raise ValueError(f"need two (N, H) arrays of one shape, got {base.shape}, {mine.shape}")
    return [
        paired_bootstrap(base[:, j], mine[:, j], n_resamples, seed, confidence, relative)
        for j in range(base.shape[1])
    ]


@dataclass(frozen=True)
class ShareDifference:
    """A per-track share (0/1 or a fraction of samples), ours minus a baseline, paired.

    ``difference`` is mean(ours) - mean(baseline), ``ci`` its 95% bootstrap interval.
    """

    n: int
    ours: float
    baseline: float
    difference: float
    ci: tuple[float, float]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ci"] = list(self.ci)
        return d


def _resampled_means(values: np.ndarray, n_resamples: int, seed: int,
                     coded: tuple[np.ndarray, int] | None) -> np.ndarray:
    """(R,) means of ``values`` over bootstrap resamples of items, or of their groups."""
    rng = np.random.default_rng(seed)
    if coded is None:
        idx = rng.integers(0, values.size, size=(int(n_resamples), values.size))
        return values[idx].mean(axis=1)
    return np.concatenate([(c @ values) / c.sum(axis=1)
                           for c in grouped_resample_counts(*coded, int(n_resamples), rng)])


def paired_share_difference(baseline, ours, n_resamples: int = 2000, seed: int = 0,
                            confidence: float = 0.95, groups=None) -> ShareDifference:
    """Mean of ours minus mean of the baseline over tracks scored by both, with a CI
    (resampling whole ``groups`` where given)."""
    base = np.asarray(baseline, dtype=np.float64).ravel()
    mine = np.asarray(ours, dtype=np.float64).ravel()
    ok = np.isfinite(base) & np.isfinite(mine)
    coded = _grouped(groups, ok, len(ok))
    d = _same_as_baseline(base[ok], mine[ok]) - base[ok]
    if d.size == 0:
        nan = float("nan")
        return ShareDifference(0, nan, nan, nan, (nan, nan))
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(_resampled_means(d, n_resamples, seed, coded), [alpha, 1.0 - alpha])
    return ShareDifference(int(d.size), float(mine[ok].mean()), float(base[ok].mean()),
                           float(d.mean()), (float(lo), float(hi)))


@dataclass(frozen=True)
class MeanDifference:
    """The means of a per-item error, a baseline's and ours, paired over the same items.

    Attributes:
        n: items scored by both.
        baseline_mean, ours_mean: the two means (the field's ADE / FDE tables).
        difference: baseline_mean - ours_mean, in the metric's units (> 0: ours lower).
        ci: its bootstrap interval (low, high).
        tie: True when the interval contains 0.
    """

    n: int
    baseline_mean: float
    ours_mean: float
    difference: float
    ci: tuple[float, float]
    tie: bool

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ci"] = list(self.ci)
        return d


def paired_mean_difference(baseline, ours, n_resamples: int = 2000, seed: int = 0,
                           confidence: float = 0.95, groups=None) -> MeanDifference:
    """Mean of the baseline minus mean of ours over items scored by both (lower is
    better: a positive difference favours ours), with a seeded percentile bootstrap
    interval that resamples items, or whole ``groups`` where given."""
    base = np.asarray(baseline, dtype=np.float64).ravel()
    mine = np.asarray(ours, dtype=np.float64).ravel()
    if base.shape != mine.shape:
        raise ValueError(f"paired values need equal shapes, got {base.shape} and {mine.shape}")
    ok = np.isfinite(base) & np.isfinite(mine)
    coded = _grouped(groups, ok, len(ok))
    d = base[ok] - _same_as_baseline(base[ok], mine[ok])
    if d.size == 0:
        nan = float("nan")
        return MeanDifference(0, nan, nan, nan, (nan, nan), True)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(_resampled_means(d, n_resamples, seed, coded), [alpha, 1.0 - alpha])
    return MeanDifference(int(d.size), float(base[ok].mean()), float(mine[ok].mean()),
                          float(d.mean()), (float(lo), float(hi)), bool(lo <= 0.0 <= hi))


def format_number(x: float, digits: int = 3) -> str:
    """``digits`` significant digits: 0.000342, 5.57e-07, 3.49, 1.2e+04; 'nan' for NaN."""
    if x is None or not math.isfinite(float(x)):
        return "nan" if x is None or math.isnan(float(x)) else ("inf" if x > 0 else "-inf")
    x = float(x)
    if x == 0:
        return "0"
    return f"{x:.{digits}g}"


def format_percent(f: float, digits: int = 1) -> str:
    """A signed percentage of a fraction: 0.061 -> '+6.1%'."""
    if f is None or not math.isfinite(float(f)):
        return "n/a"
    return f"{100.0 * float(f):+.{digits}f}%"


def format_mean_difference(name: str, label: str, c: MeanDifference, baseline: str = "",
                           unit: str = "m") -> str:
    """One log line: ``mean ADE t=8 vs linear: 0.35 vs 0.39 m, -0.04 [-0.05, -0.03]``."""
    if c.n == 0:
        return f"mean {name.upper()} {label}: no items to compare"
    vs = f" vs {baseline}" if baseline else ""
    lo, hi = c.ci
    verdict = " (tie)" if c.tie else ""
    return (f"mean {name.upper()} {label}{vs}: ours {format_number(c.ours_mean)} vs "
            f"{format_number(c.baseline_mean)} {unit}, baseline - ours "
            f"{c.difference:+.3g} [{lo:+.3g}, {hi:+.3g}]{verdict} (n={c.n})")


def format_comparison(name: str, label: str, c: PairedComparison, baseline: str = "") -> str:
    """One log line: ``ADE 50%: +6.1% [+2.3, +9.8], ours better on 58%`` (``tie`` if CI holds 0)."""
    if c.n == 0:
        return f"{name.upper()} {label}: no tracks to compare"
    vs = f" vs {baseline}" if baseline else ""
    lo, hi = c.ci
    verdict = " (tie)" if c.tie else ""
    if name in ABSOLUTE_METRICS:  # a difference in the metric's units, not a percentage
        change = f"{c.improvement:+.3g} [{lo:+.3g}, {hi:+.3g}]"
    else:
        change = f"{format_percent(c.improvement)} [{100 * lo:+.1f}, {100 * hi:+.1f}]"
    return (
        f"{name.upper()} {label}{vs}: {change}{verdict}, ours better on "
        f"{100 * c.better_share:.0f}% ({format_number(c.ours_median)} vs "
        f"{format_number(c.baseline_median)}, n={c.n})"
    )
