import dataclasses
import logging
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from omegaconf.errors import ValidationError

from topotorch.data.csv import make_csv_dataset
from topotorch.data.from_tracks import build_dataset
from topotorch.data.gc import make_gc_dataset
from topotorch.data.splits import (
    PAPER_SPLIT,
    SplitSpec,
    carve_validation,
    config_fields,
    fold_splits,
    split_random,
    stratified_folds,
)
from topotorch.data.toy import make_toy_dataset, make_toy_trajectories
from topotorch.data.trajectories import DatasetSplits, Track, TrajectorySet
from topotorch.errors import ConfigError, DataError, SceneError
from topotorch.resources import config_dir
from topotorch.topology.scene import Obstacle, Scene

ROOT = Path(__file__).resolve().parents[2]


def box(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


@pytest.fixture
def scene():
    return Scene(boundary=box(0, 20, 0, 20), obstacles=[Obstacle(box(9, 11, 9, 11))])


def make_set(scene, counts, n_steps=5, valid=False, prefix="t"):
    """A set with ``counts[k]`` trajectories of class (k+1,) (the class () for k = 0)."""
    words = [() if k == 0 else (k,) for k, c in enumerate(counts) for _ in range(c)]
    n = len(words)
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 20, (n, n_steps, 2))
    mask = None
    if valid:
        lengths = 1 + np.arange(n) % n_steps
        mask = np.arange(n_steps)[None, :] < lengths[:, None]
    return TrajectorySet(X, words, scene, ids=[f"{prefix}{i:03d}" for i in range(n)],
                         durations=np.arange(n, dtype=float), valid=mask)


def id_set(data):
    return set(data.ids)


# ------------------------------------------------------------------ TrajectorySet


def test_valid_mask_defaults_to_all_true_and_is_checked(scene):
    data = make_set(scene, [4])
    assert data.valid is None
    assert data.valid_mask.shape == (4, 5) and data.valid_mask.dtype == bool
    assert data.valid_mask.all()
    with pytest.raises(DataError, match=r"valid must have shape \(N, T\)"):
        TrajectorySet(data.trajectories, data.words, scene, valid=np.ones((4, 4), bool))
    with pytest.raises(DataError, match="valid must be a bool mask"):
        TrajectorySet(data.trajectories, data.words, scene, valid=np.ones((4, 5)))
    with pytest.raises(DataError, match="durations must have shape"):
        TrajectorySet(data.trajectories, data.words, scene, durations=np.ones(3))


def test_subset_and_concat_carry_the_mask_and_durations(scene):
    data = make_set(scene, [6, 4], valid=True)
    sub = data.subset([7, 2])
    assert sub.ids == ["t007", "t002"]
    np.testing.assert_array_equal(sub.valid, data.valid[[7, 2]])
    np.testing.assert_array_equal(sub.durations, [7.0, 2.0])
    # one set with a mask, one without: the maskless one counts as all valid
    plain = make_set(scene, [3], prefix="p")
    both = TrajectorySet.concat([sub, plain])
    assert both.ids == ["t007", "t002", "p000", "p001", "p002"]
    np.testing.assert_array_equal(both.valid[:2], data.valid[[7, 2]])
    assert both.valid[2:].all()
    np.testing.assert_array_equal(both.durations, [7.0, 2.0, 0.0, 1.0, 2.0])
    np.testing.assert_array_equal(both.trajectories[2:], plain.trajectories)
    assert TrajectorySet.concat([plain, plain.subset([0])]).valid is None


def test_empty_sets_are_allowed(scene):
    data = make_set(scene, [3], valid=True)
    empty = data.subset([])
    assert len(empty) == 0 and empty.trajectories.shape == (0, 5, 2)
    assert empty.valid_mask.shape == (0, 5) and empty.class_counts() == {}
    assert len(TrajectorySet.concat([empty, data])) == 3
    assert len(TrajectorySet(np.zeros((0, 5, 2)), [], scene)) == 0


