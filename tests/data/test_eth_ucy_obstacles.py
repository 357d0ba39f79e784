"""The ETH/UCY obstacle files into scenes: chains, circles, bounds, walls, bad lines."""

from __future__ import annotations

import numpy as np
import pytest

from topotorch.cli.eth_ucy_scene import main
from topotorch.data.eth_ucy_obstacles import (
    chains,
    circle_polygon,
    read_obstacle_file,
    scene_from_obstacles,
)
from topotorch.errors import DataError, SceneError
from topotorch.topology.scene import Scene

# a 2 x 1 m bench (a closed chain, its segments out of order and one reversed), a post of
# radius 0.5, a wall from the bottom bound, and a 20 x 10 m box of bounds
SMALL = """l\t1\t1\t3\t1\t1
l\t1\t2\t1\t1\t1
l\t3\t1\t3\t2\t1
l\t3\t2\t1\t2\t1
c\t-4\t0\t0.5
l\t6\t-5\t6\t3\t1
-
l\t-10\t-5\t10\t-5\t1
l\t10\t-5\t10\t5\t1
l\t-10\t5\t-10\t-5\t1
l\t10\t5\t-10\t5\t1
"""


def small_file(tmp_path, text=SMALL):
    path = tmp_path / "small.txt"
    path.write_text(text)
    return path


def test_a_closed_chain_becomes_its_polygon_and_the_bounds_the_boundary(tmp_path):
    converted = scene_from_obstacles(small_file(tmp_path), ray_direction=(0, -1), name="s")
    scene = converted.scene
    bench = scene.obstacles[0]
    # the chain's vertices in walking order from line 1: (1,1) (3,1) (3,2) (1,2)
    assert bench.polygon.tolist() == [[1, 1], [3, 1], [3, 2], [1, 2]]
    assert bench.reference_point.tolist() == [2.0, 1.5]
    assert sorted(map(tuple, scene.boundary.tolist())) == [(-10, -5), (-10, 5), (10, -5),
                                                           (10, 5)]
    assert abs(np.prod(scene.boundary.max(0) - scene.boundary.min(0))) == 200
    assert scene.ray_direction.tolist() == [0.0, -1.0] and scene.name == "s"


def test_a_circle_becomes_the_circumscribed_polygon_about_its_centre(tmp_path):
    scene = scene_from_obstacles(small_file(tmp_path), circle_vertices=8).scene
    post = scene.obstacles[1]
    assert post.reference_point.tolist() == [-4.0, 0.0] and len(post.polygon) == 8
    radii = np.hypot(*(post.polygon - [-4, 0]).T)
    np.testing.assert_allclose(radii, 0.5 / np.cos(np.pi / 8), rtol=1e-12)
    # the whole circle lies inside; a point just past a vertex's radius does not
    angles = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    rim = np.array([-4, 0]) + 0.5 * (1 - 1e-9) * np.stack([np.cos(angles), np.sin(angles)], -1)
    assert scene.in_obstacle(rim).all()
    assert not scene.in_obstacle([-4, 0] + 1.01 * (post.polygon[:1] - [-4, 0])).any()
    # its edges touch the circle at the axis points
    assert scene.in_obstacle([[-4 + 0.5 - 1e-9, 0.0]]) and not scene.in_obstacle([[-3.49, 0]])
    with pytest.raises(SceneError, match="at least 3 vertices"):
        circle_polygon((0, 0), 1.0, 2)


def test_an_open_chain_is_a_wall_not_an_obstacle_with_its_gap_to_the_edge(tmp_path):
    converted = scene_from_obstacles(small_file(tmp_path))
    assert converted.scene.n_obstacles == 2
    (wall,) = converted.walls
    assert wall["lines"] == [6] and wall["vertices"].tolist() == [[6, -5], [6, 3]]
    assert wall["end_gaps"] == pytest.approx([0.0, 2.0])  # on the bottom bound; 2 m below the top
    assert any("line 6: an open chain" in n and "not an obstacle" in n for n in converted.notes)


def test_chains_join_ends_and_stop_at_forks(tmp_path):
    segs = read_obstacle_file(small_file(tmp_path, "l 0 0 1 0 1\nl 1 0 1 1 1\nl 1 0 2 0 1\n-\n"
                                         "l 0 0 1 0 1\nl 1 0 0 1 1\nl 0 1 0 0 1\n"))
    # three segments meet at (1, 0): no chain passes through the fork
    assert [c["closed"] for c in chains(segs.segments)] == [False, False, False]
    (bound,) = chains(segs.bounds)
    assert bound["closed"] and bound["lines"] == [5, 6, 7]


