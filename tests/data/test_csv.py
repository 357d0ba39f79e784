import numpy as np
import pytest

from topotorch.data.atc import make_atc_dataset, read_atc_csv
from topotorch.data.csv import make_csv_dataset, read_csv_tracks
from topotorch.data.splits import SplitSpec
from topotorch.errors import DataError
from topotorch.topology.scene import Obstacle, Scene


def box(x0, x1, y0, y1):
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def rows_for(agent, start, end, n=20, t0=0.0, dt=0.5):
    pts = np.linspace(start, end, n)
    return [(t0 + k * dt, agent, p[0], p[1]) for k, p in enumerate(pts)]


def test_header_names_any_order_and_sniffed_semicolon(tmp_path):
    path = tmp_path / "walks.csv"
    lines = ["x;who;t;y", "1.0;b;0.5;2.0", "0.0;a;0.0;0.0", "1.5;a;1.0;1.0", "0.0;b;0.0;2.0",
             "0.5;a;0.5;0.5"]
    path.write_text("\n".join(lines) + "\n")
    tracks = read_csv_tracks(path, time="t", agent="who", x="x", y="y")
    assert [t.id for t in tracks] == ["a", "b"]
    np.testing.assert_allclose(tracks[0].times, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(tracks[0].points, [[0, 0], [0.5, 0.5], [1.5, 1.0]])
    assert tracks[1].source.endswith("walks.csv:5")


def test_indices_whitespace_no_header(tmp_path):
    path = tmp_path / "w.txt"
    path.write_text("7 0.0 1 1\n7 1.0 2 2\n8 0.0 5 5\n8 1.0 6 6\n")
    tracks = read_csv_tracks(path, time=1, agent=0, x=2, y=3)
    assert [t.id for t in tracks] == ["7", "8"]
    assert len(tracks[1]) == 2


def test_agent_ids_are_kept_as_text(tmp_path):
    path = tmp_path / "ids.csv"
    path.write_text("0,1,0,0\n1,1,1,0\n0,01,5,5\n1,01,6,5\n0,1.0,9,9\n1,1.0,9,8\n")
    tracks = read_csv_tracks(path)
    assert sorted(t.id for t in tracks) == ["01", "1", "1.0"]  # three agents, not one
    assert all(len(t) == 2 for t in tracks)


@pytest.mark.parametrize(
    "text, line, message",
    [
        ("t,id,x,y\n0,1,0,0\n1,1,oops,0\n", 3, "expected a number, got 'oops'"),
        ("0,1,0,0\n1,1,0\n", 2, "3 fields, expected at least 4"),
        ("0,1,0,0\n0,1,1,1\n", 2, "two rows at time 0"),
        ("0,1,0,0\n1,1,inf,0\n", 2, "finite"),
    ],
)
def test_errors_name_file_and_line(tmp_path, text, line, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DataError, match=message) as err:
        read_csv_tracks(path)
    assert f"bad.csv:{line}:" in str(err.value)


def test_named_column_missing(tmp_path):
    path = tmp_path / "h.csv"
    path.write_text("time,id,px,py\n0,1,0,0\n")
    with pytest.raises(DataError, match="no column 'x'"):
        read_csv_tracks(path, time="time", agent="id", x="x", y="py")


def _room_scene(tmp_path):
    scene = Scene(boundary=box(0, 20, 0, 20), obstacles=[Obstacle(box(9, 11, 9, 11))])
    path = tmp_path / "room.yaml"
    scene.to_yaml(path)
    return path


def test_make_csv_dataset_with_scene_yaml(tmp_path):
    rng = np.random.default_rng(1)
    rows = []
    for k in range(30):
        y0, y1 = rng.uniform(12, 19, 2) if k % 3 == 0 else rng.uniform(1, 8, 2)
        rows += rows_for(f"p{k}", (0.5, y0), (19.5, y1), t0=k * 3.0)
    rows += rows_for("stray", (5, 5), (6, 6))  # starts inside: filtered
    path = tmp_path / "mine.csv"
    path.write_text("t,agent,x,y\n" + "".join(f"{t},{a},{x},{y}\n" for t, a, x, y in rows))
    out = make_csv_dataset(path, _room_scene(tmp_path), time="t", agent="agent", x="x",
                           y="y", n_steps=25, boundary_eps=1.0, seed=0)
    assert sum(out.sizes.values()) == 30
    assert out.sizes == {"train": 22, "val": 2, "test": 6}
    assert out.info["classes"] == {"": 20, "1": 10}
    removed = {r["step"]: r["removed"] for r in out.info["steps"]}
    assert removed["boundary_to_boundary"] == 1


def test_several_files_prefix_their_ids_with_a_name_of_their_own(tmp_path):
    rows = "".join(f"{t},{a},{x},{y}\n" for t, a, x, y in
                   rows_for("p1", (0.5, 3), (19.5, 4)) + rows_for("p2", (0.5, 15), (19.5, 16)))
    paths = []
    for day in ("day1", "day2"):  # one stem: named by their folders instead
        (tmp_path / day).mkdir()
        paths.append(tmp_path / day / "tracks.csv")
        paths[-1].write_text(rows)
    (tmp_path / "extra.csv").write_text(rows)
    out = make_csv_dataset([*paths, tmp_path / "extra.csv"], _room_scene(tmp_path),
                           n_steps=10, split={"n_test": 2, "val_fraction": 0.0})
    assert sorted(out.pooled().ids) == ["day1/tracks/p1", "day1/tracks/p2", "day2/tracks/p1",
                                        "day2/tracks/p2", "extra/p1", "extra/p2"]
    assert out.info["source"] == [str(p) for p in (*paths, tmp_path / "extra.csv")]
    single = make_csv_dataset(paths[0], _room_scene(tmp_path), n_steps=10,
                              split={"n_test": 1, "val_fraction": 0.0})
    assert sorted(single.pooled().ids) == ["p1", "p2"]  # one file: no prefix


def test_atc_mm_to_metres_per_person(tmp_path):
    # time, person id, x mm, y mm, z mm, velocity, motion angle, facing angle; interleaved
    lines = [
        "1351065600.000,101,-30000,-9000,1700,1200,0.5,0.4",
        "1351065600.000,102,5000,1000,1650,900,1.0,1.1",
        "1351065600.500,101,-29500,-8500,1700,1200,0.5,0.4",
        "1351065600.500,102,5200,1400,1650,900,1.0,1.1",
    ]
    path = tmp_path / "atc-20121024.csv"
    path.write_text("\n".join(lines) + "\n")
    tracks = read_atc_csv(path)
    assert [t.id for t in tracks] == ["101", "102"]
    np.testing.assert_allclose(tracks[0].points, [[-30.0, -9.0], [-29.5, -8.5]])
    np.testing.assert_allclose(np.diff(tracks[1].times), [0.5])


def test_make_atc_dataset_pillars(tmp_path):
    # walkers from the west edge to the east edge of the paper's region, passing below
    # or above pillar 1 (x -30.9..-29.65, reference point y 0.78)
    rng = np.random.default_rng(0)
    lines, pid = [], 0
    for k in range(40):
        y = -6.0 if k % 2 else 5.0
        y0, y1 = y + rng.uniform(-1, 1, 2)
        for t, _, x, yy in rows_for(pid, (-37.5, y0), (12.5, y1), n=60, t0=k * 100.0):
            lines.append(f"{t:.3f},{pid},{x * 1000:.0f},{yy * 1000:.0f},1700,1000,0,0")
        pid += 1
    path = tmp_path / "atc.csv"
    path.write_text("\n".join(lines) + "\n")
    out = make_atc_dataset(path, split=SplitSpec(n_train=30, n_test=10))
    # above every pillar except pillar 3 (reference y 9.5): crosses rays 1, 2, 4, 5
    assert out.info["classes"] == {"": 20, "1 2 4 5": 20}
    assert out.scene.n_obstacles == 5


@pytest.mark.parametrize("ids", [
    ["1", "2", "3"],              # canonical integers: the int64 fast path
    ["1", "01", "1.0"],           # the same number, three texts: three agents
    ["100", "1e2", "12e2"],       # an exponent of 2 has the width of the integer
    ["-5", "+5", "5"],
    ["a1", "b2", "c3"],           # text ids: the regular-expression path
])
def test_the_fast_reader_gives_the_line_by_line_tracks(tmp_path, ids):
    rng = np.random.default_rng(0)
    lines = [f"{0.5 * k:.1f},{a},{x:.3f},{y:.3f}"
             for a in ids for k, (x, y) in enumerate(rng.normal(0, 5, (6, 2)))]
    path = tmp_path / "t.csv"
    path.write_text("\n".join(lines) + "\n")
    fast, slow = read_csv_tracks(path), read_csv_tracks(path, fast=False)
    assert sorted(t.id for t in fast) == sorted(ids)
    assert [(t.id, t.source) for t in fast] == [(t.id, t.source) for t in slow]
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.points, b.points)


