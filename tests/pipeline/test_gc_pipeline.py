"""The Grand Central experiment end to end through Hydra's compose API, on a few files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from omegaconf.errors import ConfigKeyError

from tests.pipeline.test_run import registered
from topotorch.data import load_scene
from topotorch.pipeline import evaluate, train
from topotorch.resources import config_dir
from topotorch.topology import Scene

ROOT = Path(__file__).resolve().parents[2]
CONF = config_dir()
GC_ROOT = Path(os.environ.get("TOPOTORCH_GC_ROOT", ROOT.parent / "shared" / "data" / "gc"))
needs_data = pytest.mark.skipif(
    not (GC_ROOT / "Annotation").is_dir(),
    reason=f"Grand Central data not found at {GC_ROOT} (set TOPOTORCH_GC_ROOT)",
)

# a few hundred files, 20 points per track, horizons at every quarter of T
SMALL = [
    f"dataset.root={GC_ROOT}",
    "dataset.limit=800",
    "dataset.n_steps=20",
    "dataset.split.n_train=250",
    "dataset.split.n_test=80",
    "evaluation.step_fraction=0.25",
    "evaluation.progress=false",
    "evaluation.figures=false",
    "name=test",
]


def compose_cfg(config: str, overrides: list[str]):
    registered()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="test_gc"):
        return compose(config, overrides=overrides)


def with_scene(name: str) -> str:
    return f"dataset.scene={CONF / 'scenes' / name}"


def test_gc_config_defaults_and_validation():
    cfg = compose_cfg("train", ["dataset=gc"])
    assert cfg.dataset._target_ == "topotorch.data.gc.make_gc_dataset"
    split = cfg.dataset.split
    assert (split.n_train, split.n_test, cfg.dataset.n_steps) == (5538, 1000, 100)
    assert load_scene(cfg.dataset.scene).n_obstacles == 1
    with pytest.raises((ConfigKeyError, ConfigCompositionException)):
        compose_cfg("train", ["dataset=gc", "dataset.n_tset=1000"])


def test_gc_root_falls_back_to_the_environment(monkeypatch):
    monkeypatch.setenv("TOPOTORCH_GC_ROOT", "/elsewhere/gc")
    assert compose_cfg("train", ["dataset=gc"]).dataset.root == "/elsewhere/gc"
    monkeypatch.delenv("TOPOTORCH_GC_ROOT")
    assert compose_cfg("train", ["dataset=gc"]).dataset.root == "../shared/data/gc"


def test_user_data_configs_require_their_paths():
    for dataset, key in [("atc", "paths"), ("csv", "path")]:
        cfg = compose_cfg("train", [f"dataset={dataset}"])
        assert cfg.dataset._target_.endswith(f"make_{dataset}_dataset")
        assert OmegaConf.is_missing(cfg.dataset, key)
    assert OmegaConf.is_missing(cfg.dataset, "scene")  # csv: the user's scene too


def test_gc_experiments_compose_with_existing_scenes():
    for experiment in ("gc_paper", "gc_best"):
        cfg = compose_cfg("train", [f"experiment={experiment}", "highlevel=ngram"])
        assert cfg.dataset._target_ == "topotorch.data.gc.make_gc_dataset"
        assert cfg.highlevel._target_.endswith("NGram")  # the high level stays swappable
        assert load_scene(cfg.dataset.scene).n_obstacles >= 1
        assert cfg.lowlevel.obs_noise == cfg.obs_noise == cfg.baseline.naive.obs_noise
    # the paper's recipe leaves the low level swappable too
    mdn = compose_cfg("train", ["experiment=gc_paper", "lowlevel=mdn"])
    assert mdn.lowlevel._target_.endswith("ConditionalMDN")


def test_gc_scene_variants_are_valid():
    paper = Scene.from_yaml(CONF / "scenes" / "gc.yaml")
    for path in sorted((CONF / "scenes").glob("gc_*.yaml")):
        s = Scene.from_yaml(path)
        # the booth is obstacle 1 everywhere; virtual obstacles carry the name prefix
        np.testing.assert_allclose(s.obstacles[0].polygon, paper.obstacles[0].polygon)
        assert all(o.name.startswith("virtual") for o in s.obstacles[1:]), path.name


@needs_data
def test_gc_trains_evaluates_and_reloads(tmp_path):
    # the per-class GMM (lowlevel=auto's other candidate): its budget is what is checked,
    # spent on validation; its covariance and basis are pinned (chosen on validation as
    # well by default, which tests/selection checks)
    cfg = compose_cfg("train", ["dataset=gc", with_scene("gc.yaml"), "lowlevel=per_class",
                                "lowlevel.covariance=full", "lowlevel.basis=none", *SMALL])
    value = train(cfg, output_dir=tmp_path / "run")
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["splits"] == {"train": 225, "val": 25, "test": 80}  # 10% of 250 validates
    # the budget is 3 per class, spent on validation; the naive GMM gets the same count
    n_ours = m["n_components"]["ours"]
    assert m["n_classes"] <= n_ours <= 3 * m["n_classes"]
    assert m["n_components"] == {"ours": n_ours, "naive": n_ours, "constant_velocity": 1}
    assert m["n_classes"] >= 3  # (), (1) and (-1) at least
    assert np.isfinite(value) and value == m["validation"]["methods"]["ours"]["ade"]["50%"]
    for method in ("ours", "naive"):
        ade = [m["methods"][method]["ade"][k] for k in ("25%", "50%", "75%")]
        assert all(np.isfinite(ade)) and ade[0] > ade[1] > ade[2] > 0  # more seen, less error
    # the saved model re-evaluates to the same numbers without the training config
    ecfg = compose_cfg("evaluate", [f"run_dir={tmp_path / 'run'}", "evaluation.figures=false",
                                    "evaluation.progress=false", "evaluation.step_fraction=0.25"])
    again = evaluate(ecfg, output_dir=tmp_path / "eval")
    assert again == pytest.approx(value, rel=1e-9)


@needs_data
def test_gc_virtual_obstacle_splits_classes_of_the_same_tracks():
    from topotorch.pipeline.build import build_data

    small = [*SMALL, "dataset.limit=400", "dataset.split.n_train=120", "dataset.split.n_test=40"]
    plain = compose_cfg("train", ["dataset=gc", with_scene("gc.yaml"), *small])
    virtual = compose_cfg("train", ["dataset=gc", with_scene("gc_virtual.yaml"), *small])
    a = build_data(plain.dataset)
    b = build_data(virtual.dataset)
    # the same tracks in the same split, labelled with one more obstacle
    assert a.train.ids == b.train.ids and a.test.ids == b.test.ids
    assert b.train.scene.n_obstacles == 2 and b.train.scene.obstacles[1].name == "virtual_west"
    assert len(b.train.class_counts()) > len(a.train.class_counts())
    # dropping letter 2 from the virtual words gives back the booth-only words
    from topotorch.topology.words import reduce

    assert [reduce(tuple(x for x in w if abs(x) == 1)) for w in b.train.words] == a.train.words