def test_concat_needs_one_scene_and_one_length(scene):
    other = Scene(boundary=box(0, 30, 0, 30), obstacles=[Obstacle(box(1, 2, 1, 2))])
    with pytest.raises(SceneError, match="share one scene"):
        TrajectorySet.concat([make_set(scene, [2]), make_set(other, [2])])
    with pytest.raises(DataError, match="same T"):
        TrajectorySet.concat([make_set(scene, [2]), make_set(scene, [2], n_steps=6)])
    with pytest.raises(DataError, match="at least one"):
        TrajectorySet.concat([])


def test_dataset_splits_by_keyword_sizes_and_pooled(scene):
    data = make_set(scene, [5, 5], valid=True)
    parts = {"train": data.subset([9, 0, 4]), "val": data.subset([3]),
             "test": data.subset([8, 1, 2, 5, 6, 7])}
    splits = DatasetSplits(**parts, info={"x": 1})
    assert splits.sizes == {"train": 3, "val": 1, "test": 6}
    pooled = splits.pooled()
    assert pooled.ids == sorted(data.ids)
    np.testing.assert_array_equal(pooled.trajectories, data.trajectories)
    np.testing.assert_array_equal(pooled.valid, data.valid)
    assert pooled.words == data.words
    with pytest.raises(TypeError):
        DatasetSplits(parts["train"], parts["val"], parts["test"])  # keyword only
    dup = DatasetSplits(train=parts["train"], val=parts["train"], test=parts["test"])
    with pytest.raises(DataError, match="more than one split"):
        dup.pooled()


# ------------------------------------------------------------------ validation carve-out


def test_carve_validation_disjoint_complete_and_seeded(scene):
    data = make_set(scene, [30, 20, 10])
    train, val = carve_validation(data, val_fraction=0.25, seed=1)
    assert len(val) == 15 and len(train) == 45
    assert not id_set(train) & id_set(val)
    assert id_set(train) | id_set(val) == id_set(data)
    assert train.ids == sorted(train.ids) and val.ids == sorted(val.ids)  # original order
    again = carve_validation(data, val_fraction=0.25, seed=1)[1]
    other = carve_validation(data, val_fraction=0.25, seed=2)[1]
    assert again.ids == val.ids and other.ids != val.ids
    assert len(carve_validation(data, val_fraction=0.25, n_val=7)[1]) == 7  # n_val wins


def test_empty_validation_warns(scene, caplog):
    data = make_set(scene, [10])
    with caplog.at_level(logging.WARNING, logger="topotorch.data.splits"):
        train, val = carve_validation(data, val_fraction=0.0)
    assert len(val) == 0 and train.ids == data.ids
    assert "fall back to internal holdouts" in caplog.text
    assert len(carve_validation(data, n_val=0)[1]) == 0


def test_stratified_validation_takes_the_share_per_class(scene):
    counts = [40, 25, 12, 3]
    data = make_set(scene, counts)
    train, val = carve_validation(data, val_fraction=0.2, seed=0, stratify=True)
    assert len(val) == round(0.2 * sum(counts))
    got = Counter(val.words)
    for k, c in enumerate(counts):
        w = () if k == 0 else (k,)
        assert np.floor(0.2 * c) <= got[w] <= np.ceil(0.2 * c)
        assert train.words.count(w) >= 1  # never a class's last training track
    assert not id_set(train) & id_set(val)
    # a request that would empty a class is refused
    with pytest.raises(ConfigError, match="n_val"):
        carve_validation(make_set(scene, [2, 1]), n_val=2, stratify=True)


@pytest.mark.parametrize("kwargs, key", [
    ({"val_fraction": 1.0}, "val_fraction"),
    ({"val_fraction": -0.1}, "val_fraction"),
    ({"val_fraction": "0.1"}, "val_fraction"),
    ({"n_val": -1}, "n_val"),
    ({"n_val": 2.5}, "n_val"),
    ({"n_val": 10}, "n_val"),  # all 10 tracks: nothing left to train on
])
def test_bad_validation_settings_name_the_key(scene, kwargs, key):
    with pytest.raises(ConfigError, match=key):
        carve_validation(make_set(scene, [10]), **kwargs)


