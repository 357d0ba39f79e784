"""A goal-to-goal lab recording, tried as a new user would: describe, then train, no overrides.

    python -m experiments.lab_recording [--n-tracks 70] [--seed 0] [--folds 0] [--out FOLDER]

A 12 m x 9 m lab with three boxes (a table, a shelf, a crate) and five goals inside
the room (not on its walls): each walker goes from one goal to another, around the
boxes on a side of its own, at a walking speed of its own, sampled at 10 Hz with
centimetre noise. The recording (``tracks.csv``: time, id, x, y) and its scene
(``scene.yaml``) are written to ``--out`` (default: a temporary folder), then

    python -m topotorch.cli.describe dataset=csv dataset.path=... dataset.scene=...
    python train.py dataset=csv dataset.path=... dataset.scene=...

run with nothing else (``--folds 5`` adds ``evaluation.cv_folds=5``: every track
tested once, by stratified folds). Prints describe's report and one JSON line: tracks written and
kept, classes, wall times, and ours' paired ADE / AMD improvement over the naive GMM at
25 / 50 / 75% of T.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from experiments.small_recording import paired_vs_naive

ROOT = Path(__file__).resolve().parents[1]

ROOM = (12.0, 9.0)
BOXES = {"table": (3.5, 5.5, 3.0, 4.5), "shelf": (7.0, 8.0, 5.5, 7.5),
         "crate": (8.5, 9.5, 1.5, 2.5)}
GOALS = np.array([[1.5, 1.5], [1.5, 7.5], [6.0, 8.0], [10.5, 7.0], [10.5, 4.0], [6.0, 1.2]])
CLEARANCE = 0.35  # metres a walker keeps from a box


def lab_scene_dict() -> dict:
    w, h = ROOM
    return {
        "name": "lab",
        "ray_direction": [0.0, 1.0],
        "boundary": [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]],
        "obstacles": [
            {"name": name, "polygon": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]}
            for name, (x0, x1, y0, y1) in BOXES.items()
        ],
    }


def _clear(points: np.ndarray) -> bool:
    for x0, x1, y0, y1 in BOXES.values():
        inside = ((points[:, 0] > x0 - CLEARANCE) & (points[:, 0] < x1 + CLEARANCE)
                  & (points[:, 1] > y0 - CLEARANCE) & (points[:, 1] < y1 + CLEARANCE))
        if inside.any():
            return False
    w, h = ROOM
    return bool((points > 0.2).all() and (points[:, 0] < w - 0.2).all()
                and (points[:, 1] < h - 0.2).all())


def _walk(rng: np.random.Generator, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """A smooth path from ``start`` to ``end`` around the boxes: a cubic Bezier curve
    through two control points offset to one side, redrawn until it keeps clear."""
    d = end - start
    normal = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
    s = np.linspace(0.0, 1.0, 400)[:, None]
    for tries in range(400):
        spread = 1.0 + 0.02 * tries  # widen the detours when the straight ones collide
        a, b = rng.normal(0.0, 2.0 * spread, 2)
        c1 = start + d / 3 + a * normal + rng.normal(0, 0.3, 2)
        c2 = start + 2 * d / 3 + b * normal + rng.normal(0, 0.3, 2)
        curve = ((1 - s) ** 3 * start + 3 * (1 - s) ** 2 * s * c1 + 3 * (1 - s) * s**2 * c2
                 + s**3 * end)
        if _clear(curve):
            return curve
    raise RuntimeError(f"no clear path from {start} to {end}")


def make_lab_tracks(n_tracks: int, seed: int) -> list[np.ndarray]:
    """``n_tracks`` (n_i, 3) arrays of (time s, x m, y m) at 10 Hz, goal to goal."""
    rng = np.random.default_rng(seed)
    tracks = []
    while len(tracks) < n_tracks:
        i, j = rng.choice(len(GOALS), 2, replace=False)
        start = GOALS[i] + rng.normal(0, 0.25, 2)
        end = GOALS[j] + rng.normal(0, 0.25, 2)
        curve = _walk(rng, start, end)
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))]
        speed = rng.uniform(0.9, 1.5)
        times = np.arange(0.0, arc[-1] / speed, 0.1)
        pts = np.stack([np.interp(times * speed, arc, curve[:, k]) for k in (0, 1)], axis=1)
        pts += rng.normal(0, 0.02, pts.shape)
        tracks.append(np.column_stack([times + 30.0 * len(tracks), pts]))
    return tracks


def write_lab_recording(folder: Path, n_tracks: int = 70, seed: int = 0) -> list[str]:
    """Write ``tracks.csv`` and ``scene.yaml`` to ``folder``; returns the dataset overrides."""
    import yaml

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scene.yaml").write_text(yaml.safe_dump(lab_scene_dict(), sort_keys=False))
    lines = ["time,id,x,y"] + [
        f"{t:.2f},person{k},{x:.3f},{y:.3f}"
        for k, track in enumerate(make_lab_tracks(n_tracks, seed)) for t, x, y in track
    ]
    (folder / "tracks.csv").write_text("\n".join(lines) + "\n")
    return ["dataset=csv", f"dataset.path={folder / 'tracks.csv'}",
            f"dataset.scene={folder / 'scene.yaml'}"]


def _run(cmd: list[str]) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    return proc, time.perf_counter() - t0


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-tracks", type=int, default=70)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--folds", type=int, default=0,
                        help="evaluation.cv_folds for the training run (0: the default split)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.out or Path(tmp)
        dataset = write_lab_recording(folder, args.n_tracks, args.seed)
        described, describe_s = _run([sys.executable, "-m", "topotorch.cli.describe", *dataset,
                                      f"hydra.run.dir={folder / 'describe'}"])
        print(described.stdout)
        run = folder / "run"
        folds = [f"evaluation.cv_folds={args.folds}"] if args.folds else []
        _, train_s = _run([sys.executable, "train.py", *dataset, *folds,
                           f"hydra.run.dir={run}"])
        report = json.loads((folder / "describe" / "describe.json").read_text())
        metrics = json.loads((run / "metrics.json").read_text())
        imp = paired_vs_naive(metrics)
        print(json.dumps({
            "benchmark": "lab_recording", "n_tracks": args.n_tracks, "folds": args.folds,
            "kept": report["n_tracks"], "n_classes": report["n_classes"],
            "splits": metrics["splits"], "describe_s": round(describe_s, 1),
            "train_s": round(train_s, 1), "vs_naive": imp,
        }))


if __name__ == "__main__":
    main()
