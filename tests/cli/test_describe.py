"""Your own recording on the first try: the CSV defaults, the describe report, the messages."""

from __future__ import annotations

import json
import logging
from collections import Counter

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from experiments.lab_recording import lab_scene_dict, write_lab_recording
from tests.pipeline.test_run import CONF
from topotorch.cli.describe import describe
from topotorch.data.csv import make_csv_dataset
from topotorch.data.filters import PAPER_FILTERS, filter_settings
from topotorch.errors import ConfigError, DataError
from topotorch.pipeline import register, train
from topotorch.topology import signatures
from topotorch.topology.scene import Scene


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lab")
    return folder, write_lab_recording(folder, n_tracks=50, seed=3)


def compose_describe(overrides):
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="test"):
        return compose("describe", overrides=overrides)


def test_the_scene_preset_scales_to_the_region_and_assumes_no_boundary_ends():
    scene = Scene.from_dict(lab_scene_dict())  # 12 x 9 m: a 15 m diagonal
    got = filter_settings(scene)
    assert got == {"boundary_eps": None, "min_displacement": 1.5, "min_path_length": 3.0,
                   "monotone": False}
    assert filter_settings(scene, "paper") == PAPER_FILTERS
    assert filter_settings(scene, "none")["min_path_length"] is None
    # a given threshold wins over the preset's
    assert filter_settings(scene, "paper", boundary_eps=None)["boundary_eps"] is None
    assert filter_settings(scene, min_displacement=4.0)["min_displacement"] == 4.0
    with pytest.raises(ConfigError, match="dataset.filters must be one of"):
        filter_settings(scene, "atc")
    with pytest.raises(ConfigError, match="dataset.min_path_length must be a distance"):
        filter_settings(scene, min_path_length="long")


def test_goal_to_goal_tracks_pass_the_defaults_and_the_paper_filters_say_why_not(lab, caplog):
    folder, _ = lab
    data = make_csv_dataset(folder / "tracks.csv", folder / "scene.yaml")
    assert data.info["n_read"] == 50 and len(data.pooled()) >= 48
    assert data.info["filters"]["preset"] == "scene"
    with caplog.at_level(logging.WARNING):
        few = make_csv_dataset(folder / "tracks.csv", folder / "scene.yaml", filters="paper")
    # the paper's 10 m minimum displacement is for a 51 m hall: it empties a 12 m lab,
    # and the warning names the override
    assert len(few.pooled()) < 10
    assert "min_displacement removed" in caplog.text
    assert "relax it with dataset.min_displacement=null" in caplog.text
    with pytest.raises(DataError) as err:
        make_csv_dataset(folder / "tracks.csv", folder / "scene.yaml", min_path_length=50.0)
    assert "min_path_length removed the most" in str(err.value)
    assert "relax it with dataset.min_path_length=null" in str(err.value)


def test_describe_reports_the_funnel_classes_rays_and_warnings(lab, tmp_path, capsys):
    folder, dataset = lab
    report = describe(compose_describe(dataset), output_dir=tmp_path)
    out = capsys.readouterr().out
    assert "filter funnel:" in out and "rays (tracks crossing" in out
    data = make_csv_dataset(folder / "tracks.csv", folder / "scene.yaml")
    pooled = data.pooled()
    assert report["n_read"] == 50 and report["n_tracks"] == len(pooled)
    assert [r["step"] for r in report["funnel"]][:2] == ["min_points", "crop"]
    assert report["funnel"][-1]["kept"] == report["n_tracks"]
    # the class table adds up, split by split, to what the split holds
    assert sum(r["total"] for r in report["classes"]) == report["n_tracks"]
    for part in ("train", "val", "test"):
        assert sum(r[part] for r in report["classes"]) == report["splits"][part]
    assert report["n_classes"] == len(Counter(pooled.words))
    # each ray's crossings are the tracks whose full word holds its letter
    full = signatures(pooled.trajectories, data.scene, reduce=False, on_collision="ignore")
    for ray in report["rays"]:
        k = ray["obstacle"]
        assert ray["tracks_crossing"] == sum(1 for w in full if k in w or -k in w)
    assert report["path_length_m"]["min"] > 3.0  # min_path_length's threshold
    assert report["duration_s"]["max"] > report["duration_s"]["min"] > 0
    ones = [r for r in report["classes"] if r["total"] == 1]
    assert any("classes of one track" in w for w in report["warnings"]) == bool(ones)
    for name in ("describe.txt", "describe.json", "describe.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert json.loads((tmp_path / "describe.json").read_text())["n_tracks"] == len(pooled)


def test_a_ray_through_another_obstacle_is_named():
    scene = lab_scene_dict()
    scene["obstacles"].append({"name": "post", "polygon": [[4.2, 7.0], [4.8, 7.0],
                                                           [4.8, 7.6], [4.2, 7.6]]})
    with pytest.warns(UserWarning, match="the ray of obstacle 1 passes through obstacle 4"):
        conflicts = Scene.from_dict(scene).ray_conflicts()
    assert conflicts == [(1, 4)]


def test_a_missing_csv_is_one_line_not_a_hydra_wrapper(tmp_path):
    from tests.pipeline.test_run import compose_train

    folder = tmp_path
    write_lab_recording(folder, 5, 0)
    cfg = compose_train(["name=test", "dataset=csv", f"dataset.path={folder / 'nope.csv'}",
                         f"dataset.scene={folder / 'scene.yaml'}"])
    with pytest.raises(DataError) as err:
        train(cfg, output_dir=tmp_path / "run")
    assert "nope.csv" in str(err.value) and "Error in call to target" not in str(err.value)


@pytest.mark.slow  # the defaults: both experts, everything chosen on validation
@pytest.mark.ci_slow
def test_a_lab_recording_trains_to_the_end_with_no_override(lab, tmp_path):
    from tests.pipeline.test_run import compose_train

    _, dataset = lab
    value = train(compose_train(["name=lab", *dataset]), output_dir=tmp_path / "run")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert np.isfinite(value)
    assert sum(metrics["splits"].values()) >= 48
    assert metrics["n_classes"] >= 4  # three boxes: several classes
    for method in ("ours", "naive"):
        assert all(np.isfinite(v) for v in metrics["methods"][method]["ade"].values())
