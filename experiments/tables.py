"""Markdown tables of finished runs for the README and docs, over seeds, with paired CIs.

    python -m experiments.tables <run dir or sweep dir> [...] [--metrics ade fde amd nll]
    python -m experiments.tables <sweep dir> --per-seed [--where KEY=VALUE ...] [--out FILE]

Reads the completed run folders (:func:`topotorch.pipeline.aggregate.read_run`), groups
them by their Hydra overrides minus ``seed`` and prints, per group, one row per metric and
baseline: at each summary horizon the mean over seeds of ours' and the baseline's medians,
the mean ± sd over seeds of the paired improvement (baseline - ours) / baseline, and how
many seeds have a 95% CI above zero (ours better), below it (ours worse) or around it (a
tie). Then the shares of every method, mean over seeds: the topology metrics (obstacle
cuts, class accuracy) and the coverage of the central 50% / 90% regions.

``--per-seed``: one row per run instead, against the naive GMM at 25 / 50 / 75% of T,
each with its paired 95% CI: ADE of ours and of the oracle (ours told each test
track's true class), AMD of ours, the median ADE at half way of ours and the naive
GMM, and what validation chose (the expert, its relevance factors, VOMP's beta).
``--where dataset.split.n_train=1000`` keeps the runs with that override; ``--out`` writes
the table, headed by the command that made it, to a markdown file.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from topotorch._atomic import atomic_write
from topotorch.evaluation.stats import ABSOLUTE_METRICS, format_number
from topotorch.pipeline.aggregate import Run, read_run, run_folders

DEFAULT_METRICS = ("ade", "fde", "amd", "nll", "min_ade_n", "energy_score", "kld")
# shares of each method, mean over seeds: the topology metrics, and the coverage of the
# central 50% / 90% regions (read against 50% / 90%; no direction is better)
SHARES = ("obstacle_cut", "obstacle_cut_samples", "class_accuracy", "class_accuracy_samples",
          "coverage_50", "coverage_90")


def read_runs(paths) -> list[Run]:
    """The completed runs at or under each of ``paths`` (run or sweep folders), read."""
    return [read_run(folder) for p in paths for folder in run_folders(p)]


def group_runs(runs: list[Run]) -> dict[str, list[dict]]:
    """metrics.json of each run, grouped by its overrides (``seed`` and ``hydra.*`` aside)."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        groups[" ".join(r.overrides) or "(defaults)"].append(r.metrics)
    return dict(groups)


