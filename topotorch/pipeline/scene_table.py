"""The leave-one-scene-out table of a sweep over ETH/UCY's folds (``aggregate``).

A sweep whose runs differ in ``dataset.split.test_scene`` (``experiment=eth_ucy_loo``)
is summarised as the field summarises it: one row per method, one column group per
test scene and their average over scenes, each the mean ADE / FDE of the single most
likely prediction (the mean of the most probable component) and minADE_N / minFDE_N
(the best of N coherent samples of each pedestrian-window's future, the error of
the best one per pedestrian: the field's "best of 20"), over every test window of
the scene. A second table gives what the field's table does not: the mean NLL per
future point, the coverage of the central 50% and 90% prediction regions and the
energy score. The published rows of :data:`PUBLISHED` follow, each with its source and
where its protocol differs.

:func:`write_scene_table` writes ``eth_ucy.md`` and ``eth_ucy.csv`` into the sweep folder.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from topotorch.pipeline.outputs import write_csv, write_text

__all__ = ["PUBLISHED", "SCENE_KEY", "is_scene_sweep", "scene_rows", "write_scene_table"]

# the runs are topotorch.pipeline.aggregate's Run records, read by attribute: aggregate
# imports this module, so this one does not import it back
Run = Any

log = logging.getLogger(__name__)

SCENE_KEY = "dataset.split.test_scene"
_SCENE = re.compile(r"^\+{0,2}" + re.escape(SCENE_KEY) + r"=(\S+)$")
SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
# the field's columns, and the calibration table's
ERRORS = ("ade", "fde", "min_ade_n", "min_fde_n")
CALIBRATION = ("nll", "coverage_50", "coverage_90", "energy_score")
_NAMES = {"ours": "ours", "naive": "naive GMM", "naive_mdn": "naive MDN",
          "constant_velocity": "constant velocity",
          "linear": "linear", "oracle": "ours with the true class"}

# (method, per-scene (ADE, FDE) or None, average (ADE, FDE), source and protocol note)
PUBLISHED: tuple[tuple[str, dict | None, tuple[float, float], str], ...] = (
    ("Linear (most likely)", None, (0.79, 1.59),
     "as copied in Social-STGCNN's table (Mohamed et al., CVPR 2020); a least-squares "
     "line per pedestrian, no samples"),
    ("Social-GAN 20V-20 (best of 20)",
     {"eth": (0.71, 1.29), "hotel": (0.48, 1.02), "univ": (0.56, 1.18),
      "zara1": (0.34, 0.69), "zara2": (0.31, 0.64)}, (0.48, 0.96),
     "the released models, agrimgupta92/sgan MODEL_ZOO.md; the average is of the five "
     "scenes"),
    ("Social-STGCNN (best of 20)", None, (0.44, 0.75),
     "Mohamed et al., CVPR 2020: best of 20 samples per pedestrian, averaged over scenes"),
    ("Trajectron++ (best of 20)", None, (0.18, 0.40),
     "Salzmann et al., ECCV 2020: averaged over pedestrians, not over scenes; its inputs "
     "saw the future (its repository's issues 26, 40 and 53); its most likely row is "
     "0.37 / 0.95"),
    ("AgentFormer (best of 20)", None, (0.23, 0.39),
     "Yuan et al., ICCV 2021, as corrected"),
    ("EqMotion (best of 20)", None, (0.21, 0.35), "Xu et al., CVPR 2023"),
)


def _scene(run: Run) -> str | None:
    for override in run.overrides:
        found = _SCENE.match(override)
        if found:
            return found.group(1)
    return None


def is_scene_sweep(runs: Sequence[Run]) -> bool:
    """Whether the runs are folds of one leave-one-scene-out sweep: each names its test
    scene, and no two the same one."""
    scenes = [_scene(r) for r in runs]
    return len(runs) > 1 and None not in scenes and len(set(scenes)) == len(scenes)


def _by_scene(runs: Sequence[Run]) -> dict[str, Run]:
    """The runs by test scene, in the field's order of the scenes (others after, sorted)."""
    found = {_scene(r): r for r in runs}
    order = [s for s in SCENES if s in found] + sorted(set(found) - set(SCENES))
    return {s: found[s] for s in order}


def _label(run: Run) -> str:
    return sorted(run.metrics["horizons"])[0]


def _value(run: Run, method: str, metric: str) -> float:
    """The mean over the scene's test windows (coverage: its mean share) at the run's
    one observed count."""
    label = _label(run)
    means = run.metrics.get("means", {}).get("methods", {}).get(method, {})
    if metric in means:
        return float(means[metric][label])
    if metric.startswith("coverage"):
        return float(run.metrics["methods"][method][metric][label])
    return math.nan


