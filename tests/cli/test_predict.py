"""``python -m topotorch.cli.predict``: per-step JSON lines from a model file and a CSV."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

import topotorch
from topotorch.cli.predict import main
from topotorch.data.csv import read_csv_tracks
from topotorch.data.resampling import resample_fixed_rate, resample_normalized
from topotorch.data.toy import make_toy_dataset
from topotorch.errors import OffSceneWarning
from topotorch.highlevel.vomp import VOMP
from topotorch.lowlevel.gmm import ClassGMM
from topotorch.online import OnlinePredictor
from topotorch.pipeline import register, train
from topotorch.predictor import TopologyInformedPredictor
from topotorch.resources import config_dir
from topotorch.topology import partial_signatures
from topotorch.topology.words import format_word

ROOT = Path(__file__).resolve().parents[2]
N_STEPS = 20


@pytest.fixture(scope="module")
def fixed_rate_run(tmp_path_factory):
    """A toy model trained through the application with ``dataset.time_base=fixed_rate``
    (the paper's low level: what is checked is the time base, not the expert's choice)."""
    out = tmp_path_factory.mktemp("run")
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3",
                               job_name="test"):
        cfg = compose("train", overrides=[
            "name=test", "lowlevel=gmm_paper", "dataset.n=150", f"dataset.n_steps={N_STEPS}",
            "dataset.time_base=fixed_rate", "dataset.dt=0.6",
            "evaluation.step_fraction=0.25", "evaluation.progress=false",
            "evaluation.figures=false",
        ])
    train(cfg, output_dir=out)
    return out


@pytest.fixture(scope="module")
def tracks_csv(tmp_path_factory):
    """Three toy paths walked at 1.3 m/s, sampled irregularly; the last strays out of the
    region for one point halfway."""
    data = make_toy_dataset(60, seed=9, n_steps=60).test
    rng = np.random.default_rng(0)
    rows = ["time,id,x,y"]
    for i, path in enumerate(data.trajectories[:3]):
        arc = np.r_[0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
        keep = np.sort(rng.choice(len(path), size=40, replace=False))
        keep[0] = 0
        pts, times = path[keep], 100.0 * i + arc[keep] / 1.3
        if i == 2:
            pts[20] = (-2.0, pts[20, 1])
        rows += [f"{t:.6f},agent{i},{x:.6f},{y:.6f}" for t, (x, y) in zip(times, pts, strict=True)]
    path = tmp_path_factory.mktemp("csv") / "tracks.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def read_lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_fixed_rate_run_records_its_time_base(fixed_rate_run):
    metrics = json.loads((fixed_rate_run / "metrics.json").read_text())
    assert {"ade", "amd", "kld"} <= set(metrics["methods"]["ours"])
    bundle = topotorch.load(fixed_rate_run / "model.pt")
    assert (bundle.time_base, bundle.dt) == ("fixed_rate", 0.6)
    assert OnlinePredictor(bundle).dt == 0.6
    assert bundle.meta["config"]["dataset"]["time_base"] == "fixed_rate"


def test_predict_writes_one_line_per_step_and_a_figure(fixed_rate_run, tracks_csv, tmp_path,
                                                      capsys):
    out, fig = tmp_path / "pred.jsonl", tmp_path / "pred.png"
    rc = main([f"model_path={fixed_rate_run / 'model.pt'}", f"input={tracks_csv}",
               f"output={out}", f"plot={fig}", "top_k=2"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "1 track(s) left the region" in err and "agent2" in err
    assert fig.stat().st_size > 5000
    lines = read_lines(out)
    model = topotorch.load(fixed_rate_run / "model.pt")
    online = OnlinePredictor(model)
    for track in read_csv_tracks(tracks_csv):
        mine = [r for r in lines if r["track"] == track.id]
        grid, valid = resample_fixed_rate(track, N_STEPS, 0.6)
        n = int(valid.sum())
        assert [r["step"] for r in mine] == list(range(1, n + 1))
        partials = partial_signatures(grid[:n], model.scene)
        assert [r["partial"] for r in mine] == [format_word(p) for p in partials]
        online.reset()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OffSceneWarning)
            for p, t in zip(track.points, track.times, strict=True):
                pred = online.update(p, t=t)
        last = mine[-1]
        assert last["time"] == pytest.approx(track.times[0] + 0.6 * (n - 1))
        assert len(last["top_classes"]) == 2
        assert last["top_classes"][0]["class"] == format_word(pred.top_classes(1)[0][0])
        assert last["top_classes"][0]["prob"] == pytest.approx(pred.top_class_prob, abs=1e-6)
        assert last["top_classes"][0]["prob"] >= last["top_classes"][1]["prob"]
        assert np.allclose(last["future_mean"], pred.future_mean(), atol=1e-4)
        assert len(last["future_mean"]) == N_STEPS - n
        assert last["outside_region"] == (track.id == "agent2")


def test_rows_past_the_models_horizon_are_reported_not_dropped_silently(
        fixed_rate_run, tracks_csv, tmp_path, capsys):
    out = tmp_path / "pred.jsonl"
    assert main([f"model_path={fixed_rate_run / 'model.pt'}", f"input={tracks_csv}",
                 f"output={out}", "dt=0.01"]) == 0
    err = capsys.readouterr().err
    assert f"last longer than the model's T={N_STEPS} steps of dt=0.01 s" in err
    assert "later rows were not predicted" in err
    assert max(r["step"] for r in read_lines(out)) == N_STEPS


def test_a_normalized_model_replays_each_resampled_track(tracks_csv, tmp_path, capsys):
    data = make_toy_dataset(150, seed=3, n_steps=N_STEPS)
    expert = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2)
    model = TopologyInformedPredictor(VOMP(), expert).fit(data.train)
    model.save(tmp_path / "model.pt")
    out = tmp_path / "pred.jsonl"
    assert main([f"model_path={tmp_path / 'model.pt'}", f"input={tracks_csv}",
                 f"output={out}"]) == 0
    assert "normalized time base" in capsys.readouterr().err
    lines = read_lines(out)
    tracks = read_csv_tracks(tracks_csv)
    assert len(lines) == N_STEPS * len(tracks)
    first = tracks[0]
    grid = resample_normalized(first, N_STEPS)
    mine = [r for r in lines if r["track"] == first.id]
    assert mine[-1]["time"] == pytest.approx(first.times[-1])
    batch = model.posterior(grid[None, :7], 7)
    top = int(np.argmax(batch.log_weights[0]))
    assert mine[6]["top_component"] == top
    assert np.allclose(mine[6]["future_mean"], batch.means[0, top, 7:], atol=1e-4)


@pytest.mark.parametrize(
    "args, message",
    [
        (["input=x.csv", "output=o.jsonl"], "the following arguments are required: --model"),
        (["model_path=m", "input=x", "output=o", "colour=red"],
         "unrecognized arguments: colour=red"),
        (["model_path=m", "input=x", "output=o", "top_k=two"], "--top-k: 'two' is not an integer"),
        (["--model", "m", "--input", "x", "--output", "o", "--dt", "-1"],
         "--dt: '-1' must be positive"),
        (["model_path", "--model", "m", "input=x", "output=o"],
         "unrecognized arguments: model_path"),
        (["model_path=m", "--model", "n", "input=x", "output=o"], "--model is given twice"),
    ],
)
def test_bad_arguments_are_usage_errors(args, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: ") and err.splitlines()[-1].endswith(message), err


def test_bad_files_are_one_line_errors(fixed_rate_run, tmp_path, capsys):
    model = fixed_rate_run / "model.pt"
    dup = tmp_path / "dup.csv"
    dup.write_text("0.0,a,1.0,5.0\n0.5,a,1.5,5.0\n0.5,a,1.7,5.0\n")
    cases = [
        ([f"model_path={tmp_path / 'none.pt'}", f"input={dup}"], "none.pt"),
        ([f"model_path={dup}", f"input={dup}"], "not a readable topotorch model file"),
        ([f"model_path={model}", f"input={tmp_path / 'none.csv'}"], "none.csv"),
        ([f"model_path={model}", f"input={dup}"], "two rows at time 0.5"),
    ]
    for args, message in cases:
        with pytest.raises(SystemExit, match="2"):
            main([*args, f"output={tmp_path / 'o.jsonl'}"])
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and err.count("\n") == 1, err
    # the predictions never replace the recording they are made from
    before = dup.read_text()
    with pytest.raises(SystemExit, match="2"):
        main([f"model_path={model}", f"input={dup}", f"output={dup}"])
    assert "is the input recording" in capsys.readouterr().err
    assert dup.read_text() == before


def test_module_entry_point_exits_non_zero_with_the_message():
    proc = subprocess.run(
        [sys.executable, "-m", "topotorch.cli.predict", "input=a.csv"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.splitlines()[-1].endswith(
        "error: the following arguments are required: --model, --output")


def test_help_prints_every_option(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for flag in ("--model", "--input", "--output", "--plot", "--plot-track", "--top-k", "--dt",
                 "--scale"):
        assert flag in out
    assert "model_path=<model file>" in out  # the name=value spelling is documented