def seed_table(runs: list[dict], metrics=DEFAULT_METRICS) -> str:
    """Rows per metric x baseline; cells per summary horizon (see the module docstring)."""
    labels = list(runs[0]["horizons"])
    head = "| metric | vs | " + " | ".join(labels) + " |"
    lines = [head, "|---|---|" + "---|" * len(labels)]
    for metric in metrics:
        for b in runs[0].get("baselines", []):
            if metric not in runs[0]["paired"].get(b, {}):
                continue
            cells = []
            for lb in labels:
                comps = [r["paired"][b][metric][lb] for r in runs]
                if any(c["n"] == 0 for c in comps):
                    cells.append("n/a")
                    continue
                absolute = metric in ABSOLUTE_METRICS
                scale, unit = (1.0, " nats") if absolute else (100.0, "%")
                # a difference of the medians for NLL (the tie flag does not depend on it)
                imps = np.array([c["baseline_median"] - c["ours_median"] if absolute
                                 else scale * c["improvement"] for c in comps])
                sd = f" ± {imps.std(ddof=1):.3g}" if len(runs) > 1 else ""
                wins = sum((not c["tie"]) and c["improvement"] > 0 for c in comps)
                losses = sum((not c["tie"]) and c["improvement"] < 0 for c in comps)
                ours = np.mean([c["ours_median"] for c in comps])
                base = np.mean([c["baseline_median"] for c in comps])
                ci = ""
                if len(runs) == 1 and not absolute:
                    lo, hi = scale * np.array(comps[0]["ci"])
                    ci = f" [{lo:+.3g}, {hi:+.3g}]"
                cells.append(f"{format_number(ours)} vs {format_number(base)}: "
                             f"{imps.mean():+.3g}{sd}{unit}{ci} ({wins}/{losses}/"
                             f"{len(runs) - wins - losses})")
            lines.append(f"| {metric.upper()} | {b} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _cell(c) -> str:
    lo, hi = 100.0 * np.array(c["ci"])
    return f"{100.0 * c['improvement']:+.1f}% [{lo:+.0f}, {hi:+.0f}]"


def _chosen(r: dict) -> str:
    low, high = r.get("chosen", {}).get("lowlevel", {}), r.get("chosen", {}).get("highlevel", {})
    parts = [str(low.get("candidate", ""))]
    for key, label in (("relevance", "r"), ("covariance_relevance", "r_cov")):
        if key in low:
            parts.append(f"{label}={low[key]}")
    if "word_concentration" in high:
        parts.append(f"beta={high['word_concentration']}")
    return ", ".join(p for p in parts if p)


def per_seed_table(runs: list[tuple[int, dict]], labels=("25%", "50%", "75%")) -> str:
    """One row per (seed, metrics.json): ours and the oracle against the naive GMM."""
    lines = ["| seed | ADE 25 / 50 / 75%, ours | ADE, oracle | AMD, ours | "
             "median ADE 50%: ours / naive (m) | chosen |", "|---|---|---|---|---|---|"]
    for seed, r in sorted(runs, key=lambda sr: sr[0]):
        ours, amd = r["paired"]["naive"]["ade"], r["paired"]["naive"]["amd"]
        oracle = r["oracle"]["bound"]["naive"]["ade"]
        half = ours["50%"]
        lines.append(" | ".join([
            f"| {seed}", " / ".join(_cell(ours[lb]) for lb in labels),
            " / ".join(_cell(oracle[lb]) for lb in labels),
            " / ".join(_cell(amd[lb]) for lb in labels),
            f"{half['ours_median']:.3f} / {half['baseline_median']:.3f}",
            _chosen(r)]) + " |")
    return "\n".join(lines)


def _has_overrides(run: Run, wanted: list[str]) -> bool:
    return set(wanted) <= {*run.overrides, f"seed={run.seed}"}


def share_table(runs: list[dict]) -> str:
    labels = list(runs[0]["horizons"])
    methods = list(runs[0]["methods"])
    lines = ["| share | method | " + " | ".join(labels) + " |",
             "|---|---|" + "---|" * len(labels)]
    for name in SHARES:
        for m in methods:
            if name not in runs[0]["methods"][m]:
                continue
            vals = [np.mean([r["methods"][m][name][lb] for r in runs]) for lb in labels]
            lines.append(f"| {name} | {m} | " + " | ".join(f"{100 * v:.1f}%" for v in vals)
                         + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+")
    parser.add_argument("--metrics", nargs="*", default=list(DEFAULT_METRICS))
    parser.add_argument("--per-seed", action="store_true",
                        help="one row per run against the naive GMM, with the oracle")
    parser.add_argument("--out", help="with --per-seed: also write the table to this file")
    parser.add_argument("--where", nargs="*", default=[], metavar="KEY=VALUE",
                        help="with --per-seed: only the runs with these overrides")
    args = parser.parse_args(argv)
    if args.per_seed:
        runs = [(int(r.seed), r.metrics) for r in read_runs(args.paths)
                if _has_overrides(r, args.where)]
        table = per_seed_table(runs)
        print(table)
        if args.out:
            command = "python -m experiments.tables " + " ".join(
                [*(Path(p).name for p in args.paths), "--per-seed",
                 *(["--where", *args.where] if args.where else [])])
            with atomic_write(args.out) as fh:
                fh.write(f"Made by `{command}` (the sweep's run folders).\n\n{table}\n")
        return
    for name, runs in group_runs(read_runs(args.paths)).items():
        r0 = runs[0]
        cv = f", {r0['cv_folds']}-fold CV" if r0.get("cv_folds") else ""
        print(f"### {name}: {len(runs)} seed(s), {r0['protocol']} protocol, splits "
              f"{r0['splits']}{cv}\n")
        print(seed_table(runs, args.metrics))
        print()
        print(share_table(runs))
        print()


if __name__ == "__main__":
    main()
