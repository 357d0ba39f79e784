"""Tables and a Fig. 6-style figure from finished runs (single runs or multirun folders).

    python -m experiments.gc_sweep_report multirun/<sweep> [more runs or sweeps] \
        [--fractions 0.1 0.25 0.5 0.75 0.9] [--figure out.png] [--figure-runs 0 1]

Reads each completed run's ``metrics_by_horizon.csv`` (medians at every 5% of T) and its
overrides (:func:`topotorch.pipeline.aggregate.read_run`); prints, per run, the medians of
ADE, AMD and KLD of ours and the naive GMM at the given fractions with the relative
improvement (naive - ours) / naive, and the worst improvement over the whole grid and over
its second half (the "at least as good everywhere" check). Ends with one JSON line holding
the same numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from topotorch.pipeline.aggregate import Run, read_run, run_folders

METRICS = ("ade", "amd", "kld")
# below this the naive median is numerically zero: the improvement is not defined
_ZERO = 1e-6
_KLD_FLOOR = 1e-6


def read_runs(paths: list[str]) -> list[Run]:
    """The completed runs at or under each of ``paths`` (run or sweep folders), read."""
    runs = [read_run(folder) for p in paths for folder in run_folders(p)]
    if not runs:
        raise SystemExit(f"no completed run under {paths}")
    return runs


def label(run: Run) -> str:
    """The run's overrides and seed, or its folder's name when it has no overrides."""
    return " ".join([*run.overrides, f"seed={run.seed}"]) if run.overrides else run.folder.name


def read_curves(run: Run) -> dict:
    """{method: {metric: (H,) medians}, "fraction": (H,)}."""
    rows = run.by_horizon()
    out: dict = {}
    for method in ("ours", "naive"):
        mine = sorted((r for r in rows if r["method"] == method), key=lambda r: int(r["t"]))
        out["fraction"] = np.array([float(r["fraction"]) for r in mine])
        out[method] = {
            m: {q: np.array([float(r[f"{m}_{q}"]) for r in mine]) for q in ("median", "q25", "q75")}
            for m in METRICS
        }
    return out


def improvement(ours: np.ndarray, naive: np.ndarray) -> np.ndarray:
    """(naive - ours) / naive, NaN where both are numerically zero (a tie)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        imp = (naive - ours) / naive
    tie = (np.abs(naive) < _ZERO) & (np.abs(ours) < _ZERO)
    return np.where(tie, np.nan, np.where(np.abs(naive) < _ZERO, -np.inf, imp))


def _nan_safe(fn, values: np.ndarray) -> float | None:
    """fn over the defined (non-NaN) values, None when every one is a tie."""
    values = values[~np.isnan(values)]
    return round(float(fn(values)), 4) if values.size else None


def summarise(run: Run, fractions: list[float]) -> dict:
    c = read_curves(run)
    fr = c["fraction"]
    cols = [int(np.argmin(np.abs(fr - f))) for f in fractions]
    res: dict = {"run": str(run.folder), "label": label(run), "metrics": {}}
    for m in METRICS:
        o, n = c["ours"][m]["median"], c["naive"][m]["median"]
        imp = improvement(o, n)
        late = fr > 0.5
        res["metrics"][m] = {
            "ours": [float(f"{o[j]:.4g}") for j in cols],
            "naive": [float(f"{n[j]:.4g}") for j in cols],
            "improvement": [None if np.isnan(imp[j]) else round(float(imp[j]), 4) for j in cols],
            "worst_all": _nan_safe(np.nanmin, imp),
            "worst_after_half": _nan_safe(np.nanmin, imp[late]),
            "mean_after_half": _nan_safe(np.nanmean, imp[late]),
        }
    return res


def _pct(v: float | None) -> str:
    return "tie" if v is None else f"{100 * v:+.1f}%"


def markdown(results: list[dict], fractions: list[float]) -> str:
    head = "| run | metric | " + " | ".join(f"{int(round(100 * f))}%" for f in fractions)
    head += " | worst (all) | worst (>50%) |"
    lines = [head, "|" + "---|" * (len(fractions) + 4)]
    for r in results:
        for m in METRICS:
            d = r["metrics"][m]
            cells = []
            for o, n, i in zip(d["ours"], d["naive"], d["improvement"], strict=True):
                pct = "tie" if i is None else f"{100 * i:+.1f}%"
                cells.append(f"{o:.3g} vs {n:.3g} ({pct})")
            lines.append(
                f"| {r['label']} | {m.upper()} | " + " | ".join(cells)
                + f" | {_pct(d['worst_all'])} | {_pct(d['worst_after_half'])} |"
            )
    return "\n".join(lines)


def figure(runs: list[Run], names: list[str], path: Path) -> None:
    """Median ADE, AMD and KLD against the observed fraction (Fig. 6): each run's
    topology-informed model (solid, interquartile band) and its naive GMM (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (run, name) in enumerate(zip(runs, names, strict=True)):
        c = read_curves(run)
        x = 100 * c["fraction"]
        for ax, m in zip(axes, METRICS, strict=True):
            col = colours[k % len(colours)]
            for method, style, lab in (("ours", "-", name), ("naive", "--", f"{name}: naive")):
                floor = _KLD_FLOOR if m == "kld" else 0.0
                d = {q: np.maximum(v, floor) for q, v in c[method][m].items()}
                ax.plot(x, d["median"], style, color=col, label=lab, lw=1.5)
                if method == "ours":  # one band per run keeps the figure readable
                    ax.fill_between(x, d["q25"], d["q75"], color=col, alpha=0.12, lw=0)
    for ax, m in zip(axes, METRICS, strict=True):
        ax.set_xlabel("observed (% of T)")
        ax.set_title(f"median {m.upper()}")
        ax.set_yscale("log")
        if m == "kld":  # medians fall to 1e-300 once the class is certain: floor the axis
            ax.set_ylim(bottom=_KLD_FLOOR)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("metres (ADE); AMD and KLD unitless")
    axes[0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", help="run folders or multirun folders")
    ap.add_argument("--fractions", nargs="+", type=float, default=[0.1, 0.25, 0.5, 0.75, 0.9])
    ap.add_argument("--figure", type=Path, help="write the Fig. 6-style figure here")
    ap.add_argument("--figure-runs", nargs="+", type=int, help="indices of the runs to draw")
    ap.add_argument("--names", nargs="+", help="legend names of the drawn runs")
    args = ap.parse_args(argv)
    runs = read_runs(args.paths)
    results = [summarise(r, args.fractions) for r in runs]
    print(markdown(results, args.fractions))
    if args.figure:
        idx = args.figure_runs or [0]
        names = args.names or [results[i]["label"] for i in idx]
        figure([runs[i] for i in idx], names, args.figure)
    print(json.dumps({"fractions": args.fractions, "runs": results}))


if __name__ == "__main__":
    main()
