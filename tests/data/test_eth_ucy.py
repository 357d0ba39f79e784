"""ETH / UCY: both file layouts, Social-GAN's window rules counted by hand, the splits,
the Linear and constant-velocity baselines on exact lines, and the 8 + 12 protocol run."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import yaml

import topotorch
from tests.pipeline.test_run import compose_train
from topotorch.data.eth_ucy import (
    cut_windows,
    make_eth_ucy_dataset,
    read_frames,
    read_obsmat,
    scene_name,
)
from topotorch.data.report import constant_velocity_errors
from topotorch.data.splits import SplitSpec
from topotorch.errors import ConfigError, DataError
from topotorch.lowlevel.constant_velocity import ConstantVelocity
from topotorch.lowlevel.linear import LinearExtrapolation
from topotorch.pipeline import train

# The hand-counted file: pedestrian -> (first, last) annotation index k (frame k * step),
# and the indices missing in between. Windows are 20 frames.
#   1: k 0..24  (25 frames)        full windows start at k = 0..5           (6)
#   2: k 3..22  (20 frames)        k = 3                                    (1)
#   3: k 10..40 (31 frames)        k = 10..21                               (12)
#   4: k 10..29, no k = 15         a window from k must hold 15 or end past 29 (0)
#   5: k 16..35 (20 frames)        k = 16                                   (1)
#   6: k 50..55 (6 frames)         too short                                (0)
# Without the rule: 6 + 1 + 12 + 1 = 20 pedestrian-windows, starting at k = 0..5 and
# 10..21: 18 windows. With at least 2 pedestrians: k = 3 (1 and 2) and k = 16 (3 and 5),
# 2 windows of 2 pedestrians each, 4 pedestrian-windows. With 3: none.
HAND = {1: (0, 24, ()), 2: (3, 22, ()), 3: (10, 40, ()), 4: (10, 29, (15,)),
        5: (16, 35, ()), 6: (50, 55, ())}


def hand_rows(step: int, first: int = 0):
    """(frame, ped, x, y) rows of :data:`HAND`: each walks at 1.25 m/s along its own line."""
    rows = []
    for ped, (a, b, missing) in HAND.items():
        for k in range(a, b + 1):
            if k not in missing:
                rows.append((first + k * step, ped, 0.5 * k - 3.0, 0.7 * ped + 0.1 * k))
    return sorted(rows)


def write_xy(path, rows):
    """The 4-column layout as the common copies write it: tab-separated floats."""
    path.write_text("".join(f"{f:.1f}\t{p:.1f}\t{x:.4f}\t{y:.4f}\n" for f, p, x, y in rows))
    return path


def write_obsmat(path, rows):
    """BIWI's obsmat layout: frame, ped, pos_x, pos_z, pos_y, v_x, v_z, v_y in exponent
    form; z (the 4th field) is the height, here a constant 9 m that must not be read."""
    text = "".join("   ".join(f"{v:.7e}" for v in (f, p, x, 9.0, y, 1.0, 0.0, 0.0)) + "\n"
                   for f, p, x, y in rows)
    path.write_text(text)
    return path


def crowd_rows(n_peds=80, n_frames=400, step=10, seed=0, first=0):
    """Walkers at constant velocity, entering at seeded frames and staying 25-60 frames:
    enough overlap that most windows hold several pedestrians."""
    rng = np.random.default_rng(seed)
    rows = []
    for ped in range(1, n_peds + 1):
        k0 = int(rng.integers(0, n_frames - 25))
        n = int(min(rng.integers(25, 60), n_frames - k0))
        # to the written precision (4 decimals), so that the lines are exact in the file
        start = np.round(rng.uniform(-5, 5, 2), 4)
        v = np.round(rng.uniform(-0.6, 0.6, 2), 4)  # metres per annotation (0.4 s)
        for k in range(n):
            x, y = start + k * v
            rows.append((first + (k0 + k) * step, ped, x, y))
    return sorted(rows)


def test_both_layouts_read_the_ground_plane_and_the_ids(tmp_path):
    rows = hand_rows(6, first=780)
    obs = read_frames(write_obsmat(tmp_path / "obsmat.txt", rows))
    xy = read_frames(write_xy(tmp_path / "hand.txt", hand_rows(10)))
    assert (obs.layout, xy.layout) == ("obsmat", "xy")
    assert [t.id for t in obs.tracks] == ["1", "2", "3", "4", "5", "6"]  # floats as ids
    assert [t.id for t in xy.tracks] == ["1", "2", "3", "4", "5", "6"]
    for a, b in zip(obs.tracks, xy.tracks, strict=True):
        np.testing.assert_allclose(a.points, b.points, atol=1e-6)  # pos_x, pos_y; not pos_z
    assert obs.n_rows == xy.n_rows == len(rows)
    # times in seconds: 6 frames a step at 2.5 annotations a second
    tracks = read_obsmat(tmp_path / "obsmat.txt")
    np.testing.assert_allclose(np.diff(tracks[0].times), 0.4)
    assert scene_name(tmp_path / "seq_hotel" / "obsmat.txt") == "seq_hotel"
    assert scene_name(tmp_path / "biwi_hotel.txt") == "biwi_hotel"


def test_window_counts_follow_the_rules_as_counted_by_hand(tmp_path):
    for layout, step, path in (("xy", 10, write_xy(tmp_path / "a.txt", hand_rows(10))),
                               ("obsmat", 6, write_obsmat(tmp_path / "obsmat.txt",
                                                          hand_rows(6, first=780)))):
        frames = read_frames(path)
        win = cut_windows(frames, 20)  # frame step auto: 6 or 10 (pedestrian 4's gap is 2)
        assert win.frame_step == step and frames.layout == layout
        assert win.counts(1) == {"windows": 18, "pedestrian_windows": 20}
        assert win.counts(2) == {"windows": 2, "pedestrian_windows": 4}
        assert win.counts(3) == {"windows": 0, "pedestrian_windows": 0}
        first = 0 if layout == "xy" else 780
        starts = {int(round((s - first) / step)) for s in win.starts[win.sizes >= 2]}
        assert starts == {3, 16}
        by_ped = {p: int(np.sum(np.array(win.peds) == p)) for p in map(str, HAND)}
        assert by_ped == {"1": 6, "2": 1, "3": 12, "4": 0, "5": 1, "6": 0}
        # each window is the pedestrian's own 20 consecutive annotations
        i = win.peds.index("2")
        np.testing.assert_allclose(win.points[i, :, 0], 0.5 * np.arange(3, 23) - 3.0)
    # a frame step twice the file's: every other annotation, windows of 20 of them
    wide = cut_windows(read_frames(tmp_path / "a.txt"), 20, frame_step=20)
    assert wide.counts(1)["pedestrian_windows"] == 0  # nobody has 39 frames


def reference_windows(rows, length=20, min_peds=2):
    """Social-GAN's loop, written out plainly: the file's distinct frames in order, a
    window at each index, a pedestrian kept if it has a row in every one of the window's
    frames, a window kept if at least ``min_peds`` are. Returns the (ped, first frame)
    pairs kept and the number of windows."""
    frames = sorted({r[0] for r in rows})
    at = {}
    for f, p, _, _ in rows:
        at.setdefault(f, set()).add(p)
    kept, n_windows = set(), 0
    for i in range(len(frames) - length + 1):
        span = frames[i : i + length]
        full = set.intersection(*(at[f] for f in span))
        if len(full) >= min_peds:
            n_windows += 1
            kept |= {(str(p), span[0]) for p in full}
    return kept, n_windows


def test_the_windows_are_the_reference_loaders_on_a_gap_free_file(tmp_path):
    rows = crowd_rows(n_peds=60, n_frames=300, seed=3)
    rng = np.random.default_rng(0)
    per_frame: dict = {}
    for r in rows:
        per_frame[r[0]] = per_frame.get(r[0], 0) + 1
    keep = []
    for r in rows:  # drop 3% of the rows, never a frame's last one (no gap in the grid)
        if per_frame[r[0]] > 1 and rng.random() < 0.03:
            per_frame[r[0]] -= 1
            continue
        keep.append(r)
    win = cut_windows(read_frames(write_xy(tmp_path / "holes.txt", keep)), 20)
    for min_peds in (1, 2, 3):
        pairs, n_windows = reference_windows(keep, 20, min_peds)
        rule = win.sizes >= min_peds
        assert win.counts(min_peds) == {"windows": n_windows, "pedestrian_windows": len(pairs)}
        assert {(p, float(s)) for p, s, k in zip(win.peds, win.starts, rule, strict=True)
                if k} == pairs


def test_the_dataset_keeps_the_reference_rule_and_reports_both_counts(tmp_path):
    hand = write_xy(tmp_path / "hand.txt", hand_rows(10))
    crowd = write_xy(tmp_path / "crowd.txt", crowd_rows())
    data = make_eth_ucy_dataset([crowd, hand], split=SplitSpec("scene", test_scene="hand"))
    entry = data.info["files"][1]
    assert entry["name"] == "hand" and entry["role"] == "test" and entry["frame_step"] == 10
    assert entry["windows"] == {"every": {"windows": 18, "pedestrian_windows": 20},
                                "min_peds": {"windows": 2, "pedestrian_windows": 4}}
    assert sorted(data.test.ids) == ["hand/1@30", "hand/2@30", "hand/3@160", "hand/5@160"]
    crowd_entry = data.info["files"][0]["windows"]
    assert data.info["windows"] == {
        "every": 20 + crowd_entry["every"]["pedestrian_windows"],
        "min_peds": 4 + crowd_entry["min_peds"]["pedestrian_windows"]}
    assert data.info["steps"][0]["step"] == "min_peds"
    assert data.info["steps"][0]["removed"] == data.info["windows"]["every"] - \
        data.info["windows"]["min_peds"]
    every = make_eth_ucy_dataset([crowd, hand], split={"test_scene": "hand"}, min_peds=1)
    assert len(every.test) == 20
    with pytest.raises(DataError, match="the test split holds no window"):
        make_eth_ucy_dataset([crowd, hand], split={"test_scene": "hand"}, min_peds=3)
    with pytest.raises(DataError, match="no window of 20 frames holds 3 pedestrian"):
        make_eth_ucy_dataset(hand, min_peds=3)


def test_the_time_split_never_straddles_a_boundary(tmp_path):
    path = write_xy(tmp_path / "crowd.txt", crowd_rows())
    data = make_eth_ucy_dataset(path)  # frames 0..3990: test from 3192, val from 2793
    first, last = data.info["files"][0]["frames"]
    span = last - first
    val_start, test_start = first + 0.7 * span, first + 0.8 * span

    def frames(part):
        starts = np.array([float(i.split("@")[1]) for i in part.ids])
        return starts, starts + 19 * 10

    s, e = frames(data.train)
    assert (e < val_start).all()
    s, e = frames(data.val)
    assert (s >= val_start).all() and (e < test_start).all()
    s, e = frames(data.test)
    assert (s >= test_start).all()
    straddle = data.info["steps"][1]
    assert straddle["step"] == "split_time" and straddle["removed"] > 0
    assert sum(data.sizes.values()) + straddle["removed"] == data.info["windows"]["min_peds"]
    # groups are pedestrians, shared by their windows; ids name scene, pedestrian, frame
    assert data.test.groups == [i.split("@")[0] for i in data.test.ids]
    assert data.test.ids[0].startswith("crowd/")
    assert data.info["time_base"] == "fixed_rate" and data.info["dt"] == pytest.approx(0.4)
    assert data.train.n_steps == 20 and data.train.valid is None


def test_leave_one_scene_out_tests_the_named_scene_and_trains_on_the_others(tmp_path):
    paths = []
    for k, name in enumerate(("eth", "hotel", "zara1")):
        (tmp_path / name).mkdir()
        paths.append(write_xy(tmp_path / name / f"biwi_{name}.txt",
                              crowd_rows(n_peds=50, n_frames=250, seed=k)))
    data = make_eth_ucy_dataset(paths, split={"test_scene": "hotel"})
    assert data.info["split"] == "scene" and data.info["test_scene"] == ["biwi_hotel"]
    assert {i.split("/")[0] for i in data.test.ids} == {"biwi_hotel"}
    assert {i.split("/")[0] for i in data.train.ids} == {"biwi_eth", "biwi_zara1"}
    assert {i.split("/")[0] for i in data.val.ids} <= {"biwi_eth", "biwi_zara1"}
    hotel = next(f for f in data.info["files"] if f["name"] == "biwi_hotel")
    assert len(data.test) == hotel["windows"]["min_peds"]["pedestrian_windows"]
    assert data.scene.n_obstacles == 0 and set(data.pooled().words) == {()}
    with pytest.raises(ConfigError, match="matches none of the scenes.*biwi_eth"):
        make_eth_ucy_dataset(paths, split={"test_scene": "univ"})
    with pytest.raises(ConfigError, match="dataset.split.method=time does not"):
        make_eth_ucy_dataset(paths, split={"method": "time", "test_scene": "hotel"})
    with pytest.raises(ConfigError, match="name it with dataset.split.test_scene"):
        make_eth_ucy_dataset(paths, split="scene")


def test_bad_input_is_one_line_naming_file_and_line(tmp_path):
    good = write_xy(tmp_path / "a.txt", hand_rows(10))
    lines = good.read_text().splitlines()
    bad = tmp_path / "b.txt"
    bad.write_text("\n".join([*lines[:4], "10.0\t3.0\t1.0", *lines[4:]]) + "\n")
    with pytest.raises(DataError, match=r"b.txt:5: 3 fields, expected 4 of the xy layout"):
        read_frames(bad)
    five = tmp_path / "c.txt"
    five.write_text("1 2 3 4 5\n")
    with pytest.raises(DataError, match=r"c.txt:1: 5 fields; expected 8 \(BIWI obsmat"):
        read_frames(five)
    word = tmp_path / "d.txt"
    word.write_text("\n".join([*lines[:2], "20.0\t1.0\tnear\t2.0"]) + "\n")
    with pytest.raises(DataError, match=r"d.txt:3: expected a number, got 'near'"):
        read_frames(word)
    with pytest.raises(DataError, match="obsmat.txt:1: 4 fields, expected 8"):
        read_frames(write_xy(tmp_path / "obsmat.txt", hand_rows(10)), layout="obsmat")


def test_constant_velocity_and_linear_are_exact_on_lines_and_differ_as_computed(tmp_path):
    path = write_xy(tmp_path / "crowd.txt", crowd_rows())
    data = make_eth_ucy_dataset(path)
    X = data.test.trajectories
    for expert in (ConstantVelocity(), LinearExtrapolation()):
        expert.fit(data.train.trajectories)
        future = expert.posterior(X, 8).means[:, 0, 8:]
        np.testing.assert_allclose(future, X[:, 8:], atol=1e-9)  # constant-velocity walkers
    assert data.info["constant_velocity"]["ade_mean"] == 0.0
    # a walker that speeds up at the last observed step: x = 0..6, then 8
    y = np.zeros((1, 20, 2))
    y[0, :8, 0] = [0, 1, 2, 3, 4, 5, 6, 8]
    y[0, 8:, 0] = 8 + 2 * np.arange(1, 13)  # the truth keeps the new speed
    cv = ConstantVelocity().fit(X).posterior(y, 8).means[0, 0, 8:, 0]
    np.testing.assert_allclose(cv, 8 + 2 * np.arange(1, 13))  # x_8 + h (x_8 - x_7)
    line = LinearExtrapolation().fit(X).posterior(y, 8).means[0, 0, 8:, 0]
    np.testing.assert_allclose(line, np.polyval(np.polyfit(np.arange(8), y[0, :8, 0], 1),
                                                np.arange(8, 20)))
    ade, fde = constant_velocity_errors(y, 8)
    assert ade[0] == pytest.approx(0.0) and fde[0] == pytest.approx(0.0)
    # the line through the last two points is constant velocity, scale_ included
    two = LinearExtrapolation(n_fit=2).fit(data.train.trajectories)
    cv_fit = ConstantVelocity().fit(data.train.trajectories)
    rng = np.random.default_rng(1)
    noisy = X + rng.normal(0, 0.05, X.shape)
    np.testing.assert_allclose(two.posterior(noisy, 8).means, cv_fit.posterior(noisy, 8).means)
    assert two.scale_ == pytest.approx(cv_fit.scale_)


def test_eth_ucy_8_12_scores_every_method_on_the_same_windows_without_obstacles(
        tmp_path, caplog):
    path = write_xy(tmp_path / "crowd.txt", crowd_rows(n_peds=60, n_frames=300))
    cfg = compose_train(["name=eth", "experiment=eth_ucy_8_12", f"dataset.path={path}",
                         "highlevel=prior", "lowlevel=per_class", "lowlevel.basis=none",
                         "lowlevel.covariance=diag", "lowlevel.allocation=fixed",
                         "lowlevel.n_components=2", "lowlevel.pooling=none",
                         "evaluation.n_samples=5", "evaluation.n_resamples=50",
                         "evaluation.figures=false", "evaluation.progress=false"])
    assert cfg.evaluation.protocol == "future" and list(cfg.evaluation.t_obs) == [8]
    with caplog.at_level(logging.INFO, logger="topotorch"):
        train(cfg, output_dir=tmp_path / "run")
    assert "no obstacles" in caplog.text and "topology is inert" in caplog.text
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["n_classes"] == 1 and metrics["protocol"] == "future"
    assert metrics["baselines"] == ["naive", "constant_velocity", "linear"]
    n = metrics["n_scored"]["ours"]["t=8"]
    assert all(metrics["n_scored"][m]["t=8"] == n for m in metrics["n_scored"])
    means = metrics["means"]["methods"]
    assert means["constant_velocity"]["ade"]["t=8"] == pytest.approx(0.0, abs=1e-9)
    assert means["linear"]["fde"]["t=8"] == pytest.approx(0.0, abs=1e-9)
    assert "min_ade_n" in means["ours"] and metrics["best_of_n"] == {"n": 5,
                                                                     "minimum": "per agent"}
    assert metrics["bootstrap"]["resamples"] == "groups"
    assert metrics["bootstrap"]["n_groups"] < metrics["bootstrap"]["n_tracks"] == n
    paired = metrics["means"]["paired"]["constant_velocity"]["ade"]["t=8"]
    assert paired["baseline_mean"] == pytest.approx(0.0, abs=1e-9) and paired["n"] == n
    assert "mean ADE t=8 vs constant velocity" in caplog.text
    assert "mean minADE_5 (per agent) t=8" in caplog.text
    bundle = topotorch.load(tmp_path / "run" / "model.pt")
    assert set(bundle.baselines) == {"naive", "constant_velocity", "linear"}
    assert (bundle.time_base, bundle.dt) == ("fixed_rate", pytest.approx(0.4))


def kiosk_windows(tmp_path, path):
    """The windows of ``path`` labelled in a 20 x 10 m scene with one 1 m kiosk at the
    origin (its ray up, +y), split in time."""
    scene = {"name": "kiosk", "boundary": [[-10, -5], [10, -5], [10, 5], [-10, 5]],
             "obstacles": [{"name": "kiosk", "polygon": [[-0.5, -0.5], [0.5, -0.5],
                                                          [0.5, 0.5], [-0.5, 0.5]]}]}
    (tmp_path / "kiosk.yaml").write_text(yaml.safe_dump(scene))
    return make_eth_ucy_dataset(path, tmp_path / "kiosk.yaml", min_peds=3,
                                split=SplitSpec("time", test_fraction=0.4, val_fraction=0.0))


def test_a_scene_yaml_labels_the_windows_by_its_obstacles(tmp_path):
    rows = [(10 * k, p, -3.0 + 0.2 * k, y) for p, y in ((1, -1.0), (2, 1.5), (3, -1.2))
            for k in range(60)]
    path = write_xy(tmp_path / "kiosk.txt", sorted(rows))
    data = kiosk_windows(tmp_path, path)
    assert data.scene.name == "kiosk" and data.scene.n_obstacles == 1
    # the ray points up (+y) from the kiosk: the walker above it crosses it, left to right
    words = dict(zip(data.train.ids, data.train.words, strict=True))
    assert words["kiosk/2@0"] == (1,) and words["kiosk/1@0"] == ()


def test_each_file_counts_its_classes_and_the_windows_through_an_obstacle(tmp_path):
    # walkers 1 and 2 pass below and above the kiosk; walker 3 walks through it
    rows = [(10 * k, p, -3.0 + 0.2 * k, y) for p, y in ((1, -1.0), (2, 1.5), (3, 0.0))
            for k in range(60)]
    path = write_xy(tmp_path / "kiosk.txt", sorted(rows))
    data = kiosk_windows(tmp_path, path)
    ids = data.pooled().ids
    start = {i: int(i.split("@")[1]) // 10 for i in ids}  # a window's first k
    # the ray points up from the kiosk's centre (0, 0): walker 2, and walker 3 through the
    # kiosk, cross it (x = 0, at k = 15) in their windows starting at k <= 14
    crossing = sum(1 for i in ids if i.split("@")[0] in ("kiosk/2", "kiosk/3")
                   and start[i] <= 14)
    (entry,) = data.info["files"]
    assert crossing > 0 and entry["classes"] == {"": len(ids) - crossing, "1": crossing}
    # walker 3 is inside the kiosk at k = 13..17: in every window starting at k <= 17
    through = sorted(i for i in ids if i.startswith("kiosk/3@") and start[i] <= 17)
    assert through and data.info["n_collisions"] == len(through)
    assert sorted(data.info["collisions"]) == through


def test_describe_reports_the_windows_per_rule_and_constant_velocity(tmp_path, capsys):
    from tests.cli.test_describe import compose_describe
    from topotorch.cli.describe import describe

    hand = write_xy(tmp_path / "hand.txt", hand_rows(10))
    crowd = write_xy(tmp_path / "crowd.txt", crowd_rows())
    report = describe(compose_describe(["dataset=eth_ucy", f"dataset.path=[{crowd},{hand}]",
                                "dataset.split.test_scene=hand"]), output_dir=tmp_path)
    out = capsys.readouterr().out
    protocol = report["protocol"]
    assert protocol["unit"] == "pedestrian-windows" and protocol["t_obs"] == 8
    assert protocol["n"] == sum(protocol["splits"].values())
    hand_row = protocol["windows"][1]
    assert hand_row["every"] == {"windows": 18, "pedestrian_windows": 20}
    assert hand_row["min_peds"] == {"windows": 2, "pedestrian_windows": 4}
    assert "hand (test, xy, frame step 10, 6 pedestrians): 20 in 18 | 4 in 2" in out
    assert protocol["constant_velocity"]["ade_mean"] == 0.0  # constant-velocity walkers
    assert "constant velocity over them: ADE mean 0.000 / median 0.000 m" in out
    assert any("no obstacles" in w for w in report["warnings"])
    # every dataset: its tracks, and constant velocity at half of T unless told
    toy = describe(compose_describe(["dataset.n=60", "dataset.n_steps=20", "t_obs=8"]),
               output_dir=tmp_path / "toy")
    assert toy["protocol"]["unit"] == "tracks" and toy["protocol"]["n"] == toy["n_tracks"]
    assert toy["protocol"]["t_obs"] == 8 and toy["protocol"]["constant_velocity"]["ade_mean"] > 0


FOLDS = Path(__file__).parent / "eth_ucy_folds"


def _xy_rows(path):
    rows = []
    for line in path.read_text().splitlines():
        f, p, x, y = line.split()
        rows.append((float(f), p.split(".")[0], float(x), float(y)))
    return rows


@pytest.mark.parametrize("scene", ["hotel", "zara1"])
def test_a_stored_fold_puts_each_files_windows_in_its_folders_split(scene):
    data = make_eth_ucy_dataset(FOLDS, split={"method": "fold", "test_scene": scene})
    assert data.info["split"] == "fold" and data.info["fold"] == scene
    for part in ("train", "val", "test"):
        files = sorted((FOLDS / scene / part).iterdir())
        pairs = set()
        for path in files:
            kept, _ = reference_windows(_xy_rows(path))
            pairs |= {(path.stem, ped, start) for ped, start in kept}
        split = getattr(data, part)
        got = {(i.split("/")[0], i.split("/")[1].split("@")[0], float(i.split("@")[1]))
               for i in split.ids}
        assert got == pairs, part
        cv_ade, cv_fde = constant_velocity_errors(split.trajectories, 8)
        summary = data.info["parts"][part]
        assert summary["pedestrian_windows"] == len(pairs)
        assert summary["constant_velocity"]["ade_mean"] == round(float(cv_ade.mean()), 4)
        assert summary["constant_velocity"]["fde_mean"] == round(float(cv_fde.mean()), 4)
    assert [f["role"] for f in data.info["files"]] == ["train", "val", "test"]


def test_a_stored_fold_is_named_by_its_folder_or_refused_in_one_line(tmp_path):
    with pytest.raises(ConfigError, match=r"eth_ucy_folds/univ: no stored fold .* must be one "
                                          r"of \['hotel', 'zara1'\]"):
        make_eth_ucy_dataset(FOLDS, split={"method": "fold", "test_scene": "univ"})
    with pytest.raises(ConfigError, match="is a folder: it holds stored folds"):
        make_eth_ucy_dataset(FOLDS, split={"method": "time"})
    with pytest.raises(ConfigError, match="reads a folder of stored folds"):
        make_eth_ucy_dataset(FOLDS / "hotel" / "test" / "biwi_hotel.txt",
                             split={"method": "fold", "test_scene": "hotel"})
    (tmp_path / "eth" / "train").mkdir(parents=True)
    (tmp_path / "eth" / "val").mkdir()
    (tmp_path / "eth" / "test").mkdir()
    with pytest.raises(ConfigError, match=r"eth/train: no file"):
        make_eth_ucy_dataset(tmp_path, split={"method": "fold", "test_scene": "eth"})
    # auto reads a folder's fold when a scene is named
    auto = make_eth_ucy_dataset(FOLDS, split={"test_scene": "hotel"})
    assert auto.info["split"] == "fold" and auto.sizes["test"] > 0


def test_experiment_eth_ucy_loo_runs_a_fold_in_the_agents_frame(tmp_path):
    cfg = compose_train(["name=loo", "experiment=eth_ucy_loo", f"dataset.path={FOLDS}",
                         "dataset.split.test_scene=hotel", "highlevel=prior",
                         "lowlevel.expert.n_components=1",
                         "lowlevel.expert.shared.covariance=full",
                         "lowlevel.expert.shared.basis=none",
                         "lowlevel.expert.shared.pooling=none", "save_model=true",
                         "evaluation.n_samples=5", "evaluation.n_resamples=50",
                         "evaluation.progress=false"])
    assert cfg.lowlevel.anchor == 8 and cfg.baseline.naive.anchor == 8
    train(cfg, output_dir=tmp_path / "run")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["baselines"] == ["naive", "constant_velocity", "linear"]
    n = metrics["n_scored"]["ours"]["t=8"]
    assert n == make_eth_ucy_dataset(FOLDS, split={"method": "fold",
                                                   "test_scene": "hotel"}).sizes["test"]
    means = metrics["means"]["methods"]
    # one class: ours is its naive twin, in the frame it chose
    assert means["ours"]["ade"]["t=8"] == pytest.approx(means["naive"]["ade"]["t=8"])
    bundle = topotorch.load(tmp_path / "run" / "model.pt")
    assert bundle.model.lowlevel.frame_ in ("heading", "world")
    test = make_eth_ucy_dataset(FOLDS, split={"method": "fold", "test_scene": "hotel"}).test
    again = bundle.model.lowlevel.posterior(test.trajectories, 8)
    assert np.all(np.isfinite(again.means))
