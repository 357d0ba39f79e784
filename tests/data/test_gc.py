import json
import os
from pathlib import Path

import numpy as np
import pytest

from topotorch.data.gc import (
    apply_homography,
    check_homography,
    load_homography,
    make_gc_dataset,
    read_gc_annotations,
)

REPO = Path(__file__).resolve().parents[2]
GC_ROOT = Path(os.environ.get("TOPOTORCH_GC_ROOT", REPO.parent / "shared" / "data" / "gc"))
needs_gc = pytest.mark.skipif(
    not (GC_ROOT / "Annotation").is_dir(),
    reason=f"Grand Central data not found at {GC_ROOT} (set TOPOTORCH_GC_ROOT)",
)

H_SCALE = [[0.0, 0.05, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, 1.0]]


def make_root(tmp_path, files):
    (tmp_path / "Annotation").mkdir()
    (tmp_path / "H.json").write_text(json.dumps({"homog": H_SCALE}))
    for name, text in files.items():
        (tmp_path / "Annotation" / name).write_text(text)
    return tmp_path


def test_reads_triplets_in_metres_and_seconds(tmp_path):
    root = make_root(tmp_path, {"000002.txt": "100\n200\n0\n120\n210\n20\n",
                                "000001.txt": "10 20 40\n30 40 60\n"})
    tracks = read_gc_annotations(root)
    assert [t.id for t in tracks] == ["000001", "000002"]
    # H.json takes (row, column): x_m = 0.05 * x_px, y_m = 0.05 * y_px for this H
    np.testing.assert_allclose(tracks[1].points, [[5.0, 10.0], [6.0, 10.5]])
    np.testing.assert_allclose(tracks[1].times, [0.0, 0.8])
    np.testing.assert_allclose(tracks[0].times, [1.6, 2.4])
    xy = read_gc_annotations(root, homography_input="xy")
    np.testing.assert_allclose(xy[1].points, [[10.0, 5.0], [10.5, 6.0]])


@pytest.mark.parametrize(
    "text, line, message",
    [
        ("1\n2\n0\n3\nx4\n20\n", 5, "expected a number, got 'x4'"),
        ("1\n2\n0\n3\n4\n", 5, "not a multiple of 3"),
        ("1\n2\n0\n3\nnan\n20\n", 5, "non-finite"),
        ("1 2 0\n3 4 40\n5 6 40\n", 3, "does not increase"),
    ],
)
def test_errors_name_file_and_line(tmp_path, text, line, message):
    root = make_root(tmp_path, {"000007.txt": text})
    with pytest.raises(ValueError, match=message) as err:
        read_gc_annotations(root)
    assert f"000007.txt:{line}:" in str(err.value)


def test_homography_division_and_checks(tmp_path):
    H = np.array([[2.0, 0.0, 1.0], [0.0, 2.0, 0.0], [0.001, 0.0, 1.0]])
    p = apply_homography(H, np.array([[100.0, 50.0]]))
    np.testing.assert_allclose(p, [[201.0 / 1.1, 100.0 / 1.1]])
    horizon = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1 / 500, 0, 1.0]])
    with pytest.raises(ValueError, match="horizon"):
        check_homography(horizon, (1920, 1080))
    (tmp_path / "H.json").write_text(json.dumps({"H": H_SCALE}))
    with pytest.raises(ValueError, match="'homog'"):
        load_homography(tmp_path)


@needs_gc
def test_full_read_count():
    tracks = read_gc_annotations(GC_ROOT)
    assert len(tracks) == 12684
    assert all(np.all(np.diff(t.times) > 0) for t in tracks)


@needs_gc
def test_homography_gives_uniform_walking_speed():
    # a ground-plane mapping makes walkers equally fast everywhere in the image
    tracks = read_gc_annotations(GC_ROOT, limit=500)
    H = load_homography(GC_ROOT)
    inv = np.linalg.inv(H)
    speeds, cols = [], []
    for t in tracks:
        ok = np.isclose(np.diff(t.times), 0.8)
        v = np.hypot(*np.diff(t.points, axis=0).T)[ok] / 0.8
        h = np.c_[t.points, np.ones(len(t))] @ inv.T
        px_col = (h[:, 1] / h[:, 2])[:-1][ok]  # image column (x_px)
        speeds.append(v)
        cols.append(px_col)
    v, c = np.concatenate(speeds), np.concatenate(cols)
    medians = [np.median(v[(c >= lo) & (c < lo + 640)]) for lo in (0, 640, 1280)]
    assert all(1.0 < m < 1.8 for m in medians), medians


@needs_gc
def test_make_gc_dataset_paper_split():
    out = make_gc_dataset(GC_ROOT)
    # the paper's 5,538 train, of which 10% (554) are carved out for validation
    assert out.sizes == {"train": 5538 - 554, "val": 554, "test": 1000}
    ids = [set(part.ids) for part in (out.train, out.val, out.test)]
    assert not (ids[0] & ids[1] or ids[0] & ids[2] or ids[1] & ids[2])
    assert sum(out.info["val_classes"].values()) == out.info["n_val"] == 554
    steps = out.info["steps"]
    assert steps[0]["kept"] + steps[0]["removed"] == 12684
    for a, b in zip(steps, steps[1:], strict=False):
        assert b["kept"] + b["removed"] == a["kept"]
    assert set(out.info["classes"]) <= {"", "1", "-1"}
    assert out.train.trajectories.shape[1:] == (100, 2)
    # every kept trajectory starts and ends near the boundary, as the filter demands
    ends = out.train.trajectories[:, [0, -1]].reshape(-1, 2)
    assert out.scene.distance_to_boundary(ends).max() <= 2.5 + 1e-9