@pytest.mark.parametrize("line, message", [
    ("l\t1\t2\t3", r"small.txt:3: a segment has 5 numbers after 'l'"),
    ("c\t1\tx\t0.5", r"small.txt:3: a circle's fields must be numbers"),
    ("c\t1\t1\t0", r"small.txt:3: a circle's radius must be > 0"),
    ("p\t1\t1", r"small.txt:3: expected a line 'l x1 y1 x2 y2 thickness'"),
    ("l\t1\t1\t1\t1\t1", r"small.txt:3: a segment of zero length"),
])
def test_a_bad_line_is_one_error_naming_the_file_and_line(tmp_path, line, message):
    lines = SMALL.splitlines()
    lines.insert(2, line)
    with pytest.raises(DataError, match=message):
        read_obstacle_file(small_file(tmp_path, "\n".join(lines)))


def test_bounds_that_do_not_close_are_refused(tmp_path):
    text = SMALL.replace("l\t10\t5\t-10\t5\t1\n", "")
    with pytest.raises(SceneError, match="bounds .* do not join into one closed polygon"):
        scene_from_obstacles(small_file(tmp_path, text))
    with pytest.raises(DataError, match="no scene bounds"):
        read_obstacle_file(small_file(tmp_path, SMALL.split("-\n")[0]))


def test_the_command_writes_a_scene_yaml_that_reads_back_with_its_notes(tmp_path, capsys):
    source = small_file(tmp_path)
    out = tmp_path / "scene.yaml"
    assert main([str(source), "--out", str(out), "--name", "small", "--ray", "-1", "0",
                 "--comment", "why the ray points west"]) == 0
    text = out.read_text()
    assert text.startswith("# made by: python -m topotorch.cli.eth_ucy_scene "
                           "'<obstacles>/small.txt' --out")
    assert "# why the ray points west\n" in text and "#   line 5: circle centre (-4, 0)" in text
    back = Scene.from_yaml(out)
    assert back.same_as(scene_from_obstacles(source, (-1, 0)).scene)
    assert str(tmp_path) not in text.splitlines()[0].split("--out")[0]
    with pytest.raises(SystemExit) as stop:
        main([str(source), "--out", str(source)])
    assert stop.value.code == 2 and "is the obstacle file" in capsys.readouterr().err


@pytest.mark.parametrize("name, n_obstacles", [("eth_ucy_hotel", 4), ("eth_ucy_zara", 1),
                                               ("eth_ucy_eth", 0), ("eth_ucy_hotel_east", 4),
                                               ("eth_ucy_zara_down", 1)])
def test_the_packaged_eth_ucy_scenes_load_with_rays_that_cut_no_other_obstacle(
        name, n_obstacles):
    from topotorch.data.from_tracks import load_scene

    scene = load_scene(name)
    assert scene.n_obstacles == n_obstacles and scene.ray_conflicts() == []


@pytest.mark.parametrize("variant, default, ray", [("eth_ucy_hotel_east", "eth_ucy_hotel", [1, 0]),
                                                   ("eth_ucy_zara_down", "eth_ucy_zara", [0, -1])])
def test_the_walkway_variants_differ_from_their_scene_only_in_the_rays(variant, default, ray):
    from topotorch.data.from_tracks import load_scene

    moved, kept = load_scene(variant), load_scene(default)
    assert moved.ray_direction.tolist() == ray
    differences = moved.differences(kept)
    assert len(differences) == moved.n_obstacles
    assert all(d.startswith(f"the ray of obstacle {k} points along")
               for k, d in enumerate(differences, start=1))


def test_the_walkway_variants_give_letters_to_a_walk_along_the_walkway():
    from topotorch.data.from_tracks import load_scene
    from topotorch.topology.signature import signature

    # hotel: south along x = 2 m, east of the posts, past the lines of posts 4, 3, 2
    south = np.stack([np.full(10, 2.0), np.linspace(3.0, -6.0, 10)], -1)
    assert signature(south, load_scene("eth_ucy_hotel_east")) == (4, 3, 2)
    assert signature(south, load_scene("eth_ucy_hotel")) == ()
    assert signature(south[::-1], load_scene("eth_ucy_hotel_east")) == (-2, -3, -4)
    # zara: west along y = 5 m, across the line x = 11.018 below the circle
    west = np.stack([np.linspace(13.0, 9.0, 9), np.full(9, 5.0)], -1)
    assert signature(west, load_scene("eth_ucy_zara_down")) == (1,)
    assert signature(west[::-1], load_scene("eth_ucy_zara_down")) == (-1,)
    assert signature(west, load_scene("eth_ucy_zara")) == ()