# ------------------------------------------------------------------ factories


def test_toy_test_split_does_not_depend_on_validation():
    ref = make_toy_dataset(100, seed=2, n_steps=10)
    assert ref.sizes == {"train": 72, "val": 8, "test": 20}
    assert ref.info["n_val"] == 8 and sum(ref.info["val_classes"].values()) == 8
    pool = id_set(ref.train) | id_set(ref.val)
    for kw in ({"val_fraction": 0.0}, {"val_fraction": 0.3}, {"n_val": 5}):
        out = make_toy_dataset(100, seed=2, n_steps=10, split=SplitSpec(**kw))
        assert out.test.ids == ref.test.ids
        assert id_set(out.train) | id_set(out.val) == pool
        assert not id_set(out.train) & id_set(out.val)
    assert len(make_toy_dataset(100, seed=2, n_steps=10, split={"n_val": 5}).val) == 5
    assert make_toy_dataset(100, seed=3, n_steps=10).val.ids != ref.val.ids


def test_toy_fixed_rate_mask_marks_the_walked_steps():
    dt, T = 0.25, 30  # 7.25 s: shorter than most paths, longer than some
    data = make_toy_trajectories(60, seed=1, n_steps=T, time_base="fixed_rate", dt=dt)
    mask = data.valid_mask
    expected = np.minimum(T, np.floor(data.durations / dt + 1e-9).astype(int) + 1)
    np.testing.assert_array_equal(mask.sum(axis=1), expected)
    # a leading run of True, then the held exit point
    np.testing.assert_array_equal(mask, np.arange(T)[None, :] < expected[:, None])
    assert (expected < T).any() and (expected == T).any()
    for X, k in zip(data.trajectories, expected, strict=True):
        np.testing.assert_array_equal(X[k:], np.repeat(X[-1:], T - k, axis=0))
    splits = make_toy_dataset(60, seed=1, n_steps=T, time_base="fixed_rate", dt=dt)
    for part in (splits.train, splits.val, splits.test):
        idx = [data.ids.index(i) for i in part.ids]
        np.testing.assert_array_equal(part.valid, mask[idx])
    assert "valid_steps" not in splits.info
    assert make_toy_dataset(60, seed=1, n_steps=T).train.valid is None


def _tracks(n, seed=0):
    rng = np.random.default_rng(seed)
    tracks = []
    for k in range(n):
        y0, y1 = rng.uniform(12, 19, 2) if k % 3 == 0 else rng.uniform(1, 8, 2)
        tracks.append(Track(f"p{k:03d}", np.arange(20) * 0.5,
                            np.linspace([0.5, y0], [19.5, y1], 20), "test"))
    return tracks


def test_build_dataset_random_split_test_unchanged_by_validation(scene):
    tracks = _tracks(60)
    kw = dict(n_steps=10, seed=4)
    ref = build_dataset(tracks, scene, [], split=SplitSpec(n_test=12), **kw)
    assert ref.sizes == {"train": 43, "val": 5, "test": 12}
    no_val = build_dataset(tracks, scene, [], split=SplitSpec(n_test=12, val_fraction=0.0),
                           **kw)
    assert no_val.test.ids == ref.test.ids and len(no_val.val) == 0
    assert id_set(no_val.train) == id_set(ref.train) | id_set(ref.val)
    # the train/test split is the plain split_random one
    pool = DatasetSplits(train=no_val.train, val=no_val.val, test=no_val.test).pooled()
    assert split_random(pool, None, 12, seed=4)[1].ids == ref.test.ids


def test_build_dataset_per_class_split_has_a_per_class_validation_share(scene):
    tracks = _tracks(90)  # 30 of class (1,), 60 of ()
    out = build_dataset(tracks, scene, [], n_steps=10, split=SplitSpec(
        "per_class", per_class_caps=(None, None), min_class_train=5, val_fraction=0.25))
    train_plus_val = Counter(out.train.words) + Counter(out.val.words)
    assert train_plus_val == {(): 48, (1,): 24}
    assert Counter(out.val.words) == {(): 12, (1,): 6}
    assert out.info["val_classes"] == {"": 12, "1": 6}
    assert out.info["train_classes"] == {"": 36, "1": 18}


