"""Interrupted runs leave no half-written outputs; interrupted sweeps resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
QUIET = ["evaluation.progress=false", "dataset.n_steps=20"]


def _spawn(args):
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.Popen([sys.executable, *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_for(predicate, proc, timeout=180.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    raise AssertionError("timed out waiting for the run")


def _status(run: Path) -> dict:
    try:
        return json.loads((run / "status.json").read_text())
    except (OSError, ValueError):
        return {}


def _assert_outputs_whole(run: Path):
    assert not list(run.glob(".*.tmp")), "a temporary file was left behind"
    if (run / "metrics.json").exists():
        json.loads((run / "metrics.json").read_text())
    if (run / "metrics_by_horizon.csv").exists():
        rows = list(csv.DictReader(open(run / "metrics_by_horizon.csv")))
        assert rows and all(len(r) == len(rows[0]) for r in rows)
    for png in run.glob("*.png"):
        assert png.read_bytes()[-8:] == b"IEND\xaeB`\x82", f"{png.name} is truncated"


# each starts the command afresh (seconds of imports, over 10 s on a busy machine): both
# in the slow set, and in the share of it that .ci/run runs
@pytest.mark.parametrize("sig, expected", [
    pytest.param(signal.SIGTERM, "failed", marks=[pytest.mark.slow, pytest.mark.ci_slow]),
    pytest.param(signal.SIGKILL, "running", marks=[pytest.mark.slow, pytest.mark.ci_slow]),
])
def test_killed_run_leaves_whole_files_and_says_it_did_not_finish(tmp_path, sig, expected):
    run = tmp_path / "run"
    proc = _spawn(["train.py", f"hydra.run.dir={run}", "dataset.n=3000", *QUIET])
    # kill it part way: once it has started writing its run folder
    started = _wait_for(lambda: _status(run).get("status") == "running", proc)
    assert started, "the run ended before it could be interrupted"
    time.sleep(1.0)
    proc.send_signal(sig)
    proc.wait(timeout=60)
    status = _status(run)
    assert status.get("status") in (expected, "completed")
    if status["status"] != "completed":  # it really was interrupted
        assert proc.returncode != 0
    _assert_outputs_whole(run)


def test_a_run_stopped_by_sigterm_in_process_marks_itself_failed(tmp_path):
    """The SIGTERM case above in the default suite: the command's entry point in this process
    (no fresh interpreter), sent SIGTERM once its run folder says it is running."""
    from tests.pipeline.test_run import main_in_process

    run = tmp_path / "run"
    finished = threading.Event()

    def stop():
        while not finished.is_set():
            if _status(run).get("status") == "running":
                time.sleep(0.5)
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(0.05)

    # the command installs its own handler while it runs; one that comes after is ignored
    held = signal.signal(signal.SIGTERM, lambda signum, frame: None)
    stopper = threading.Thread(target=stop, daemon=True)
    stopper.start()
    try:
        with pytest.raises(SystemExit) as done:
            main_in_process("train", f"hydra.run.dir={run}", "dataset.n=3000", *QUIET)
    finally:
        finished.set()
        stopper.join(timeout=60)
        signal.signal(signal.SIGTERM, held)
    assert done.value.code == 128 + signal.SIGTERM
    assert _status(run)["status"] == "failed"
    _assert_outputs_whole(run)


@pytest.mark.slow  # two commands, four runs
@pytest.mark.ci_slow
def test_interrupted_sweep_resumes_and_skips_finished_runs(tmp_path):
    sweep = tmp_path / "sweep"
    # the paper's low level (one structure, no choice on validation): four quick runs
    args = ["train.py", "-m", "highlevel=vomp,ngram", "seed=0,1", "dataset.n=200",
            "lowlevel=gmm_paper", "evaluation.n_samples=0", "evaluation.n_resamples=200",
            "evaluation.figures=false", f"hydra.sweep.dir={sweep}", *QUIET]
    proc = _spawn(args)

    def completed():
        return sorted(p.parent for p in sweep.glob("*/status.json")
                      if _status(p.parent).get("status") == "completed")

    _wait_for(lambda: len(completed()) >= 2, proc)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=60)
    first = completed()
    assert 2 <= len(first) < 4, "the sweep was not interrupted part way"
    stamps = {p: _status(p)["updated"] for p in first}

    proc = _spawn(args)
    assert proc.wait(timeout=300) == 0
    runs = completed()
    assert len(runs) == 4
    assert all(_status(p)["updated"] == stamps[p] for p in first), "finished runs were rerun"
    rows = (sweep / "runs.csv").read_text().splitlines()
    assert len(rows) == 5  # header + all four runs
