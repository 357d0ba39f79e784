"""A small many-class recording through the generic CSV path, with its defaults.

    python -m experiments.small_recording [--n-tracks 70] [--folds 5] [--seed 0] [--out FOLDER]

What a user with a lab recording does: ``n_tracks`` seeded pillars walkers
(``dataset=pillars``'s hall and walker, written out as a CSV of time, id, x, y beside
the hall's scene YAML, kept in ``--out`` when given) brought in through ``dataset=csv``
with every default, scored by ``evaluation.cv_folds`` stratified folds so that every
track is tested once. Prints
one JSON line: the classes and their sizes, how many log lines report a skipped class
(a class with a training track left out), the tracks tested, the share of queries
whose P(h | p) had to fall back, the wall time and ours' paired ADE / AMD improvement
over the naive GMM at 25 / 50 / 75% of T.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def write_recording(folder: Path, n_tracks: int, seed: int) -> tuple[list[str], Counter]:
    from topotorch.data.pillars import make_pillars_trajectories
    from topotorch.topology.words import format_word

    data = make_pillars_trajectories(n_tracks, seed=seed, n_steps=60)
    data.scene.to_yaml(folder / "scene.yaml")
    lines = ["time,id,x,y"] + [
        f"{0.5 * k:.2f},walker{i},{x:.4f},{y:.4f}"
        for i, traj in enumerate(data.trajectories) for k, (x, y) in enumerate(traj)
    ]
    (folder / "tracks.csv").write_text("\n".join(lines) + "\n")
    counts = Counter(f"({format_word(w)})" for w in data.words)
    return ["dataset=csv", f"dataset.path={folder / 'tracks.csv'}",
            f"dataset.scene={folder / 'scene.yaml'}"], counts


def paired_vs_naive(metrics: dict) -> dict[str, str]:
    """Ours' paired ADE / AMD improvement over the naive GMM at 25 / 50 / 75% of T from a
    run's metrics.json, as ``{"ade_25%": "+12.3% [+4, +20]", ...}``."""
    out = {}
    for metric in ("ade", "amd"):
        for label, p in metrics["paired"]["naive"][metric].items():
            if label in ("25%", "50%", "75%"):
                out[f"{metric}_{label}"] = (f"{100 * p['improvement']:+.1f}% "
                                            f"[{100 * p['ci'][0]:+.0f}, {100 * p['ci'][1]:+.0f}]")
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-tracks", type=int, default=70)
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None,
                        help="keep the recording (and the run) in this folder")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = args.out or Path(tmp)
        tmp.mkdir(parents=True, exist_ok=True)
        dataset, counts = write_recording(tmp, args.n_tracks, args.seed)
        run = tmp / "run"
        cmd = [sys.executable, "train.py", *dataset, f"evaluation.cv_folds={args.folds}",
               "evaluation.progress=false", "evaluation.figures=false", f"seed={args.seed}",
               f"hydra.run.dir={run}"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
        metrics = json.loads((run / "metrics.json").read_text())
        skipped = [line for line in proc.stderr.splitlines()
                   if "skipped" in line or "skipping" in line]
        fallback = metrics.get("signature", {}).get("fallback_rate", {})
        imp = paired_vs_naive(metrics)
        out = {"benchmark": "small_recording", "n_tracks": args.n_tracks,
               "n_classes": len(counts), "class_sizes": dict(counts.most_common()),
               "tracks_tested": metrics["splits"]["test"],
               "classes_skipped_log_lines": len(skipped),
               "fallback_rate": {k: round(float(v), 3) for k, v in fallback.items()
                                 if k in ("25%", "50%", "75%")},
               "wall_s": round(wall, 1), "vs_naive": imp}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