def test_a_bad_line_is_named_whichever_path_reads_the_file(tmp_path):
    good = [f"{k}.0,p{k % 3},{k}.5,{k}.25" for k in range(30)]
    path = tmp_path / "t.csv"
    path.write_text("\n".join(good[:17] + ["17.0,p2,oops,1"] + good[18:]) + "\n")
    with pytest.raises(DataError, match=r"t\.csv:18: expected a number, got 'oops'"):
        read_csv_tracks(path)


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "line-by-line"])
@pytest.mark.parametrize("column", [-1, 4])
def test_a_column_index_outside_the_file_names_the_key_and_the_column_count(tmp_path, fast,
                                                                           column):
    path = tmp_path / "walk.csv"
    path.write_text("".join(f"{0.5 * k},1,{k},0\n" for k in range(5)))
    # -1 would count from the end: x read from the y column
    with pytest.raises(DataError, match=rf"walk\.csv:1: column x={column} is out of range: "
                       r"the file has 4 columns \(indices 0 to 3"):
        read_csv_tracks(path, x=column, fast=fast)


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "line-by-line"])
@pytest.mark.parametrize("field", ["100_25", "\u0661\u0662"])  # Arabic-Indic 12
def test_numbers_are_what_numpy_reads_not_all_that_float_takes(tmp_path, fast, field):
    path = tmp_path / "walk.csv"
    path.write_text("".join(f"{0.5 * k},1,{k},0\n" for k in range(3)) + f"{field},1,5,0\n")
    with pytest.raises(DataError, match=rf"walk\.csv:4: expected a number, got '{field}'"):
        read_csv_tracks(path, fast=fast)
