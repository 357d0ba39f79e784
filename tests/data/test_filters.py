import logging

import numpy as np
import pytest

from topotorch.data.filters import (
    AvoidObstacles,
    BoundaryToBoundary,
    CropToRegion,
    FilterChain,
    MaxGap,
    MinDisplacement,
    MinPathLength,
    MinPoints,
    MonotoneProgress,
    apply_filters,
    default_steps,
)
from topotorch.data.from_tracks import build_dataset, drop_empty
from topotorch.data.resampling import resample_fixed_rate, resample_normalized, resample_tracks
from topotorch.data.splits import SplitSpec, split_per_class, split_random
from topotorch.data.trajectories import Track, TrajectorySet
from topotorch.errors import DataError
from topotorch.topology.scene import Obstacle, Scene


def box(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


@pytest.fixture
def scene():
    # a 20 x 20 m room with one pillar in the middle, rays up
    return Scene(boundary=box(0, 20, 0, 20), obstacles=[Obstacle(box(9, 11, 9, 11))])


def track(points, times=None, id="t"):
    points = np.asarray(points, dtype=float)
    times = np.arange(len(points), dtype=float) if times is None else np.asarray(times, float)
    return Track(id, times, points, source="test")


def line(a, b, n=11, id="t"):
    return track(np.linspace(a, b, n), id=id)


def test_min_points_and_logging(caplog):
    tracks = [track([[1, 1]], id="a"), line([1, 1], [5, 5], id="b")]
    step = MinPoints(2)
    with caplog.at_level(logging.INFO, logger="topotorch.data.filters"):
        kept = step(tracks)
    assert [t.id for t in kept] == ["b"]
    assert step.last_ == {"step": "min_points", "removed": 1, "kept": 1,
                          "reason": "fewer than 2 points"}
    assert "min_points: removed 1 of 2 (fewer than 2 points)" in caplog.text


def test_crop_longest_run_and_drop(scene):
    pts = [[-1, 5], [1, 5], [2, 5], [3, 5], [21, 5], [4, 6], [5, 6]]
    t = track(pts, id="a")
    kept = CropToRegion(scene)([t])
    assert len(kept) == 1
    np.testing.assert_array_equal(kept[0].points, np.array(pts[1:4], float))
    np.testing.assert_array_equal(kept[0].times, [1, 2, 3])
    assert CropToRegion(scene, mode="drop")([t]) == []
    outside = track([[-5, -5], [-6, -6]], id="b")
    assert CropToRegion(scene)([outside]) == []
    with pytest.raises(ValueError, match="crop mode"):
        CropToRegion(scene, mode="cut")


def test_boundary_to_boundary(scene):
    edge_to_edge = line([0.5, 5], [19.5, 5], id="a")
    starts_inside = line([5, 5], [19.5, 5], id="b")
    kept = BoundaryToBoundary(scene, eps=1.0)([edge_to_edge, starts_inside])
    assert [t.id for t in kept] == ["a"]
    assert len(BoundaryToBoundary(scene, eps=5.0)([starts_inside])) == 1


def test_displacement_path_length_and_gap():
    there_and_back = track([[1, 1], [15, 1], [2, 1]], id="loop")
    straight = line([1, 1], [15, 1], id="line")
    assert [t.id for t in MinDisplacement(10)([there_and_back, straight])] == ["line"]
    assert len(MinPathLength(20)([there_and_back, straight])) == 1
    assert len(MinPathLength(10)([there_and_back, straight])) == 2
    gappy = track([[1, 1], [2, 1], [3, 1]], times=[0, 1, 20], id="gap")
    assert MaxGap(8.0)([gappy]) == []
    assert len(MaxGap(30.0)([gappy])) == 1


def test_monotone_progress():
    back = track([[1, 1], [5, 1], [4.5, 1], [10, 1]], id="back")
    ok = line([1, 1], [10, 1], id="ok")
    assert [t.id for t in MonotoneProgress()([back, ok])] == ["ok"]
    assert len(MonotoneProgress(tolerance=1.0)([back, ok])) == 2


def test_avoid_obstacles(scene):
    through = line([0.5, 10], [19.5, 10], id="through")
    around = line([0.5, 5], [19.5, 5], id="around")
    assert [t.id for t in AvoidObstacles(scene)([through, around])] == ["around"]


def test_pipeline_records_every_step(scene):
    tracks = [
        line([0.5, 5], [19.5, 5], id="good"),
        line([5, 5], [19.5, 5], id="inner"),
        line([0.5, 5], [0.5, 9], id="short"),
        track([[3, 3]], id="single"),
    ]
    info = {}
    kept = apply_filters(tracks, default_steps(scene, boundary_eps=1.0), info)
    assert [t.id for t in kept] == ["good"]
    removed = {r["step"]: r["removed"] for r in info["steps"]}
    assert removed == {"min_points": 1, "crop": 0, "boundary_to_boundary": 1,
                       "min_displacement": 1, "min_path_length": 0}
    assert sum(removed.values()) + len(kept) == len(tracks)
    pipe = FilterChain(default_steps(scene, boundary_eps=1.0))
    pipe(tracks)
    assert [r["kept"] for r in pipe.records_][-1] == 1


def test_resample_normalized_time_and_index():
    # slow first half, fast second half: uniform in time differs from uniform in index
    t = track([[0, 0], [1, 0], [11, 0]], times=[0, 10, 11])
    by_time = resample_normalized(t, 12)
    np.testing.assert_allclose(by_time[0], [0, 0])
    np.testing.assert_allclose(by_time[-1], [11, 0])
    np.testing.assert_allclose(by_time[:11, 0], np.arange(11) / 10.0 * 1.0)
    by_index = resample_normalized(t, 3, by="index")
    np.testing.assert_allclose(by_index, [[0, 0], [1, 0], [11, 0]])
    with pytest.raises(DataError, match="at least 2 points"):
        resample_normalized(track([[0, 0]]), 5)


def test_resample_fixed_rate_holds_last_point():
    t = track([[0, 0], [2, 0], [4, 0]], times=[10, 11, 12])
    pts, valid = resample_fixed_rate(t, 6, dt=0.5)
    np.testing.assert_allclose(pts[:, 0], [0, 1, 2, 3, 4, 4])
    np.testing.assert_array_equal(valid, [True] * 5 + [False])
    X, V = resample_tracks([t, t], 6, time_base="fixed_rate", dt=0.5)
    assert X.shape == (2, 6, 2) and V.sum() == 10
    with pytest.raises(ValueError, match="time_base"):
        resample_tracks([t], 6, time_base="seconds")


def _set(words, scene):
    X = np.zeros((len(words), 3, 2))
    X[:, :, 0] = np.arange(len(words))[:, None]
    return TrajectorySet(X, list(words), scene, ids=[f"i{k}" for k in range(len(words))])


def test_split_random_sizes_disjoint_and_seeded(scene):
    data = _set([()] * 50 + [(1,)] * 30, scene)
    tr, te = split_random(data, 60, 15, seed=3)
    assert len(tr) == 60 and len(te) == 15
    assert not set(tr.ids) & set(te.ids)
    tr2, te2 = split_random(data, 60, 15, seed=3)
    assert tr2.ids == tr.ids and te2.ids == te.ids
    tr3, _ = split_random(data, 60, 15, seed=4)
    assert tr3.ids != tr.ids
    tr4, te4 = split_random(data, None, None, seed=0, test_fraction=0.25)
    assert len(te4) == 20 and len(tr4) == 60
    with pytest.raises(DataError, match="asked for 70 train \\+ 20 test"):
        split_random(data, 70, 20)


def test_split_per_class_caps_and_min_train(scene):
    data = _set([()] * 300 + [(1,)] * 130 + [(-1,)] * 40, scene)
    info = {}
    tr, te = split_per_class(data, 0.8, 100, 20, min_train=100, seed=0, info=info)
    assert tr.class_counts() == {(): 100, (1,): 100}
    assert te.class_counts() == {(): 20, (1,): 20}
    assert not set(tr.ids) & set(te.ids)
    assert info["dropped_classes"] == ["-1"]
    rec = {r["step"]: r["removed"] for r in info["steps"]}
    assert rec["split_per_class_min_train"] == 40
    assert rec["split_per_class_caps"] == (300 - 120) + (130 - 120)


def test_drop_empty_counts(scene):
    info = {}
    out = drop_empty(_set([(), (1,), (), (-1, 1)], scene), info)
    assert out.words == [(1,), (-1, 1)]
    assert info["steps"][0]["removed"] == 2


def test_build_dataset_labels_and_info(scene):
    rng = np.random.default_rng(0)
    tracks = []
    for k in range(40):
        y0, y1 = rng.uniform(12, 19, 2) if k % 2 else rng.uniform(1, 8, 2)
        pts = np.linspace([0.5, y0], [19.5, y1], 30)
        tracks.append(Track(f"p{k}", np.arange(30) * 0.5, pts, "test"))
    out = build_dataset(tracks, scene, default_steps(scene, boundary_eps=1.0), n_steps=20,
                        split=SplitSpec(n_train=30, n_test=10), seed=0)
    assert out.train.trajectories.shape == (27, 20, 2)  # 3 of the 30 carved out for val
    assert out.sizes == {"train": 27, "val": 3, "test": 10} and out.info["n_val"] == 3
    # left-to-right above the pillar crosses its upward ray: (1,); below: ()
    assert out.info["classes"] == {"": 20, "1": 20}
    for ts in (out.train, out.val, out.test):
        for w, x in zip(ts.words, ts.trajectories, strict=True):
            assert w == ((1,) if x[:, 1].mean() > 10 else ())
    assert out.info["n_read"] == 40
    assert out.info["steps"][-1]["step"] == "split_random"
    fixed = build_dataset(tracks, scene, [], n_steps=40, time_base="fixed_rate", dt=0.5,
                          split=SplitSpec(n_train=30, n_test=10))
    for part in (fixed.train, fixed.val, fixed.test):
        # 30 observations 0.5 s apart span 14.5 s: grid points 0..29 of 40 are observed
        assert (part.valid_mask.sum(axis=1) == 30).all()
        assert not part.valid_mask[:, 30:].any()
    assert out.val.valid is None and out.train.valid_mask.all()
    assert "valid_steps" not in fixed.info
