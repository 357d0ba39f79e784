"""End-to-end tests of the application: Hydra composition, train, evaluate, sweeps."""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf.errors import ConfigKeyError, ValidationError

import topotorch
from topotorch.pipeline import evaluate, register, train
from topotorch.resources import config_dir

ROOT = Path(__file__).resolve().parents[2]
CONF = config_dir()

TINY = [
    "name=test",
    "dataset.n=150",
    "dataset.n_steps=20",
    "evaluation.step_fraction=0.25",
    "evaluation.progress=false",
    "evaluation.figures=false",
    "highlevel.max_epochs=2",  # only for neural high-level models, filtered below
]
NEURAL = {
    "autoregressive": ["highlevel.max_epochs=2", "highlevel.hidden_size=8"],
    "mdn": ["lowlevel.max_epochs=2", "lowlevel.hidden_sizes=[16]", "lowlevel.patience=1",
            "lowlevel.frame=heading"],
}


def tiny(highlevel: str, lowlevel: str, *extra: str) -> list[str]:
    base = [o for o in TINY if not o.startswith("highlevel.")]
    return [f"highlevel={highlevel}", f"lowlevel={lowlevel}", *base,
            *NEURAL.get(highlevel, []), *NEURAL.get(lowlevel, []), *extra]


# The per-class GMM's structure pinned to the paper's (fixed counts, full covariances, no
# basis) and fewer bootstrap resamples: for tests of the application rather than of what
# the GMMs choose on validation, which takes many fits (tests/selection runs those
# defaults end to end). The naive GMM copies a per-class GMM's settings; beside another
# expert it uses its own.
PINNED_GMM = ["lowlevel.allocation=fixed", "lowlevel.covariance=full", "lowlevel.basis=none"]
PINNED_NAIVE = ["baseline.naive.covariance=full", "baseline.naive.basis=none"]


def quick(highlevel: str, lowlevel: str, *extra: str) -> list[str]:
    pinned = PINNED_GMM if lowlevel == "per_class" else PINNED_NAIVE
    return tiny(highlevel, lowlevel, *pinned, "evaluation.n_resamples=200", *extra)


@functools.cache
def registered() -> None:
    """register() (the schemas into Hydra's ConfigStore) once per process: it is
    idempotent, and takes a tenth of a second or more each time."""
    register()


def compose_train(overrides: list[str]):
    registered()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="test"):
        return compose("train", overrides=overrides)


def compose_evaluate(overrides: list[str]):
    registered()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="test"):
        return compose("evaluate", overrides=overrides)


def _no_constant(name):
    raise AssertionError(f"metrics.json holds {name}, which is not JSON")