def test_factories_check_validation_settings_first(tmp_path):
    missing = tmp_path / "nowhere"
    with pytest.raises(ConfigError, match="val_fraction"):
        make_toy_dataset(20, split={"val_fraction": 1.5})
    with pytest.raises(ConfigError, match="n_val"):
        make_toy_dataset(20, split={"n_val": -2})
    with pytest.raises(ConfigError, match="n_val"):
        make_toy_dataset(20, split={"n_val": 16})  # 16 training paths: none left
    # before any file is read
    with pytest.raises(ConfigError, match="val_fraction"):
        make_gc_dataset(missing, split={"val_fraction": -0.5})
    with pytest.raises(ConfigError, match="n_val"):
        make_csv_dataset(missing / "x.csv", missing / "s.yaml", split={"n_val": 1.5})


@pytest.mark.parametrize("name", ["toy", "gc", "csv", "atc"])
def test_dataset_configs_name_the_validation_settings(name):
    from topotorch.pipeline.schema import components, schema_for

    cfg = yaml.safe_load((config_dir() / "dataset" / f"{name}.yaml").read_text())
    assert cfg["split"]["val_fraction"] == 0.1 and cfg["split"]["n_val"] is None
    split = schema_for(components()["dataset"][name], name).__dataclass_fields__["split"]
    fields = split.default_factory.__dataclass_fields__
    assert fields["val_fraction"].default == 0.1 and fields["n_val"].default is None


# ------------------------------------------------------------------ k-fold


def test_stratified_folds_test_every_track_once_balanced_and_stratified():
    counts = {(): 23, (1,): 17, (1, 2): 9, (-1,): 3, (2,): 2, (3,): 1}
    words = [w for w, c in counts.items() for _ in range(c)]
    rng = np.random.default_rng(0)
    words = [words[i] for i in rng.permutation(len(words))]
    k = 5
    folds = stratified_folds(words, k, seed=3)
    assert len(folds) == k
    everything = np.sort(np.concatenate(folds))
    np.testing.assert_array_equal(everything, np.arange(len(words)))  # each exactly once
    sizes = [len(f) for f in folds]
    assert max(sizes) - min(sizes) <= 1
    for w, c in counts.items():
        per_fold = [sum(words[i] == w for i in f) for f in folds]
        assert sum(per_fold) == c
        if c >= k:  # stratified: within one of the class's share
            assert all(np.floor(c / k) <= n <= np.ceil(c / k) for n in per_fold), (w, per_fold)
        else:  # too small: at most one per fold
            assert max(per_fold) <= 1
    same = stratified_folds(words, k, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip(folds, same, strict=True))
    other = stratified_folds(words, k, seed=4)
    assert not all(np.array_equal(a, b) for a, b in zip(folds, other, strict=True))


def test_small_classes_alone_still_fill_folds_evenly():
    words = [(i,) for i in range(1, 11)]  # ten classes of one
    folds = stratified_folds(words, 3, seed=0)
    assert sorted(len(f) for f in folds) == [3, 3, 4]


@pytest.mark.parametrize("n_folds", [1, 0, 11, 2.5])
def test_bad_n_folds_name_the_key(n_folds):
    with pytest.raises(ConfigError, match="n_folds"):
        stratified_folds([()] * 10, n_folds)


