"""The learning curve of a sweep over the training size: ``python -m topotorch.cli.aggregate``.

A sweep whose runs differ in ``dataset.split.n_train`` (``experiment=gc_learning_curve``,
``experiment=pillars_learning_curve``; sweeps run before the split was one node of the
dataset config override ``dataset.n_train``, read alike) is summarised per *recipe* (the
combination without its training-size override) and training size, with the same per-seed
statistics as the sweep summary (the cells of :func:`topotorch.pipeline.aggregate.summarise`,
which calls this module): the mean ± sd
over seeds of the paired improvement of ours over a baseline, the mean over seeds of
its 95% CI bounds, and how many seeds have a CI above / below / around zero.

:func:`write_learning_curve` writes ``learning_curve.md`` (one table per recipe and
metric: training sizes down, horizons across), ``learning_curve.csv`` and
``learning_curve.png`` (improvement against the training size, one panel per metric and
horizon, a line per recipe with its band and the seeds as points).
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from topotorch.evaluation.stats import ABSOLUTE_METRICS, format_number, format_percent
from topotorch.pipeline.outputs import write_csv, write_text

__all__ = [
    "CURVE_METRICS",
    "CurvePoint",
    "SIZE_KEY",
    "curve_points",
    "is_learning_curve",
    "render_compact",
    "render_learning_curve",
    "write_learning_curve",
]

# The cells are topotorch.pipeline.aggregate's CellSummary (with their Comparison records), read by
# attribute: aggregate imports this module, so this one does not import it back.
CellSummary = Comparison = Any

log = logging.getLogger(__name__)

SIZE_KEY = "dataset.split.n_train"
# the same override in the sweep folders of runs made before the split was one node
_OLD_SIZE_KEY = "dataset.n_train"
CURVE_METRICS = ("ade", "amd", "nll")
_SIZE = re.compile(r"^\+{0,2}(?:" + re.escape(SIZE_KEY) + "|" + re.escape(_OLD_SIZE_KEY)
                   + r")=(\S+)$")


@dataclass
class CurvePoint:
    """One recipe, training size, metric and horizon, over its seeds."""

    recipe: str
    n_train: int
    metric: str
    label: str
    fraction: float
    n_seeds: int
    medians: dict[str, tuple[float, float | None]]
    comparison: Comparison | None  # against the baseline, None where it has none
    bound: Comparison | None = None  # the oracle (ours told the true class) against it


def _split_size(combination: str) -> tuple[str, int | None]:
    """(the combination without its training-size override, the size) of a combination
    name."""
    rest, size = [], None
    for part in combination.split(" "):
        m = _SIZE.match(part)
        if m and m.group(1).lstrip("-").isdigit():
            size = int(m.group(1))
        else:
            rest.append(part)
    return " ".join(rest) or "(defaults)", size


def is_learning_curve(combinations: Sequence[str]) -> bool:
    """True when every combination sets the training size (:data:`SIZE_KEY`, or the
    key of older sweeps) and they use two values or more."""
    sizes = {_split_size(c)[1] for c in combinations}
    return None not in sizes and len(sizes) >= 2


def curve_points(cells: Sequence[CellSummary], baseline: str = "naive",
                 metrics: Sequence[str] = CURVE_METRICS) -> list[CurvePoint]:
    """The curve's points from the sweep's cells, recipe by recipe, sizes ascending."""
    points = []
    for c in cells:
        if c.metric not in metrics:
            continue
        recipe, size = _split_size(c.combination)
        if size is None:
            continue
        points.append(CurvePoint(recipe, size, c.metric, c.label, c.fraction, c.n_seeds,
                                 c.medians, c.comparisons.get(baseline),
                                 getattr(c, "bounds", {}).get(baseline)))
    # name a recipe by what sets it apart (the sweep's shared overrides left out)
    parts = {p.recipe: set(p.recipe.split(" ")) for p in points}
    if len(parts) > 1:
        shared = set.intersection(*parts.values())
        names = {r: " ".join(o for o in r.split(" ") if o not in shared) or "(shared only)"
                 for r in parts}
        for p in points:
            p.recipe = names[p.recipe]
    if {p.recipe for p in points} == {"(defaults)"}:
        for p in points:  # only the size differs between runs: one recipe, every run's
            p.recipe = "(all runs)"
    points.sort(key=lambda p: (p.recipe, p.metric, p.n_train, p.fraction))
    return points


def _cell(p: CurvePoint, bound: bool = False) -> str:
    comp = p.bound if bound else p.comparison
    if comp is None or not math.isfinite(comp.mean):
        return "—"
    if p.metric in ABSOLUTE_METRICS:
        value = f"{comp.mean:+.3g}" + ("" if comp.sd is None else f" ± {comp.sd:.2g}")
        band = f"[{comp.ci_low:+.2g}, {comp.ci_high:+.2g}]"
    else:
        value = format_percent(comp.mean) + (
            "" if comp.sd is None else f" ± {format_percent(comp.sd).lstrip('+')}")
        band = f"[{100 * comp.ci_low:+.0f}, {100 * comp.ci_high:+.0f}]"
    return f"{value} {band} ({comp.better}/{comp.worse}/{comp.tie})"


def _labels(points: Sequence[CurvePoint], keep_full: bool = False) -> list[str]:
    """Horizon labels in order of their fraction (100% left out unless ``keep_full``)."""
    pairs = sorted({(p.fraction, p.label) for p in points})
    return [lb for f, lb in pairs if keep_full or f < 1.0]


def render_learning_curve(points: Sequence[CurvePoint], baseline: str = "naive",
                          fixed: Sequence[str] = ()) -> str:
    """learning_curve.md: per recipe and metric, sizes down and horizons across; ``fixed``
    (the overrides every run of the sweep has) is listed once under the title."""
    lines = [
        f"# Learning curve: ours against {baseline}",
        "",
        "Each cell: the paired improvement (baseline - ours) / baseline of the medians "
        "over the test tracks (NLL: the difference in nats), mean ± sd over seeds; in "
        "brackets the mean over seeds of its 95% CI bounds; then how many seeds have a CI "
        "above 0 (ours better) / below 0 (ours worse) / around 0 (a tie). Positive = ours "
        "better. Every run scores the same test tracks when the sweep fixes `test_seed`. "
        "A row `oracle` is the same expert told each test track's true class against the "
        "same baseline: what the class split could add; ours minus it is what the high "
        "level gives away.",
    ]
    if fixed:
        lines.insert(2, f"Fixed in every run: `{' '.join(fixed)}`.")
        lines.insert(3, "")
    labels = _labels(points)
    recipes = sorted({p.recipe for p in points})
    for recipe in recipes:  # the short form first: what the README quotes
        for metric in ("ade", "amd"):
            if any(p.recipe == recipe and p.metric == metric for p in points):
                lines += ["", f"### Summary, {recipe}: {metric.upper()}", "",
                          render_compact(points, recipe, metric, baseline).rstrip("\n")]
    index = {(p.recipe, p.metric, p.n_train, p.label): p for p in points}
    metrics = [m for m in CURVE_METRICS if any(p.metric == m for p in points)]
    metrics += sorted({p.metric for p in points} - set(metrics))
    for recipe in recipes:
        for metric in metrics:
            sizes = sorted({p.n_train for p in points if p.recipe == recipe
                            and p.metric == metric})
            if not sizes:
                continue
            lines += ["", f"## {recipe}: {metric.upper()}", "",
                      "| n_train | seeds | " + " | ".join(
                          f"{lb} ours / {baseline}" for lb in labels[:1])
                      + " | " + " | ".join(labels) + " |",
                      "|---|---|---|" + "---|" * len(labels)]
            for n in sizes:
                row = [index.get((recipe, metric, n, lb)) for lb in labels]
                first = next((p for p in row if p is not None), None)
                seeds = str(first.n_seeds) if first else "0"
                med = "—"
                if first is not None and baseline in first.medians:
                    med = (f"{format_number(first.medians['ours'][0])} / "
                           f"{format_number(first.medians[baseline][0])}")
                lines.append(f"| {n} | {seeds} | {med} | "
                             + " | ".join(_cell(p) if p else "—" for p in row) + " |")
                if any(p is not None and p.bound is not None for p in row):
                    med = "—"
                    if first is not None and "oracle" in first.medians:
                        med = f"{format_number(first.medians['oracle'][0])} (oracle)"
                    lines.append(f"| {n} oracle | {seeds} | {med} | " + " | ".join(
                        _cell(p, bound=True) if p else "—" for p in row) + " |")
    return "\n".join(lines) + "\n"


def render_compact(points: Sequence[CurvePoint], recipe: str, metric: str = "ade",
                   baseline: str = "naive") -> str:
    """One recipe and metric as a short table: per size, ours' improvement at each horizon
    as the mean over seeds with (better / worse / tie), the oracle's row under it, and the
    medians at half way (ours / oracle / baseline)."""
    pts = [p for p in points if p.recipe == recipe and p.metric == metric]
    labels = _labels(pts)
    index = {(p.n_train, p.label): p for p in pts}
    half = min(labels, key=lambda lb: abs(next(p.fraction for p in pts if p.label == lb) - 0.5))

    def cell(comp) -> str:
        if comp is None or not math.isfinite(comp.mean):
            return "—"
        value = (f"{comp.mean:+.3g}" if metric in ABSOLUTE_METRICS
                 else format_percent(comp.mean))
        return f"{value} ({comp.better}/{comp.worse}/{comp.tie})"

    head = (f"| n_train | seeds | {metric.upper()} " + " | ".join(labels)
            + f" | median at {half}: ours / oracle / {baseline} |")
    lines = [head, "|---|---|" + "---|" * (len(labels) + 1)]
    for n in sorted({p.n_train for p in pts}):
        row = [index.get((n, lb)) for lb in labels]
        first = next(p for p in row if p is not None)
        h = index.get((n, half))
        meds = " / ".join(format_number(h.medians[m][0]) if h and m in h.medians else "—"
                          for m in ("ours", "oracle", baseline))
        lines.append(f"| {n} | {first.n_seeds} | " + " | ".join(
            cell(p.comparison if p else None) for p in row) + f" | {meds} |")
        if any(p is not None and p.bound is not None for p in row):
            lines.append(f"| {n} oracle | {first.n_seeds} | " + " | ".join(
                cell(p.bound if p else None) for p in row) + " | |")
    return "\n".join(lines) + "\n"


def _csv_rows(points: Sequence[CurvePoint], baseline: str) -> list[dict]:
    rows = []
    for p in points:
        comp = p.comparison
        row = {"recipe": p.recipe, "n_train": p.n_train, "metric": p.metric,
               "horizon": p.label, "fraction": p.fraction, "n_seeds": p.n_seeds,
               "baseline": baseline}
        for method, (mean, sd) in p.medians.items():
            row[f"{method}_mean"], row[f"{method}_sd"] = mean, sd
        if comp is not None:
            row.update({"improvement_mean": comp.mean, "improvement_sd": comp.sd,
                        "ci_low": comp.ci_low, "ci_high": comp.ci_high,
                        "better": comp.better, "worse": comp.worse, "tie": comp.tie})
        if p.bound is not None:
            row.update({"oracle_improvement_mean": p.bound.mean,
                        "oracle_improvement_sd": p.bound.sd,
                        "oracle_ci_low": p.bound.ci_low, "oracle_ci_high": p.bound.ci_high})
        rows.append(row)
    return rows


def write_learning_curve(sweep_dir: str | Path, cells: Sequence[CellSummary],
                         baseline: str = "naive", figure: bool = True,
                         fixed: Sequence[str] = ()) -> list[CurvePoint]:
    """Write learning_curve.md, .csv (and .png unless ``figure=False``) into ``sweep_dir``;
    ``fixed``: the overrides every run has (the combinations' labels leave them out)."""
    sweep_dir = Path(sweep_dir)
    points = curve_points(cells, baseline)
    write_text(sweep_dir / "learning_curve.md", render_learning_curve(points, baseline, fixed))
    write_csv(sweep_dir / "learning_curve.csv", _csv_rows(points, baseline))
    labels = _labels(points)
    metrics = [m for m in CURVE_METRICS if any(p.metric == m for p in points)]
    if figure and labels and metrics:
        from topotorch import plots

        plots.plot_learning_curve(points, labels, metrics,
                                  sweep_dir / "learning_curve.png", baseline)
    log.info("learning curve: %d recipes x %d sizes written to %s",
             len({p.recipe for p in points}), len({p.n_train for p in points}), sweep_dir)
    return points
