"""Summarise a sweep folder: ``python -m topotorch.aggregate <sweep dir>``.

Writes ``results.csv`` and ``results.md`` (a row per finished run: its
overrides, seed, headline medians and improvement over the naive baseline) and
``results.png`` (ADE, AMD and KLD over the horizon per combination, mean over seeds).
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from topotorch.errors import DataError
from topotorch.evaluation import HEADLINE_METRICS
from topotorch.pipeline.outputs import is_completed, write_csv, write_text


def _runs(sweep_dir: Path):
    for metrics in sorted(sweep_dir.glob("**/metrics.json")):
        run = metrics.parent
        if not is_completed(run):
            continue
        overrides_file = run / ".hydra" / "overrides.yaml"
        overrides = yaml.safe_load(overrides_file.read_text()) if overrides_file.exists() else []
        yield run, overrides or [], json.loads(metrics.read_text())


def _combination(overrides: list[str]) -> str:
    kept = [o for o in overrides if not o.startswith(("seed=", "hydra."))]
    return " ".join(sorted(kept)) or "(defaults)"


def aggregate(sweep_dir: str | Path, at: str = "50%") -> list[dict]:
    """Write the sweep summary files; return the rows."""
    sweep_dir = Path(sweep_dir)
    rows, curves = [], defaultdict(list)
    for run, overrides, m in _runs(sweep_dir):
        seed = next((o.split("=", 1)[1] for o in overrides if o.startswith("seed=")), "0")
        row = {"run": str(run.relative_to(sweep_dir)), "combination": _combination(overrides),
               "seed": seed}
        for name in HEADLINE_METRICS:
            for method in ("ours", "naive"):
                row[f"{method}_{name}_{at}"] = m["methods"][method][name][at]
            row[f"improvement_{name}_{at}"] = m["improvement"][name][at]
        if "signature" in m:
            row[f"sig_top1_{at}"] = m["signature"]["top1_accuracy"][at]
        rows.append(row)
        by_h = run / "metrics_by_horizon.csv"
        if by_h.exists():
            with open(by_h) as fh:
                curves[row["combination"]].append(list(csv.DictReader(fh)))
    if not rows:
        raise DataError(f"no finished runs (completed, with metrics.json) in {sweep_dir}")
    write_csv(sweep_dir / "results.csv", rows)
    write_text(sweep_dir / "results.md", _markdown(rows, at))
    _figure(curves, sweep_dir / "results.png")
    return rows


def _markdown(rows: list[dict], at: str) -> str:
    groups = defaultdict(list)
    for r in rows:
        groups[r["combination"]].append(r)
    head = ["combination", "seeds"]
    for name in HEADLINE_METRICS:
        head += [f"{name.upper()} ours", f"{name.upper()} naive", f"{name.upper()} impr."]
    lines = [f"Medians at {at} of T, mean over seeds (improvement = (naive - ours) / naive).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for combo, rs in sorted(groups.items()):
        cells = [combo, str(len(rs))]
        for name in HEADLINE_METRICS:
            ours = np.mean([r[f"ours_{name}_{at}"] for r in rs])
            naive = np.mean([r[f"naive_{name}_{at}"] for r in rs])
            imp = np.mean([r[f"improvement_{name}_{at}"] for r in rs])
            cells += [f"{ours:.3f}", f"{naive:.3f}", f"{100 * imp:+.1f}%"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _figure(curves: dict, path: Path) -> None:
    from topotorch import plots

    n = len(HEADLINE_METRICS)
    fig, axes = plots.plt.subplots(n, 1, figsize=(7, 2.4 * n), sharex=True)
    for combo, runs in sorted(curves.items()):
        ours = [[r for r in run if r["method"] == "ours"] for run in runs]
        x = [100 * float(r["fraction"]) for r in ours[0]]
        for ax, name in zip(axes, HEADLINE_METRICS, strict=True):
            y = np.mean([[float(r[f"{name}_median"]) for r in run] for run in ours], axis=0)
            ax.plot(x, y, marker="o", ms=2, label=combo)
    naive = [[r for r in run if r["method"] == "naive"] for runs in curves.values()
             for run in runs]
    if naive:
        x = [100 * float(r["fraction"]) for r in naive[0]]
        for ax, name in zip(axes, HEADLINE_METRICS, strict=True):
            y = np.mean([[float(r[f"{name}_median"]) for r in run] for run in naive], axis=0)
            ax.plot(x, y, "k--", lw=1.2, label="naive GMM (mean over runs)")
            ax.set_ylabel(f"median {name.upper()}")
            ax.grid(alpha=0.3)
    for ax, name in zip(axes, HEADLINE_METRICS, strict=True):
        if name == "amd" and all(v > 0 for line in ax.get_lines() for v in line.get_ydata()):
            ax.set_yscale("log")  # early horizons dwarf the rest
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("observed horizon (% of T)")
    plots.save(fig, path)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Summarise a topotorch sweep folder.")
    parser.add_argument("sweep_dir")
    parser.add_argument("--at", default="50%", help="horizon of the table (25%%, 50%% or 75%%)")
    args = parser.parse_args(argv)
    try:
        rows = aggregate(args.sweep_dir, at=args.at)
    except DataError as err:
        raise SystemExit(f"error: {err}") from None
    print((Path(args.sweep_dir) / "results.md").read_text())
    print(f"{len(rows)} runs")


if __name__ == "__main__":
    main()
