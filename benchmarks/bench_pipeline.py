"""Wall time of whole runs, with the honest-evaluation instrument on and off.

    python -m benchmarks.bench_pipeline [--skip-toy] [--skip-cv]

Two commands, each run twice in the same invocation:

- the toy default run, ``python train.py highlevel=vomp lowlevel=gmm``;
- ``evaluation.cv_folds=5`` on a 70-track CSV recording (seeded toy paths written as
  a CSV of time, id, x, y and a scene YAML, brought in through ``dataset=csv`` as a
  user would).

The reference is the same command with the instrument's added work switched off
(``evaluation.n_samples=0 evaluation.n_resamples=1 evaluation.topology_metrics=false``):
the difference is what validation scoring aside, the bootstrap, the coherent samples
and the topology metrics cost. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEAN = ["evaluation.n_samples=0", "evaluation.n_resamples=1",
        "evaluation.topology_metrics=false"]


def _timed(args: list[str], run_dir: Path) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "train.py", *args, f"hydra.run.dir={run_dir}"],
                          cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{proc.stderr[-2000:]}")
    return wall


def _recording(folder: Path, n_tracks: int = 70) -> list[str]:
    from topotorch.data.toy import make_toy_trajectories

    data = make_toy_trajectories(n_tracks, seed=11, n_steps=40)
    data.scene.to_yaml(folder / "scene.yaml")
    lines = ["time,id,x,y"] + [
        f"{0.4 * k:.2f},walker{i},{x:.5f},{y:.5f}"
        for i, traj in enumerate(data.trajectories) for k, (x, y) in enumerate(traj)
    ]
    (folder / "tracks.csv").write_text("\n".join(lines) + "\n")
    return ["dataset=csv", f"dataset.path={folder / 'tracks.csv'}",
            f"dataset.scene={folder / 'scene.yaml'}", "dataset.n_steps=40"]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-toy", action="store_true")
    parser.add_argument("--skip-cv", action="store_true")
    args = parser.parse_args(argv)
    out: dict = {"benchmark": "pipeline_wall"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not args.skip_toy:
            toy = ["highlevel=vomp", "lowlevel=gmm", "evaluation.progress=false"]
            out["toy_default_s"] = round(_timed(toy, tmp / "toy"), 1)
            out["toy_lean_reference_s"] = round(_timed(toy + LEAN, tmp / "toy_lean"), 1)
        if not args.skip_cv:
            csv = _recording(tmp) + ["highlevel=vomp", "lowlevel=gmm",
                                     "evaluation.cv_folds=5", "evaluation.progress=false"]
            out["csv70_cv5_s"] = round(_timed(csv, tmp / "cv"), 1)
            out["csv70_cv5_lean_reference_s"] = round(_timed(csv + LEAN, tmp / "cv_lean"), 1)
            metrics = json.loads((tmp / "cv" / "metrics.json").read_text())
            out["csv70_tracks_tested"] = metrics["splits"]["test"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
