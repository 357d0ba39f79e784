"""The pillars dataset: seeded walkers crossing the ATC hall past its five pillars."""

from __future__ import annotations

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from topotorch.data.pillars import NEAR, make_pillars_dataset, make_pillars_trajectories
from topotorch.data.splits import SplitSpec
from topotorch.data.trajectories import DatasetSplits
from topotorch.errors import ConfigError
from topotorch.pipeline import register
from topotorch.pipeline.build import build_data
from topotorch.resources import config_dir
from topotorch.topology.words import format_word

CONF = config_dir()


@pytest.fixture(scope="module")
def default_200():
    return make_pillars_dataset(n=200, seed=0)


def _realised_sides(data) -> list[list[int]]:
    """Per track, the side (+1 left, -1 right of the entry-to-exit direction) on which it
    actually passed each pillar near its straight route, in the order met."""
    refs = data.scene.reference_points
    out = []
    for traj in data.trajectories:
        a, b = traj[0], traj[-1]
        u = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-u[1], u[0]])
        along, across = (refs - a) @ u, (refs - a) @ normal
        near = np.flatnonzero((np.abs(across) < NEAR) & (along > 0) & (along < (b - a) @ u))
        sides = []
        for i in near[np.argsort(along[near])]:
            closest = traj[np.argmin(np.linalg.norm(traj - refs[i], axis=1))]
            sides.append(int(np.sign((closest - refs[i]) @ normal)))
        out.append(sides)
    return out


def _near_pillars(data) -> list[list[int]]:
    """Per track, the obstacle numbers of the pillars near its straight route, in order."""
    refs = data.scene.reference_points
    out = []
    for traj in data.trajectories:
        a, b = traj[0], traj[-1]
        u = (b - a) / np.linalg.norm(b - a)
        along, across = (refs - a) @ u, (refs - a) @ np.array([-u[1], u[0]])
        near = np.flatnonzero((np.abs(across) < NEAR) & (along > 0) & (along < (b - a) @ u))
        out.append((near[np.argsort(along[near])] + 1).tolist())
    return out


def _letters_agree(data) -> float:
    """Share of consecutive near pillars whose letters are both in the word or both not."""
    agree = []
    for word, near in zip(data.words, _near_pillars(data), strict=True):
        letters = {abs(x) for x in word}
        pairs = zip(near[:-1], near[1:], strict=True)
        agree += [(i in letters) == (j in letters) for i, j in pairs]
    assert len(agree) > 50
    return float(np.mean(agree))


def _keep_share(sides: list[list[int]]) -> tuple[float, int]:
    pairs = [(s[k], s[k + 1]) for s in sides for k in range(len(s) - 1)]
    return float(np.mean([x == y for x, y in pairs])), len(pairs)


def test_same_seed_same_data_other_seed_other_data(default_200):
    again = make_pillars_dataset(n=200, seed=0)
    for part in ("train", "val", "test"):
        a, b = getattr(default_200, part), getattr(again, part)
        np.testing.assert_array_equal(a.trajectories, b.trajectories)
        assert a.words == b.words and a.ids == b.ids
    other = make_pillars_dataset(n=200, seed=1)
    assert not np.allclose(other.train.trajectories[:10], default_200.train.trajectories[:10])
    assert other.info["classes"] != default_200.info["classes"]


def test_shapes_paths_stay_free_and_inside(default_200):
    data = default_200.pooled()
    assert data.trajectories.shape == (200, 100, 2)
    assert np.isfinite(data.trajectories).all()
    assert not data.scene.in_obstacle(data.trajectories).any()
    assert data.scene.in_region(data.trajectories[:, 1:-1]).all()
    # entry and exit on the region's edge, on different sides, far apart
    lo, hi = data.scene.boundary.min(0), data.scene.boundary.max(0)

    def side(p):
        return int(np.argmin([p[0] - lo[0], hi[0] - p[0], p[1] - lo[1], hi[1] - p[1]]))

    for traj in data.trajectories:
        for p in (traj[0], traj[-1]):
            assert min(p[0] - lo[0], hi[0] - p[0], p[1] - lo[1], hi[1] - p[1]) < 0.1
        assert side(traj[0]) != side(traj[-1])
        assert np.linalg.norm(traj[-1] - traj[0]) >= 10.0
    # walking speeds around 1.3 m/s
    length = np.linalg.norm(np.diff(data.trajectories, axis=1), axis=2).sum(1)
    speed = length / data.durations
    assert 1.1 < np.median(speed) < 1.5 and speed.min() > 0.5


def test_time_resampling_follows_a_varying_speed(default_200):
    # uniform in time under a varying speed: the step lengths along a track vary, smoothly
    steps = np.linalg.norm(np.diff(default_200.train.trajectories, axis=1), axis=2)
    rel = steps / steps.mean(1, keepdims=True)
    assert rel.std(1).mean() > 0.02
    assert np.abs(np.diff(rel, axis=1)).mean() < rel.std(1).mean()


