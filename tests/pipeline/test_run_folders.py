"""No data loss: run folders are locked, reruns must match, evaluations get their own folder."""

from __future__ import annotations

import json
import multiprocessing as mp
import time

import pytest

from tests.pipeline.test_run import compose_evaluate, compose_train, quick
from topotorch.errors import ConfigError
from topotorch.pipeline import evaluate, train
from topotorch.pipeline.outputs import LOCK_FILE, config_differences, run_folder_lock

QUICK = ["evaluation.n_samples=0", "evaluation.n_resamples=100"]


def _hold(folder, ready, release):
    with run_folder_lock(folder):
        ready.set()
        release.wait(30)


def test_a_held_run_folder_is_refused_with_the_holder_named(tmp_path):
    # a fork holds the lock: a spawned process would spend seconds importing the library
    ctx = mp.get_context("fork")
    ready, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold, args=(tmp_path, ready, release))
    holder.start()
    try:
        assert ready.wait(60)
        with pytest.raises(ConfigError, match=rf"run folder {tmp_path} is in use by another "
                                              rf"run \(pid {holder.pid}\)"):
            with run_folder_lock(tmp_path):
                pass
    finally:
        release.set()
        holder.join(30)
    with run_folder_lock(tmp_path):  # released with its holder
        assert (tmp_path / LOCK_FILE).exists()


def test_config_differences_name_every_differing_key():
    old = {"a": 1, "b": {"c": 2, "d": [1, 2]}, "e": "x"}
    new = {"a": 1, "b": {"c": 3, "d": [1, 2]}, "f": True}
    assert config_differences(old, new) == ["b.c: 2 -> 3", "e: 'x' -> (absent)",
                                            "f: (absent) -> True"]
    assert config_differences(old, old) == []


def test_a_rerun_is_skipped_only_with_the_same_config(tmp_path, caplog):
    out = tmp_path / "run"
    cfg = compose_train(quick("vomp", "per_class", *QUICK))
    first = train(cfg, output_dir=out)
    stamp = (out / "metrics.json").stat().st_mtime_ns
    with caplog.at_level("INFO"):
        assert train(cfg, output_dir=out) == first
    assert "skipping" in caplog.text and (out / "metrics.json").stat().st_mtime_ns == stamp
    other = compose_train(quick("vomp", "per_class", *QUICK, "lowlevel.n_components=2"))
    with pytest.raises(ConfigError, match=r"holds a completed run of another config "
                                          r"\(lowlevel.n_components: 3 -> 2\)"):
        train(other, output_dir=out)
    assert (out / "metrics.json").stat().st_mtime_ns == stamp  # kept as it was


def test_evaluating_into_a_training_folder_writes_its_own_subfolder(tmp_path):
    out = tmp_path / "run"
    train(compose_train(quick("vomp", "per_class", *QUICK, "evaluation.figures=false")),
          output_dir=out)
    before = (out / "metrics.json").read_text()
    time.sleep(1.1)  # the subfolder is named by the second
    evaluate(compose_evaluate([f"run_dir={out}", *QUICK, "evaluation.figures=false",
                               "evaluation.progress=false"]), output_dir=out)
    assert (out / "metrics.json").read_text() == before
    (sub,) = (out / "evaluations").iterdir()
    assert json.loads((sub / "metrics.json").read_text())["scored_on"] == "test"
    assert json.loads((sub / "status.json").read_text())["kind"] == "evaluate"
    assert json.loads((out / "status.json").read_text())["kind"] == "train"