@pytest.mark.parametrize("lowlevel", ["per_class", "mdn"])
@pytest.mark.parametrize("highlevel", ["vomp", "ngram", "autoregressive"])
def test_every_combination_trains_and_evaluates(tmp_path, highlevel, lowlevel):
    cfg = compose_train(quick(highlevel, lowlevel))
    value = train(cfg, output_dir=tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    # sweepers receive the validation figure; the test split is scored once, beside it
    assert value == metrics["validation"]["methods"]["ours"]["ade"]["50%"]
    assert metrics["scored_on"] == "test" and metrics["validation"]["scored_on"] == "validation"
    assert metrics["splits"] == {"train": 108, "val": 12, "test": 30}
    assert metrics["n_components"]["ours"] == metrics["n_components"]["naive"]
    twin = ["naive_mdn"] if lowlevel == "mdn" else []  # the MDN brings its naive twin
    assert metrics["baselines"] == [*twin, "naive", "constant_velocity"]
    for method in ("ours", "naive", "constant_velocity"):
        for name in ("ade", "amd", "nll", "min_ade_n", "obstacle_cut", "class_accuracy",
                     "coverage_50", "coverage_90", "energy_score"):
            assert set(metrics["methods"][method][name]) == {"25%", "50%", "75%"}
        for label in ("25%", "50%", "75%"):
            low, high = (metrics["methods"][method][f"coverage_{p}"][label] for p in (50, 90))
            assert 0.0 <= low <= high <= 1.0
            assert metrics["methods"][method]["energy_score"][label] > 0.0
    assert metrics["coverage_levels"] == {"coverage_50": 0.5, "coverage_90": 0.9}
    # coverage has no better direction: never compared paired; the energy score is
    assert "coverage_90" not in metrics["paired"]["naive"]
    assert "energy_score" in metrics["paired"]["naive"]
    assert "energy_score" in metrics["means"]["methods"]["ours"]
    for b in ("naive", "constant_velocity"):
        c = metrics["paired"][b]["ade"]["50%"]
        assert c["n"] == 30 and c["ci"][0] <= c["improvement"] <= c["ci"][1]
    assert json.loads((tmp_path / "status.json").read_text())["status"] == "completed"
    # strict JSON: a comparison a baseline cannot make (constant velocity has no KLD) is
    # left out, not written as NaN
    strict = json.loads((tmp_path / "metrics.json").read_text(), parse_constant=_no_constant)
    assert "kld" not in strict["paired"]["constant_velocity"]
    assert "kld" in strict["paired"]["naive"]
    rows = (tmp_path / "metrics_by_horizon.csv").read_text().splitlines()
    assert rows[0].startswith("t,label,fraction,method,protocol,ade_median")
    assert "nan" not in (tmp_path / "metrics_by_horizon.csv").read_text().lower()
    # header + (ours, the oracle, the baselines) x 4 horizons
    assert len(rows) == 1 + (2 + len(metrics["baselines"])) * 4
    bundle = topotorch.load(tmp_path / "model.pt")
    model = bundle.model
    assert type(model.highlevel).__name__ == cfg.highlevel._target_.rsplit(".", 1)[1]
    assert type(model.lowlevel).__name__ == cfg.lowlevel._target_.rsplit(".", 1)[1]
    assert type(bundle.baselines["naive"].expert).__name__ == "NaiveGMM"
    assert type(bundle.baselines["constant_velocity"].expert).__name__ == "ConstantVelocity"
    assert (bundle.time_base, bundle.dt) == ("normalized", None)
    # what the fits chose, and on which data, is recorded
    chosen = metrics["chosen"]
    curves = {"autoregressive": ("highlevel", "autoregressive", "val_logloss"),
              "mdn": ("lowlevel", "ConditionalMDN-heading", "val_nll")}
    for name in (highlevel, lowlevel):
        if name in curves:  # a neural model: its training curve and epochs are kept
            part, folder, column = curves[name]
            with open(tmp_path / "lightning" / folder / "version_0" / "metrics.csv") as fh:
                header = fh.readline().strip().split(",")
            assert column in header
            assert chosen[part]["n_epochs"] >= 1 and "best_epoch" in chosen[part]
            assert chosen[part]["validation_source"] == "validation"
    if lowlevel != "mdn":
        assert set(chosen["lowlevel"]["n_components_per_class"]) == {"()", "(1)", "(1, 2)"}


@pytest.fixture(scope="module")
def vomp_per_class_run(tmp_path_factory):
    """One run of ``quick("vomp", "per_class")``, trained once for the tests below that read it
    and write nothing into it."""
    run = tmp_path_factory.mktemp("vomp_per_class")
    train(compose_train(quick("vomp", "per_class")), output_dir=run)
    return run


def test_a_run_records_what_produced_it(vomp_per_class_run):
    prov = json.loads((vomp_per_class_run / "provenance.json").read_text())
    for lib in ("topotorch", "torch", "numpy", "scipy", "scikit-learn", "lightning",
                "hydra-core"):
        assert prov["versions"][lib], lib
    assert prov["python"].count(".") == 2 and prov["host"]["cpu_count"] >= 1
    assert isinstance(prov["host"]["gpus"], list) and prov["host"]["cpu"]
    if (ROOT / ".git").exists():  # run from a checkout: the commit and whether it is dirty
        assert len(prov["git"]["commit"]) == 40 and isinstance(prov["git"]["dirty"], bool)
    counts = prov["classes"]
    assert sum(counts["train"].values()) == 108 and sum(counts["test"].values()) == 30
    assert prov["data"]["dataset"] == "toy"
    header = torch.load(vomp_per_class_run / "model.pt", weights_only=True)
    assert header["provenance"]["versions"] == prov["versions"]


def test_vomp_records_the_words_that_chose_its_backoff(vomp_per_class_run):
    """VOMP's beta is scored on the 12 validation words and on the 108 training words,
    each held out of one of five refits; metrics.json says so. Under the one-SE rule the
    choice is the best mean or a larger (simpler) beta, never a smaller one
    (tests/highlevel/test_word_backoff.py checks the rule itself)."""
    chosen = json.loads((vomp_per_class_run / "metrics.json").read_text())["chosen"]["highlevel"]
    assert chosen["word_concentration_folds"] == 5
    assert "training words, each held out of one of 5 refits" in \
        chosen["word_concentration_source"]
    scores = {float(b): v for b, v in chosen["word_concentration_scores"].items()}
    best = min(scores, key=scores.get)
    assert float(chosen["word_concentration"]) in scores
    assert float(chosen["word_concentration"]) >= best


def test_figures_are_written(tmp_path):
    cfg = compose_train(quick("vomp", "per_class", "evaluation.figures=true"))
    train(cfg, output_dir=tmp_path)
    for name in ("horizon_metrics.png", "snapshots.png", "class_probabilities.png"):
        assert (tmp_path / name).stat().st_size > 5_000, name


def test_same_config_twice_gives_identical_metrics(vomp_per_class_run, tmp_path):
    a, b = vomp_per_class_run, tmp_path / "b"
    train(compose_train(quick("vomp", "per_class")), output_dir=b)
    assert (a / "metrics.json").read_text().replace(str(a), "") == (
        b / "metrics.json"
    ).read_text().replace(str(b), "")


def test_evaluate_reproduces_train_metrics(tmp_path):
    run, ev = tmp_path / "run", tmp_path / "eval"
    train(compose_train(quick("ngram", "per_class")), output_dir=run)
    evaluate(compose_evaluate([f"run_dir={run}", "evaluation.step_fraction=0.25",
                               "evaluation.progress=false", "evaluation.figures=false"]),
             output_dir=ev)
    trained = json.loads((run / "metrics.json").read_text())
    again = json.loads((ev / "metrics.json").read_text())
    for method in ("ours", "naive"):
        for name, by_t in trained["methods"][method].items():
            for key, value in by_t.items():
                assert again["methods"][method][name][key] == pytest.approx(value, rel=1e-9)


def test_evaluate_on_another_dataset(vomp_per_class_run, tmp_path):
    run, ev = vomp_per_class_run, tmp_path / "eval"
    cfg = compose_evaluate([f"model_path={run / 'model.pt'}", "dataset=toy", "dataset.seed=7",
                            "dataset.n=60", "dataset.n_steps=20", "evaluation.progress=false",
                            "evaluation.figures=false", "evaluation.step_fraction=0.5"])
    evaluate(cfg, output_dir=ev)
    assert json.loads((ev / "metrics.json").read_text())["splits"]["test"] == 12


def test_nothing_is_chosen_on_test(tmp_path, monkeypatch):
    """Poison the test split: every choice (auto covariance, early stopping, the
    optimized metric, the validation figures) must stay exactly where it was."""
    from topotorch.data.trajectories import TrajectorySet
    from topotorch.pipeline import run

    overrides = quick("autoregressive", "per_class", "lowlevel.covariance=auto")
    clean = tmp_path / "clean"
    value = train(compose_train(overrides), output_dir=clean)
    original = run.build_data

    def poisoned(node):
        data = original(node)
        rng = np.random.default_rng(1)
        t = data.test
        data.test = TrajectorySet(t.trajectories[::-1] + rng.normal(0, 3.0, t.trajectories.shape),
                                  list(reversed(t.words)), t.scene, ids=list(reversed(t.ids)))
        return data

    monkeypatch.setattr(run, "build_data", poisoned)
    dirty = tmp_path / "dirty"
    assert train(compose_train(overrides), output_dir=dirty) == value
    a, b = (json.loads((d / "metrics.json").read_text()) for d in (clean, dirty))
    assert a["validation"] == b["validation"]
    assert a["methods"]["ours"]["ade"] != b["methods"]["ours"]["ade"]  # the poison did land
    ma, mb = (topotorch.load(d / "model.pt").model for d in (clean, dirty))
    assert ma.lowlevel.covariance_ == mb.lowlevel.covariance_
    assert ma.highlevel.n_epochs_ == mb.highlevel.n_epochs_


def test_cross_validation_tests_every_track_once(tmp_path):
    cfg = compose_train(quick("vomp", "per_class", "dataset.n=60", "evaluation.cv_folds=3"))
    train(cfg, output_dir=tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["cv_folds"] == 3 and metrics["splits"]["test"] == 60
    assert sum(f["test"] for f in metrics["folds"]) == 60
    assert all(n == 60 for n in metrics["n_scored"]["ours"].values())
    assert metrics["paired"]["naive"]["ade"]["50%"]["n"] == 60
    rows = (tmp_path / "metrics_by_horizon.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 * 4
    for i in range(3):  # every fold's model is kept
        bundle = topotorch.load(tmp_path / "folds" / str(i) / "model.pt")
        assert bundle.meta["fold"] == i


def test_future_protocol_at_absolute_horizons(tmp_path):
    paper, future = tmp_path / "paper", tmp_path / "future"
    common = ["evaluation.t_obs=[8,12]"]
    train(compose_train(quick("vomp", "per_class", *common)), output_dir=paper)
    train(compose_train(quick("vomp", "per_class", *common, "evaluation.protocol=future")),
          output_dir=future)
    p, f = (json.loads((d / "metrics.json").read_text()) for d in (paper, future))
    assert list(f["horizons"]) == ["t=8", "t=12"] and f["protocol"] == "future"
    # the future-only errors leave out the well-predicted observed steps: larger
    for label in ("t=8", "t=12"):
        assert f["methods"]["ours"]["ade"][label] > p["methods"]["ours"]["ade"][label]
        assert f["methods"]["ours"]["fde"][label] == p["methods"]["ours"]["fde"][label]
        assert f["methods"]["ours"]["amd"][label] == p["methods"]["ours"]["amd"][label]


@pytest.mark.parametrize(
    "override, error",
    [
        ("highlevel.epsilonn=0.1", ConfigKeyError),  # a key the component does not have
        ("highlevel.max_context=two", ValidationError),  # a wrong type
        ("seed=abc", ValidationError),
    ],
)
def test_wrong_override_fails_at_composition(override, error):
    with pytest.raises((error, ConfigCompositionException)):
        compose_train(["highlevel=vomp", override])


def test_unknown_group_option_fails_with_the_choices():
    expected = "(?s)highlevel/lstm.*Available options.*vomp"
    with pytest.raises(ConfigCompositionException, match=expected):
        compose_train(["highlevel=lstm"])


# ---- the command line ------------------------------------------------------------------
def _run(args, tmp_path, timeout=240):
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout)


def main_in_process(command: str, *args: str):
    """``<command> args...`` through the command's own entry point (its ``hydra.main``) in
    this process: what a fresh interpreter would run, without its seconds of imports.
    Hydra's global state and the logging it configures are put back afterwards."""
    import importlib
    import logging

    from hydra.core.global_hydra import GlobalHydra

    main = importlib.import_module(f"topotorch.cli.{command}").main
    root = logging.getLogger()
    level, handlers = root.level, root.handlers[:]
    hydra = GlobalHydra.instance()
    held = hydra.hydra if hydra.is_initialized() else None
    hydra.clear()
    argv, sys.argv = sys.argv, [f"{command}.py", *args]
    try:
        return main()
    finally:
        sys.argv = argv
        hydra.clear()
        if held is not None:
            hydra.initialize(held)
        for handler in root.handlers:
            if handler not in handlers:
                handler.close()
        root.handlers[:] = handlers
        root.setLevel(level)


SWEEP_TINY = [o for o in quick("vomp", "per_class") if not o.startswith(("highlevel=", "name="))]


# the basic launcher runs the jobs in the command's process: the command runs in this one;
# the plugin launchers start a process per worker or job, each importing the library anew
@pytest.mark.parametrize("launcher", ["basic", pytest.param("joblib", marks=pytest.mark.slow),
                                      pytest.param("submitit_local", marks=pytest.mark.slow)])
def test_multirun_writes_results(tmp_path, launcher):
    plugin = {"joblib": "hydra_plugins.hydra_joblib_launcher",
              "submitit_local": "hydra_plugins.hydra_submitit_launcher"}.get(launcher)
    if plugin is not None:
        pytest.importorskip(plugin)
    sweep = tmp_path / "sweep"
    args = ["-m", "highlevel=vomp,ngram", *SWEEP_TINY, f"hydra/launcher={launcher}",
            f"hydra.sweep.dir={sweep}"]
    if plugin is None:
        main_in_process("train", *args)
    else:
        proc = _run(["train.py", *args], tmp_path)
        assert proc.returncode == 0, proc.stderr[-3000:]
    runs = (sweep / "runs.csv").read_text().splitlines()
    assert len(runs) == 3, runs  # header + one row per run
    md = (sweep / "results.md").read_text()
    assert "highlevel=vomp" in md and "highlevel=ngram" in md
    assert (sweep / "results.png").stat().st_size > 5_000


def test_cli_error_is_one_line_and_nonzero(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("TOPOTORCH_DEBUG", raising=False)  # it would raise the error instead
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit) as done:
        main_in_process("evaluate", f"model_path={tmp_path / 'missing.pt'}",
                        f"hydra.run.dir={tmp_path / 'out'}")
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert "error: model file" in err and "Traceback" not in err


def test_own_recordings_as_csv_and_scene_run_end_to_end(tmp_path):
    """How a user (or an outside check) brings data: a CSV of time, id, x, y and a scene."""
    from topotorch.data.toy import make_toy_trajectories

    data = make_toy_trajectories(120, seed=9, n_steps=30)
    data.scene.to_yaml(tmp_path / "scene.yaml")
    lines = ["time,id,x,y"] + [
        f"{0.4 * k:.2f},walker{i},{x:.5f},{y:.5f}"
        for i, traj in enumerate(data.trajectories) for k, (x, y) in enumerate(traj)
    ]
    (tmp_path / "tracks.csv").write_text("\n".join(lines) + "\n")
    overrides = [o for o in quick("vomp", "per_class") if not o.startswith("dataset.")]
    cfg = compose_train([*overrides, "dataset=csv", f"dataset.path={tmp_path / 'tracks.csv'}",
                         f"dataset.scene={tmp_path / 'scene.yaml'}", "dataset.n_steps=20"])
    train(cfg, output_dir=tmp_path / "run")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert sum(metrics["splits"].values()) > 60
    assert metrics["n_classes"] == 3


def test_class_probability_figure_picks_a_track_that_crosses_a_ray():
    from topotorch.pipeline.report import class_figure_track

    class Model:
        candidates_ = [(), (1,), (1, 2)]

    data = compose_train(tiny("vomp", "per_class"))  # only for the toy settings below
    from topotorch.pipeline.build import build_data

    splits = build_data(data.dataset)
    test = splits.test
    i = class_figure_track(test, Model())
    assert len(test.words[i]) > 0 and test.words[i] in Model.candidates_
    assert all(len(w) == 0 for w in test.words[:i])


def test_fixed_rate_held_steps_are_never_scored(tmp_path):
    cfg = compose_train(quick("vomp", "per_class", "dataset.time_base=fixed_rate",
                              "evaluation.protocol=future"))
    train(cfg, output_dir=tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())
    scored = m["n_scored"]["ours"]
    # tracks that have ended leave no future to score: fewer at every later horizon
    assert scored["25%"] == 30 and scored["25%"] > scored["50%"] > scored["75%"]
    assert m["paired"]["naive"]["ade"]["75%"]["n"] == scored["75%"]
    for method in m["methods"].values():
        assert all(v is None or np.isfinite(v) for v in method["ade"].values())



def test_the_naive_baseline_beside_an_adapted_expert_is_its_shared_fit(tmp_path, monkeypatch):
    """The baseline is the adapted expert's own shared fit, taken over rather than fitted
    a second time, and it predicts exactly what fitting it again predicts."""
    from topotorch.pipeline.build import build_data
    from topotorch.predictor import NaivePredictor

    cfg = compose_train(quick("vomp", "gmm"))
    fits = []
    original = NaivePredictor.fit

    def counting(self, *args, **kwargs):
        fits.append(type(self.expert).__name__)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(NaivePredictor, "fit", counting)
    train(cfg, output_dir=tmp_path)
    assert fits == ["ConstantVelocity"]  # the naive GMM was not fitted again
    bundle = topotorch.load(tmp_path / "model.pt")
    naive, shared = bundle.baselines["naive"], bundle.model.lowlevel.shared_
    assert naive.expert is not shared  # a copy of it
    data = build_data(cfg.dataset)
    refit = original(NaivePredictor(bundle.model.lowlevel.shared_model(random_state=cfg.seed),
                                    validation_horizons=naive.validation_horizons),
                     data.train, data.val)
    y = data.test.trajectories[:12]
    for t in (2, 5, 10):
        a, b = naive.posterior(y, t), refit.posterior(y, t)
        np.testing.assert_array_equal(a.log_weights, b.log_weights)
        np.testing.assert_array_equal(a.means, b.means)
        np.testing.assert_array_equal(a.covs, b.covs)


@pytest.mark.parametrize("folds", [5, 0])
def test_adapted_relevances_record_the_folds_that_scored_them(tmp_path, folds):
    """The adapted expert's relevances are scored on the validation tracks and, unless
    ``relevance_folds=0``, on the training tracks held out of that many refits; the
    run's metrics.json records how many."""
    cfg = compose_train(quick("vomp", "gmm", "lowlevel.shared.covariance=full",
                              "lowlevel.shared.basis=none", f"lowlevel.relevance_folds={folds}"))
    train(cfg, output_dir=tmp_path)
    chosen = json.loads((tmp_path / "metrics.json").read_text())["chosen"]["lowlevel"]
    assert chosen["relevance_folds"] == folds
    assert chosen["relevance_source"] == "validation"
    assert str(float(chosen["relevance"])) in chosen["relevance_scores"]  # JSON keys are strings


def test_lowlevel_auto_keeps_the_expert_that_predicts_validation_best(tmp_path):
    """``lowlevel=auto`` fits both candidates and keeps one; metrics.json says which and
    the validation scores it was kept by, and the saved model is that expert."""
    pinned = [f"lowlevel.candidates.{c}.{k}={v}" for c in ("gmm.shared", "per_class")
              for k, v in (("covariance", "full"), ("basis", "none"))]
    cfg = compose_train(quick("vomp", "auto", *pinned))
    train(cfg, output_dir=tmp_path)
    chosen = json.loads((tmp_path / "metrics.json").read_text())["chosen"]["lowlevel"]
    scores = chosen["candidate_scores"]
    assert set(scores) == {"gmm", "per_class"} and all(np.isfinite(list(scores.values())))
    kept = type(topotorch.load(tmp_path / "model.pt").model.lowlevel).__name__
    assert kept == {"gmm": "AdaptedGMM", "per_class": "ClassGMM"}[chosen["candidate"]]
    # the one-SE rule keeps the GMM family unless the per-class GMM predicts better
    if chosen["candidate"] == "per_class":
        assert scores["per_class"] > scores["gmm"]
