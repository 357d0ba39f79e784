"""The leave-one-scene-out table that aggregate writes for a sweep over test scenes."""

from __future__ import annotations

import math

import pytest

from topotorch.pipeline.aggregate import Run
from topotorch.pipeline.scene_table import (
    PUBLISHED,
    is_scene_sweep,
    render_scene_table,
    scene_rows,
    write_scene_table,
)


def fold(scene: str, ade: float, n: int) -> Run:
    label = "t=8"
    methods = {m: {"coverage_50": {label: 0.4}, "coverage_90": {label: 0.85}}
               for m in ("ours", "naive", "constant_velocity")}
    means = {m: {k: {label: ade * (1 + i) + j} for j, k in enumerate(
        ("ade", "fde", "nll", "min_ade_n", "min_fde_n", "energy_score"))}
        for i, m in enumerate(("ours", "naive", "constant_velocity"))}
    metrics = {"horizons": {label: 8}, "n_steps": 20, "methods": methods,
               "means": {"methods": means}, "n_scored": {"ours": {label: n}},
               "best_of_n": {"n": 20, "minimum": "per agent"}}
    return Run(name=scene, combination=f"dataset.split.test_scene={scene}", seed="0",
               metrics=metrics, overrides=[f"dataset.split.test_scene={scene}"])


def test_a_sweep_over_test_scenes_is_recognised_and_nothing_else():
    assert is_scene_sweep([fold("hotel", 0.3, 10), fold("eth", 0.5, 5)])
    assert not is_scene_sweep([fold("hotel", 0.3, 10)])
    other = fold("hotel", 0.3, 10)
    other.overrides = ["seed=1"]
    assert not is_scene_sweep([fold("eth", 0.5, 5), other])


def test_each_scene_and_the_average_over_scenes(tmp_path):
    runs = [fold("hotel", 0.3, 10), fold("eth", 0.5, 5)]
    rows = scene_rows(runs)
    ours = next(r for r in rows if r["method"] == "ours")
    assert ours["eth/ade"] == 0.5 and ours["hotel/ade"] == 0.3
    assert ours["average/ade"] == pytest.approx(0.4)  # over scenes, not windows
    assert ours["average/coverage_90"] == pytest.approx(0.85)
    assert [r["method"] for r in rows] == ["ours", "naive GMM", "constant velocity"]
    text = render_scene_table(runs, rows)
    assert text.index("eth ADE / FDE") < text.index("hotel ADE / FDE")  # the field's order
    assert "| ours | 0.500 / 1.500 | 0.300 / 1.300 | 0.400 / 1.400 |" in text
    assert all(method in text for method, *_ in PUBLISHED)
    write_scene_table(tmp_path, runs)
    assert (tmp_path / "eth_ucy.md").read_text() == text
    assert "average/min_fde_n" in (tmp_path / "eth_ucy.csv").read_text().splitlines()[0]


def test_the_published_averages_are_their_scenes_means():
    for _, per_scene, (ade, fde), _ in PUBLISHED:
        if per_scene:
            assert math.isclose(sum(v[0] for v in per_scene.values()) / 5, ade, abs_tol=0.005)
            assert math.isclose(sum(v[1] for v in per_scene.values()) / 5, fde, abs_tol=0.005)