def test_several_classes_with_long_words(default_200):
    classes = default_200.info["classes"]
    counts = default_200.pooled().class_counts()
    assert sum(counts.values()) == 200 and len(counts) >= 8
    long_words = [w for w, c in counts.items() if len(w) >= 2 and c >= 3]
    assert len(long_words) >= 4
    assert classes == {format_word(w): c for w, c in counts.items()}
    # every obstacle's letter appears
    letters = {abs(x) for w in counts for x in w}
    assert letters == {1, 2, 3, 4, 5}


def test_persistence_changes_the_sides_and_the_words():
    high = make_pillars_trajectories(400, seed=3, n_steps=60, persistence=0.95)
    low = make_pillars_trajectories(400, seed=3, n_steps=60, persistence=0.05)
    keep_high, n_high = _keep_share(_realised_sides(high))
    keep_low, n_low = _keep_share(_realised_sides(low))
    assert n_high > 50 and n_low > 50
    assert keep_high > 0.85 and keep_low < 0.15
    # and in the words: walking with the rays' direction on the left (or right) all the
    # way, a track crosses a pillar's ray exactly when it passes that pillar on the north
    # side, so two consecutive pillars on its route give both letters or neither when the
    # side is kept, and one of the two when it changes
    assert _letters_agree(high) > 0.85 and _letters_agree(low) < 0.15


def test_info_records_settings_and_redraws(default_200):
    info = default_200.info
    assert info["dataset"] == "pillars" and info["seed"] == 0 and info["persistence"] == 0.8
    assert set(info["redraws"]) == {"noise", "route"}
    assert all(isinstance(v, int) and v >= 0 for v in info["redraws"].values())
    assert sum(info["classes"].values()) == 200
    kept, changed = info["side_kept"], info["side_changed"]
    assert 0.65 < kept / (kept + changed) < 0.92
    # no lateral noise: nothing to redraw; a noisy walker collides often and is redrawn,
    # and still no path enters a pillar
    calm = make_pillars_dataset(n=100, seed=0, lateral_noise=0.0, n_steps=30)
    noisy = make_pillars_dataset(n=100, seed=0, lateral_noise=1.0, n_steps=30)
    assert calm.info["redraws"] == {"noise": 0, "route": 0}
    assert noisy.info["redraws"]["noise"] > 10
    assert not noisy.scene.in_obstacle(noisy.pooled().trajectories).any()


def test_splits_disjoint_and_sized(default_200):
    d = default_200
    assert (len(d.train), len(d.val), len(d.test)) == (144, 16, 40)
    ids = [set(getattr(d, p).ids) for p in ("train", "val", "test")]
    assert not (ids[0] & ids[1]) and not (ids[0] & ids[2]) and not (ids[1] & ids[2])
    assert set().union(*ids) == {f"pillars-0-{i}" for i in range(200)}
    other = make_pillars_dataset(n=200, seed=0, n_steps=20,
                                 split=SplitSpec(test_fraction=0.3, n_val=25))
    assert (len(other.train), len(other.val), len(other.test)) == (115, 25, 60)
    assert other.info["n_val"] == 25


def test_n_30_works():
    d = make_pillars_dataset(n=30, seed=5, n_steps=40)
    assert isinstance(d, DatasetSplits)
    assert (len(d.train), len(d.val), len(d.test)) == (22, 2, 6)
    assert d.train.trajectories.shape[1:] == (40, 2)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("n", 9),
        ("n", 2.5),
        ("persistence", 1.5),
        ("persistence", -0.1),
        ("clearance", 0.0),
        ("lateral_noise", -1.0),
        ("n_steps", 1),
        ("test_fraction", 1.0),
        ("test_fraction", 0.0),
        ("val_fraction", 1.0),
        ("n_val", -2),
        ("time_base", "fixed_rate"),
    ],
)
def test_bad_settings_name_the_key(key, value):
    split = key in ("test_fraction", "val_fraction", "n_val")
    with pytest.raises(ConfigError, match=key):
        make_pillars_dataset(**({"n": 30, "split": {key: value}} if split else
                                {"n": 30, key: value}))


def test_hydra_compose_builds_it():
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="test"):
        cfg = compose("train", overrides=["dataset=pillars", "dataset.n=40",
                                          "dataset.n_steps=20", "seed=7"])
    assert cfg.dataset.persistence == 0.8 and cfg.dataset.seed == 7
    data = build_data(cfg.dataset)
    assert isinstance(data, DatasetSplits)
    assert len(data.train) + len(data.val) + len(data.test) == 40
    assert data.info["seed"] == 7 and data.train.trajectories.shape[1] == 20


def test_learning_curve_settings_share_the_hall_and_the_test_set():
    kw = dict(n=120, n_steps=20, data_seed=3)
    a = make_pillars_dataset(seed=0, split=SplitSpec(n_train=30, n_test=40, test_seed=0), **kw)
    b = make_pillars_dataset(seed=1, split=SplitSpec(n_train=60, n_test=40, test_seed=0), **kw)
    assert a.test.ids == b.test.ids
    np.testing.assert_array_equal(a.test.trajectories, b.test.trajectories)
    assert len(a.train) + len(a.val) == 30 and len(b.train) + len(b.val) == 60
    assert set(a.train.ids) != set(b.train.ids)
    assert a.info["data_seed"] == 3 and a.info["test_seed"] == 0
    with pytest.raises(ConfigError, match="data_seed"):
        make_pillars_dataset(n=30, data_seed="x")