def test_fold_splits_disjoint_and_every_track_tested_once(scene):
    data = make_set(scene, [20, 12, 6], valid=True)
    folds = fold_splits(data, 4, val_fraction=0.2, seed=1)
    assert len(folds) == 4
    tested = []
    for i, f in enumerate(folds):
        parts = [id_set(f.train), id_set(f.val), id_set(f.test)]
        assert not (parts[0] & parts[1] or parts[0] & parts[2] or parts[1] & parts[2])
        assert parts[0] | parts[1] | parts[2] == id_set(data)
        assert f.info["fold"] == i and f.info["n_folds"] == 4
        assert f.info["sizes"] == f.sizes and f.sizes["val"] == round(0.2 * (38 - len(f.test)))
        for part in (f.train, f.val, f.test):  # the mask travels with each track
            idx = [data.ids.index(t) for t in part.ids]
            np.testing.assert_array_equal(part.valid, data.valid[idx])
        tested += f.test.ids
    assert sorted(tested) == sorted(data.ids)
    # each fold's validation draw is its own
    assert len({tuple(f.val.ids) for f in folds}) == 4
    again = fold_splits(data, 4, val_fraction=0.2, seed=1)
    assert [f.val.ids for f in again] == [f.val.ids for f in folds]
    # from DatasetSplits: the pooled tracks, whatever the original split
    splits = DatasetSplits(train=data.subset(range(30)), val=data.subset([]),
                           test=data.subset(range(30, 38)))
    from_splits = fold_splits(splits, 4, val_fraction=0.2, seed=1)
    assert [f.test.ids for f in from_splits] == [f.test.ids for f in folds]
    with pytest.raises(ConfigError, match="n_val"):
        fold_splits(data, 4, n_val=-1)
    assert all(len(f.val) == 3 for f in fold_splits(data, 4, n_val=3))


def test_test_seed_fixes_the_test_set_across_seeds_and_train_sizes(scene):
    data = make_set(scene, [30, 30, 40])
    tests, trains = set(), []
    for seed in (0, 1, 2):
        for n_train in (10, 40, 70):
            train, test = split_random(data, n_train, 30, seed=seed, test_seed=7)
            assert len(train) == n_train and len(test) == 30
            assert not id_set(train) & id_set(test)
            tests.add(tuple(test.ids))
            if n_train < 70:
                trains.append(id_set(train))
            else:  # the whole rest
                assert id_set(train) == set(data.ids) - id_set(test)
    assert len(tests) == 1  # one test set for every run of the curve
    assert len({frozenset(t) for t in trains}) == len(trains)  # training draws differ
    # without test_seed the test set moves with the seed, as before
    assert split_random(data, 40, 30, seed=0)[1].ids != split_random(data, 40, 30, seed=1)[1].ids
    info: dict = {}
    split_random(data, 40, 30, seed=0, info=info, test_seed=7)
    assert info["test_seed"] == 7
    with pytest.raises(ConfigError, match="test_seed"):
        split_random(data, 40, 30, seed=0, test_seed=1.5)


def test_build_dataset_test_seed_only_with_the_random_split(scene):
    tracks = _tracks(60)
    a = build_dataset(tracks, scene, [], n_steps=10, seed=0,
                      split=SplitSpec(n_train=20, n_test=12, test_seed=3))
    b = build_dataset(tracks, scene, [], n_steps=10, seed=5,
                      split=SplitSpec(n_train=40, n_test=12, test_seed=3))
    assert a.test.ids == b.test.ids and a.train.ids != b.train.ids
    with pytest.raises(ConfigError, match="test_seed"):
        build_dataset(tracks, scene, [], n_steps=10,
                      split=SplitSpec("per_class", min_class_train=5, test_seed=3))


# ------------------------------------------------------------------ SplitSpec

