"""The Optuna search: trials choose on validation, the best is written and tested once."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from topotorch.pipeline import register
from topotorch.pipeline.callbacks import best_experiment
from topotorch.resources import config_dir

ROOT = Path(__file__).resolve().parents[2]
SEARCHES = ("toy_optuna", "gc_optuna")


@pytest.mark.parametrize("name", SEARCHES)
def test_searches_optimise_a_validation_figure_and_leave_test_alone(name):
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[f"hparams_search={name}"], return_hydra_config=True)
    assert cfg.optimized_metric.startswith("validation.")
    assert cfg.evaluation.score_test is False
    sweeper = cfg.hydra.sweeper
    assert sweeper.direction == "minimize" and sweeper.sampler.seed == cfg.seed
    assert {"highlevel.epsilon", "lowlevel.n_components"} <= set(sweeper.params)
    assert "BestTrial" in cfg.hydra.callbacks.best_trial._target_


def test_the_best_experiment_pins_the_trial_and_scores_test():
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["lowlevel=per_class", "lowlevel.basis=bspline",
                                          "evaluation.protocol=future",
                                          "evaluation.score_test=false"],
                      return_hydra_config=True)
    OmegaConf.set_struct(cfg, False)
    cfg.hydra.runtime.choices = {"dataset": "toy", "highlevel": "vomp", "lowlevel": "per_class",
                                 "trainer": "default"}
    exp = best_experiment(cfg, {"lowlevel.n_components": 4, "highlevel.epsilon": 0.01})
    assert {"override /dataset": "toy"} in exp["defaults"]
    assert exp["lowlevel"]["n_components"] == 4 and exp["highlevel"]["epsilon"] == 0.01
    assert exp["lowlevel"]["basis"] == "bspline"  # what the trial fitted with
    assert exp["evaluation"] == {"protocol": "future", "score_test": True}
    assert exp["dataset"]["seed"] == "${seed}"  # interpolations stay
    assert "hydra" not in exp


def test_the_best_trial_is_written_and_reported(tmp_path):
    """The search's last step without the rerun (which the test below runs, in a process of
    its own): the experiment file, and the report of a rerun's metrics."""
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")
    from tests.pipeline.test_aggregate import run_metrics
    from topotorch.pipeline.callbacks import BestTrial, best_trial_report

    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["hparams_search=toy_optuna",
                                          f"hydra.sweep.dir={tmp_path}"],
                      return_hydra_config=True)
    OmegaConf.set_struct(cfg, False)
    cfg.hydra.runtime.choices = {"dataset": "toy", "highlevel": "vomp", "lowlevel": "per_class",
                                 "trainer": "default"}
    params = {"lowlevel.n_components": 2, "highlevel.epsilon": 0.01}
    (tmp_path / "optimization_results.yaml").write_text(
        yaml.safe_dump({"name": "optuna", "best_params": params, "best_value": 0.25}))
    BestTrial(rerun=False).on_multirun_end(cfg)
    experiment = (tmp_path / "experiment" / "best.yaml").read_text()
    assert experiment.startswith("# @package _global_")
    best = yaml.safe_load(experiment)
    assert best["lowlevel"]["n_components"] == 2 and best["highlevel"]["epsilon"] == 0.01
    assert best["evaluation"]["score_test"] is True
    assert not (tmp_path / "best").exists()  # no rerun asked for
    metrics = run_metrics(0.3, horizons={"25%": 5, "50%": 10, "75%": 15})
    report = best_trial_report(cfg, params, 0.25, metrics, tmp_path)
    assert "- validation (the search): 0.25" in report
    assert "test (scored once, in the rerun): 0.3" in report
    assert "test, paired with naive:" in report  # with its CI and a verdict


@pytest.mark.slow  # three processes (the search, two trials in it, the rerun)
@pytest.mark.ci_slow
def test_a_two_trial_search_writes_the_best_and_tests_it_once(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")
    sweep = tmp_path / "search"
    proc = subprocess.run(
        [sys.executable, "train.py", "-m", "hparams_search=toy_optuna", "dataset.n=200",
         "dataset.n_steps=20", "lowlevel.covariance=full", "evaluation.step_fraction=0.25",
         "evaluation.figures=false", "evaluation.n_resamples=200",
         "hydra.sweeper.n_trials=2", f"hydra.sweep.dir={sweep}",
         "hydra.sweep.subdir=${hydra.job.num}"],  # the overrides make too long a name
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    best = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    trials = [json.loads(p.read_text()) for p in sweep.glob("*/metrics.json")
              if p.parent.name != "best"]
    assert len(trials) == 2 and all(t["scored_on"] == "validation" for t in trials)
    # a trial's figures are its validation split's: the test split is not scored
    assert all(t["methods"] == t["validation"]["methods"] for t in trials)
    rerun = json.loads((sweep / "best" / "metrics.json").read_text())
    assert rerun["scored_on"] == "test"
    assert rerun["validation"]["methods"]["ours"]["ade"]["50%"] == pytest.approx(
        best["best_value"], rel=1e-9)
    experiment = (sweep / "experiment" / "best.yaml").read_text()
    assert experiment.startswith("# @package _global_")
    report = (sweep / "best_trial.md").read_text()
    assert "test (scored once, in the rerun)" in report
    assert "test, paired with naive:" in report  # with its CI and a verdict