def scene_rows(runs: Sequence[Run]) -> list[dict]:
    """One row per method: ``{"method", "<scene>/<metric>", "average/<metric>"}`` over
    :data:`ERRORS` and :data:`CALIBRATION` (the average over the scenes present)."""
    by_scene = _by_scene(runs)
    order = list(by_scene)
    methods: list[str] = []
    for r in runs:
        methods += [m for m in r.metrics["methods"] if m not in methods and m != "oracle"]
    rows = []
    for method in methods:
        row: dict = {"method": _NAMES.get(method, method)}
        for metric in (*ERRORS, *CALIBRATION):
            values = [_value(by_scene[s], method, metric) for s in order]
            for s, v in zip(order, values, strict=True):
                row[f"{s}/{metric}"] = v
            row[f"average/{metric}"] = (sum(values) / len(values)
                                        if all(math.isfinite(v) for v in values) else math.nan)
        rows.append(row)
    return rows


def _pair(row: dict, scene: str, a: str, b: str) -> str:
    x, y = row.get(f"{scene}/{a}", math.nan), row.get(f"{scene}/{b}", math.nan)
    if not (math.isfinite(x) and math.isfinite(y)):
        return "-"
    return f"{x:.3f} / {y:.3f}"


def render_scene_table(runs: Sequence[Run], rows: Sequence[dict]) -> str:
    """``eth_ucy.md``: the field's table, the calibration table, the published rows."""
    by_scene = _by_scene(runs)
    order = list(by_scene)
    n = {s: by_scene[s].metrics["n_scored"]["ours"][_label(by_scene[s])] for s in order}
    best_of = next((r.metrics.get("best_of_n", {}).get("n") for r in runs), None)
    cols = [*order, "average"]
    out = ["# Leave one scene out", "",
           "Mean over each test scene's pedestrian-windows (m): ADE / FDE of the single "
           f"most likely prediction, then minADE_{best_of} / minFDE_{best_of} (the best "
           f"of {best_of} coherent samples per pedestrian-window). Test windows: "
           + ", ".join(f"{s} {n[s]:,}" for s in order) + "; the average is over scenes.",
           "", "| method | " + " | ".join(f"{c} ADE / FDE" for c in cols) + " | "
           + " | ".join(f"{c} min / min" for c in cols) + " |",
           "|---|" + "---|" * (2 * len(cols))]
    for row in rows:
        out.append(f"| {row['method']} | "
                   + " | ".join(_pair(row, c, "ade", "fde") for c in cols) + " | "
                   + " | ".join(_pair(row, c, "min_ade_n", "min_fde_n") for c in cols) + " |")
    out += ["", "## Calibration and proper scores", "",
            "Mean NLL per future point (nats), the share of future points inside the "
            "central 50% / 90% prediction regions of their step's predictive mixture "
            "(calibrated: 0.50 / 0.90), and the mean energy score of the samples (m).", "",
            "| method | " + " | ".join(f"{c} NLL | {c} cover 50 / 90 | {c} ES" for c in cols)
            + " |", "|---|" + "---|" * (3 * len(cols))]
    for row in rows:
        cells = []
        for c in cols:
            nll, es = row.get(f"{c}/nll", math.nan), row.get(f"{c}/energy_score", math.nan)
            cells += [f"{nll:.3f}" if math.isfinite(nll) else "-",
                      _pair(row, c, "coverage_50", "coverage_90"),
                      f"{es:.3f}" if math.isfinite(es) else "-"]
        out.append(f"| {row['method']} | " + " | ".join(cells) + " |")
    out += ["", "## Published (ADE / FDE, m)", "",
            "| method | " + " | ".join(SCENES) + " | average | source and protocol |",
            "|---|" + "---|" * (len(SCENES) + 2)]
    for method, per_scene, avg, note in PUBLISHED:
        cells = [f"{per_scene[s][0]:.2f} / {per_scene[s][1]:.2f}" if per_scene else "-"
                 for s in SCENES]
        out.append(f"| {method} | " + " | ".join(cells)
                   + f" | {avg[0]:.2f} / {avg[1]:.2f} | {note} |")
    return "\n".join(out) + "\n"


def write_scene_table(sweep_dir: str | Path, runs: Sequence[Run]) -> list[dict]:
    """Write ``eth_ucy.md`` and ``eth_ucy.csv`` into ``sweep_dir``; returns the rows."""
    sweep_dir = Path(sweep_dir)
    rows = scene_rows(runs)
    write_text(sweep_dir / "eth_ucy.md", render_scene_table(runs, rows))
    write_csv(sweep_dir / "eth_ucy.csv", rows)
    log.info("leave one scene out: %d scenes x %d methods written to %s", len(runs),
             len(rows), sweep_dir / "eth_ucy.md")
    return rows