BAD_SPECS = [
    ({"method": "bogus"}, "dataset.split.method"),
    ({"n_train": 0}, "dataset.split.n_train"),
    ({"n_train": True}, "dataset.split.n_train"),
    ({"n_test": -1}, "dataset.split.n_test"),
    ({"n_test": 2.5}, "dataset.split.n_test"),
    ({"test_fraction": 0}, "dataset.split.test_fraction"),
    ({"test_fraction": 1.0}, "dataset.split.test_fraction"),
    ({"test_fraction": "0.2"}, "dataset.split.test_fraction"),
    ({"test_seed": -1}, "dataset.split.test_seed"),
    ({"test_seed": 1.5}, "dataset.split.test_seed"),
    ({"val_fraction": 1.0}, "dataset.split.val_fraction"),
    ({"val_fraction": float("nan")}, "dataset.split.val_fraction"),
    ({"n_val": -1}, "dataset.split.n_val"),
    ({"per_class_caps": (100,)}, "dataset.split.per_class_caps"),
    ({"per_class_caps": (0, 20)}, "dataset.split.per_class_caps"),
    ({"per_class_caps": "100,20"}, "dataset.split.per_class_caps"),
    ({"min_class_train": 0}, "dataset.split.min_class_train"),
    ({"min_class_train": None}, "dataset.split.min_class_train"),
    ({"train_fraction": 1.0}, "dataset.split.train_fraction"),
    ({"test_scene": 3}, "dataset.split.test_scene"),
    # fields that the method does not read, set anyway
    ({"method": "per_class", "test_seed": 0}, "dataset.split.test_seed"),
    ({"test_scene": "hotel"}, "dataset.split.test_scene"),
    ({"method": "time", "test_scene": "hotel"}, "dataset.split.test_scene"),
    ({"method": "scene"}, "dataset.split.test_scene"),
]


@pytest.mark.parametrize(("fields", "key"), BAD_SPECS,
                         ids=[",".join(f"{k}={v!r}" for k, v in f.items()) for f, _ in BAD_SPECS])
def test_a_bad_split_spec_is_a_config_error_naming_the_key(fields, key):
    with pytest.raises(ConfigError, match=re.escape(key)) as info:
        SplitSpec(**fields)
    assert "\n" not in str(info.value)


def test_a_split_spec_holds_plain_values_and_compares_by_them():
    spec = SplitSpec(per_class_caps=[50, None], test_seed=np.int64(3), val_fraction=0)
    assert spec.per_class_caps == (50, None) and type(spec.test_seed) is int
    assert spec == SplitSpec(per_class_caps=(50, None), test_seed=3, val_fraction=0.0)
    assert SplitSpec("scene", test_scene=["hotel", "zara1"]).test_scenes == ["hotel", "zara1"]
    assert SplitSpec("auto", test_scene=[]).test_scene is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.n_train = 3


def test_a_factory_takes_a_spec_a_method_name_or_a_mapping_of_fields():
    from topotorch.data.splits import as_split

    assert as_split(None, PAPER_SPLIT) is PAPER_SPLIT
    assert as_split("per_class", PAPER_SPLIT) == dataclasses.replace(PAPER_SPLIT,
                                                                     method="per_class")
    assert as_split({"n_val": 5}, PAPER_SPLIT) == SplitSpec(n_train=5538, n_test=1000, n_val=5)
    assert as_split(SplitSpec(), PAPER_SPLIT) == SplitSpec()  # a whole spec: taken as it is
    with pytest.raises(ConfigError, match=r"dataset\.split\.method must be one of \('random', "
                                          r"'per_class'\), got 'time'"):
        as_split("time", PAPER_SPLIT)
    with pytest.raises(ConfigError, match="dataset.split: 'n_tran' is not a field of SplitSpec"):
        as_split({"n_tran": 5}, PAPER_SPLIT)
    with pytest.raises(ConfigError, match=r"dataset\.split\.n_val=5: the auto/time/scene/fold "
                                          "splits do not read it"):
        as_split({"n_val": 5}, SplitSpec("auto"))
    with pytest.raises(ConfigError, match="split must be a SplitSpec"):
        as_split(0.2, PAPER_SPLIT)


def _original_order(splits: DatasetSplits, ids: list[str]) -> TrajectorySet:
    """The pooled tracks of ``splits`` (a split that uses every track) in the order of
    ``ids``: the factory's unsplit set."""
    pool = splits.pooled()
    at = {i: k for k, i in enumerate(pool.ids)}
    return pool.subset([at[i] for i in ids])


SPECS = [SplitSpec(n_test=20, test_seed=4), SplitSpec(n_train=40, n_test=15, n_val=6),
         SplitSpec(test_fraction=0.3, val_fraction=0.2),
         SplitSpec("per_class", per_class_caps=(30, None), min_class_train=5)]


