import numpy as np
import pytest
from matplotlib.path import Path

from topotorch.cli.discover import main
from topotorch.data.toy import make_toy_dataset
from topotorch.topology import geometry as geo
from topotorch.topology.discover import (
    choose_ray_direction,
    discover_obstacles,
    discover_region,
    mask_outline,
    occupancy_grid,
    simplify_polygon,
)
from topotorch.topology.scene import Obstacle, Scene


def iou(a, b, res=0.01):
    lo, hi = np.minimum(a.min(0), b.min(0)), np.maximum(a.max(0), b.max(0))
    xs, ys = np.arange(lo[0], hi[0], res) + res / 2, np.arange(lo[1], hi[1], res) + res / 2
    g = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    A, B = Path(a).contains_points(g), Path(b).contains_points(g)
    return (A & B).sum() / (A | B).sum()


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(500, seed=0).train


@pytest.fixture(scope="module")
def toy_found(toy):
    return discover_obstacles(toy.trajectories, toy.scene.boundary, cell=0.25, min_area=0.5)


def test_toy_finds_both_obstacles(toy, toy_found):
    assert len(toy_found) == 2
    for obs in toy.scene.obstacles:
        best = max(toy_found, key=lambda p: iou(obs.polygon, p))
        # the found polygon covers the true obstacle
        pts = obs.polygon.mean(0) + 0.9 * (obs.polygon - obs.polygon.mean(0))
        assert Path(best).contains_points(pts).all()


def test_toy_bar_iou(toy, toy_found):
    bar = toy.scene.obstacles[0].polygon
    assert max(iou(bar, p) for p in toy_found) >= 0.7


@pytest.mark.xfail(strict=True, reason="shortest paths leave free wedges beside the block "
                   "that occupancy alone cannot tell from it (IoU about 0.66)")
def test_toy_block_iou(toy, toy_found):
    block = toy.scene.obstacles[1].polygon
    assert max(iou(block, p) for p in toy_found) >= 0.7


def test_region_of_toy_is_its_square(toy):
    region = discover_region(toy.trajectories, cell=0.25)
    assert iou(region, toy.scene.boundary) > 0.85
    assert geo.signed_area(region) > 0


def test_mask_outline_areas_and_pinch():
    m = np.zeros((6, 7), bool)
    m[1:4, 1:5] = True
    m[2, 2] = False  # a hole
    m[4, 5] = True  # touches (3, 4) only at a corner: kept apart
    loops = mask_outline(m)
    areas = sorted(geo.signed_area(lp) for lp in loops)
    assert areas == [-1.0, 1.0, 12.0]


def test_simplify_keeps_shape_and_simplicity():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    circle = np.c_[np.cos(t), np.sin(t)] * 5
    s = simplify_polygon(circle, 0.05)
    assert len(s) < 60 and geo.is_simple(s)
    assert abs(geo.signed_area(s) - geo.signed_area(circle)) / geo.signed_area(circle) < 0.02


def test_occupancy_counts_distinct_trajectories():
    a = np.array([[0.1, 0.1], [0.15, 0.1], [0.9, 0.1]])
    g = occupancy_grid([a, a + [0, 0.0]], cell=0.5, pad=0)
    assert g.counts.max() == 2  # two trajectories, each counted once per cell


def test_choose_ray_direction_avoids_other_obstacles():
    region = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    low = Obstacle(np.array([[4, 2], [6, 2], [6, 3], [4, 3]], float))
    high = Obstacle(np.array([[4, 6], [6, 6], [6, 7], [4, 7]], float))
    d = choose_ray_direction([low, high], region)
    assert not np.allclose(d, [0, 1])
    Scene(region, [low, high], ray_direction=d)  # no warning about crossing rays


def test_cli_on_toy(tmp_path):
    out = tmp_path / "toy.yaml"
    assert main(["toy", "--n-toy", "300", "--out", str(out), "--min-area", "0.5"]) == 0
    scene = Scene.from_yaml(out)
    assert scene.n_obstacles == 2
    assert out.read_text().startswith("# made by: python -m topotorch.cli.discover toy")