@pytest.mark.parametrize("spec", SPECS, ids=["test_seed", "counts", "fractions", "per_class"])
def test_one_spec_gives_the_same_split_in_every_factory(tmp_path, scene, spec):
    """Each factory's split is ``spec.apply`` of its unsplit tracks: the same spec, the same
    split, whichever factory built the tracks. (The toy data's random split draws its test
    set by ``seed + 1`` where the spec has no ``test_seed``: the next test.)"""
    from topotorch.data.pillars import make_pillars_dataset, make_pillars_trajectories

    seed = 3
    built = {
        "toy": (make_toy_dataset(120, seed=seed, n_steps=10, split=spec),
                make_toy_trajectories(120, seed=seed, n_steps=10)),
        "pillars": (make_pillars_dataset(100, seed=seed, n_steps=10, split=spec),
                    make_pillars_trajectories(100, seed=seed, n_steps=10)),
    }
    every = SplitSpec(val_fraction=0.0)  # a split that keeps every track
    tracks = _tracks(90)
    built["build_dataset"] = (
        build_dataset(tracks, scene, [], n_steps=10, split=spec, seed=seed),
        _original_order(build_dataset(tracks, scene, [], n_steps=10, split=every),
                        [t.id for t in tracks]))
    rows = [(t, k, float(x), float(y)) for k, track in enumerate(tracks)
            for t, (x, y) in zip(track.times, track.points, strict=True)]
    (tmp_path / "tracks.csv").write_text("".join(f"{t},a{k:03d},{x},{y}\n"
                                                 for t, k, x, y in rows))
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump({
        "boundary": box(0, 20, 0, 20).tolist(),
        "obstacles": [{"polygon": box(9, 11, 9, 11).tolist()}]}))
    def csv(split):
        return make_csv_dataset(tmp_path / "tracks.csv", tmp_path / "scene.yaml", n_steps=10,
                                filters="none", crop=None, split=split, seed=seed)

    built["csv"] = (csv(spec), _original_order(csv(every), [f"a{k:03d}" for k in range(90)]))
    for name, (made, unsplit) in built.items():
        toy_draw = name == "toy" and spec.method == "random" and spec.test_seed is None
        again = (dataclasses.replace(spec, test_seed=seed + 1) if toy_draw else spec).apply(
            unsplit, seed)
        for part in ("train", "val", "test"):
            assert getattr(made, part).ids == getattr(again, part).ids, (name, part)
        assert made.info["split"] == spec.method and made.info["n_val"] == len(again.val)


def test_the_toy_data_draws_its_test_set_by_seed_plus_one_unless_told():
    spec = SplitSpec(n_test=20)
    ref = make_toy_dataset(100, seed=2, n_steps=10, split=spec)
    data = make_toy_trajectories(100, seed=2, n_steps=10)
    assert ref.test.ids == dataclasses.replace(spec, test_seed=3).apply(data, 2).test.ids
    assert ref.info["test_seed"] == 3
    told = make_toy_dataset(100, seed=2, n_steps=10, split={"n_test": 20, "test_seed": 7})
    assert told.test.ids == dataclasses.replace(spec, test_seed=7).apply(data, 2).test.ids


def test_time_parts_split_a_recording_in_time():
    from topotorch.data.splits import time_parts

    # a recording from frame 0 to 100: test from 80, validation from 70
    starts = np.array([0, 50, 65, 70, 75, 80, 90])
    ends = starts + 9
    assert time_parts(starts, ends, 0, 100, 0.1, 0.2).tolist() == [
        "train", "train", "", "val", "", "test", "test"]
    assert time_parts(starts, ends, 0, 100, 0.0, 0.2).tolist() == [
        "train", "train", "train", "train", "", "test", "test"]
    assert set(time_parts(starts, ends, 0, 100, 0.0, 0.0)) == {"train"}


def test_a_dataset_config_holds_its_split_as_one_node_of_spec_fields():
    from omegaconf import OmegaConf

    from topotorch.pipeline.schema import components, schema_for

    assert config_fields(SplitSpec("time")) == ("method", "test_fraction", "val_fraction",
                                                "test_scene")
    gc = OmegaConf.structured(schema_for(components()["dataset"]["gc"], "gc"))
    assert list(gc.split) == list(config_fields(PAPER_SPLIT))  # the split node, typed ...
    assert (gc.split.method, gc.split.n_train, gc.split.n_test) == ("random", 5538, 1000)
    assert "n_train" not in gc and "test_scene" not in gc.split  # ... and nothing flat
    with pytest.raises(ValidationError, match="n_train"):
        gc.split.n_train = "many"
    with pytest.raises(ValidationError, match="per_class"):  # the family's methods only
        gc.split.method = "time"
    eth = OmegaConf.structured(schema_for(components()["dataset"]["eth_ucy"], "eth"))
    assert OmegaConf.to_container(eth.split) == {"method": "auto", "test_fraction": 0.2,
                                                 "val_fraction": 0.1, "test_scene": None}


def test_split_overrides_compose_into_the_one_spec():
    from hydra import compose, initialize_config_dir

    from topotorch.pipeline import register
    from topotorch.pipeline.build import build_data

    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3",
                               job_name="splits"):
        cfg = compose("train", overrides=["dataset.n=120", "dataset.n_steps=10",
                                          "dataset.split.n_train=50", "dataset.split.n_test=20",
                                          "dataset.split.n_val=5", "seed=1"])
    data = build_data(cfg.dataset)
    assert data.sizes == {"train": 45, "val": 5, "test": 20}
    expect = make_toy_dataset(120, seed=1, n_steps=10,
                              split=SplitSpec(n_train=50, n_test=20, n_val=5))
    assert data.test.ids == expect.test.ids and data.train.ids == expect.train.ids


def test_a_recorded_split_from_a_model_file_is_rebuilt_or_refused():
    from topotorch.errors import ModelFileError
    from topotorch.pipeline.schema import recorded_dataset

    # the split node, as a model file records its dataset config
    node = {"_target_": "topotorch.data.gc.make_gc_dataset", "root": "gc", "seed": 2,
            "split": {"method": "random", "n_train": 250, "n_test": 80, "test_seed": 0}}
    factory, kwargs = recorded_dataset(node, "m.pt")
    assert factory is make_gc_dataset
    assert kwargs["split"] == SplitSpec(n_train=250, n_test=80, test_seed=0)
    assert (kwargs["root"], kwargs["seed"]) == ("gc", 2) and "n_train" not in kwargs
    # flat keys beside the others (``split``: the method), as older model files hold them
    flat = {"_target_": "topotorch.data.gc.make_gc_dataset", "root": "gc", "n_train": 250,
            "n_test": 80, "test_seed": 0, "split": "random", "seed": 2}
    assert recorded_dataset(flat, "m.pt") == (factory, kwargs)
    assert recorded_dataset({k: v for k, v in flat.items() if k != "split"}, "m.pt")[1] == kwargs
    with pytest.raises(ModelFileError, match=r"^m\.pt: meta\.config\.dataset: dataset\.split\."
                                             r"test_seed=0 fixes the random split"):
        recorded_dataset({**node, "split": {**node["split"], "method": "per_class"}}, "m.pt")
    with pytest.raises(ModelFileError, match=r"^m\.pt: meta\.config\.dataset: dataset\.split\."
                                             r"test_seed=0 fixes the random split"):
        recorded_dataset({**flat, "split": "per_class"}, "m.pt")
    with pytest.raises(ModelFileError, match=r"^m\.pt: meta\.config\.dataset: dataset\.split\."
                                             r"val_fraction must be in \[0, 1\)"):
        recorded_dataset({**flat, "val_fraction": 1.5}, "m.pt")
    with pytest.raises(ModelFileError, match=r"meta\.config\.dataset\.n_val is not a parameter"):
        recorded_dataset({**node, "n_val": 5}, "m.pt")  # a flat key beside the node
