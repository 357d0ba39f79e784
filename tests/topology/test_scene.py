import numpy as np
import pytest

from tests.conftest import square
from topotorch.errors import SceneError
from topotorch.topology.scene import Obstacle, Scene

BOX = [[0, 0], [10, 0], [10, 10], [0, 10]]


def test_yaml_round_trip(tmp_path, scene_a):
    path = tmp_path / "scene.yaml"
    scene_a.to_yaml(path)
    back = Scene.from_yaml(path)
    assert back.same_as(scene_a)
    assert back.alphabet == (1, 2, -1, -2)
    np.testing.assert_allclose(back.rays()[0], [[0, 0], [0, 10]])


def test_reference_point_defaults_to_centroid():
    o = Obstacle([[1, 1], [3, 1], [3, 2], [1, 2]])
    np.testing.assert_allclose(o.reference_point, [2.0, 1.5])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(obstacles=[Obstacle(square(11, 5))]), "not inside the region"),
        (dict(obstacles=[Obstacle(square(5, 5, 1)), Obstacle(square(5.5, 5, 1))]), "overlap"),
        (dict(boundary=[[0, 0], [1, 1]]), "at least 3 vertices"),
        (dict(boundary=[[0, 0], [np.nan, 0], [1, 1]]), "NaN"),
        (dict(boundary=[[0, 0], [10, 10], [10, 0], [0, 10]]), "self-intersecting"),
        (dict(ray_direction=(0, 0)), "non-zero"),
    ],
)
def test_invalid_scenes(kwargs, message):
    args = dict(boundary=BOX, obstacles=[])
    args.update(kwargs)
    with pytest.raises(SceneError, match=message):
        Scene(**args)


def test_reference_point_outside_obstacle():
    with pytest.raises(SceneError, match="not inside its polygon"):
        Obstacle(square(5, 5), reference_point=[7, 7])


def test_ray_through_another_obstacle_warns():
    with pytest.warns(UserWarning, match="passes through obstacle 2"):
        Scene(BOX, [Obstacle(square(5, 2)), Obstacle(square(5, 6))])


def test_configurable_ray_direction():
    s = Scene(BOX, [Obstacle(square(5, 5))], ray_direction=(1, 0))
    np.testing.assert_allclose(s.rays()[0], [[5, 5], [10, 5]])


def test_yaml_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("obstacles: []\n")
    with pytest.raises(SceneError, match="missing key 'boundary'.*bad.yaml"):
        Scene.from_yaml(p)
    p.write_text("boundary: [[0, 0], [1, 0], [1, 1]]\nobstacles:\n  - {polygon: [[0, 0]], x: 1}\n")
    with pytest.raises(SceneError, match="obstacle 1.*unknown keys"):
        Scene.from_yaml(p)
    with pytest.raises(SceneError, match="cannot read"):
        Scene.from_yaml(tmp_path / "missing.yaml")


def test_containment_queries(scene_a):
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [20.0, 0.0]])
    assert scene_a.in_obstacle(pts).tolist() == [True, False, False]
    assert scene_a.contains(pts).tolist() == [False, True, False]
    np.testing.assert_allclose(scene_a.distance_to_boundary(np.array([[9.0, 0.0]])), [1.0])


def test_same_as_compares_in_absolute_metres_and_names_what_differs():
    from topotorch.topology.scene import Obstacle, Scene

    def utm(dx=0.0, ref=None, direction=None):
        x0, y0 = 500_000.0, 5_000_000.0
        box = [[x0 + 10 + dx, y0 + 10], [x0 + 12 + dx, y0 + 10], [x0 + 12 + dx, y0 + 12],
               [x0 + 10 + dx, y0 + 12]]
        return Scene(boundary=[[x0, y0], [x0 + 40, y0], [x0 + 40, y0 + 30], [x0, y0 + 30]],
                     obstacles=[Obstacle(box, reference_point=ref, ray_direction=direction)])

    base = utm()
    assert base.same_as(utm()) and base.differences(utm(dx=1e-7)) == []
    # 3 m at 5,000,000 m is within np.allclose's default rtol; not here
    assert not base.same_as(utm(dx=3.0))
    assert base.differences(utm(dx=3.0)) == ["obstacle 1 moved by 3 m"]
    assert base.differences(utm(ref=[500_011.0, 5_000_011.5])) == [
        "obstacle 1's reference point moved by 0.5 m"]
    assert base.differences(utm(direction=[1.0, 0.0])) == [
        "the ray of obstacle 1 points along [0.0, 1.0] vs [1.0, 0.0]"]


def test_a_concave_obstacle_gets_a_reference_point_inside_it():
    from topotorch.topology import geometry as geo

    u_shape = [[0, 0], [6, 0], [6, 5], [4, 5], [4, 1], [2, 1], [2, 5], [0, 5]]  # centroid outside
    poly = np.asarray(u_shape, dtype=float)
    mid = 0.5 * (poly.min(0) + poly.max(0))
    assert not geo.contains(poly, (mid + geo.centroid(poly - mid))[None])[0]
    o = Obstacle(u_shape)
    assert geo.contains(poly, o.reference_point[None])[0]
    # well inside: at least 0.4 m from the outline of arms 2 m wide
    assert geo.distance_to_polyline(o.reference_point[None], poly)[0] >= 0.4
    np.testing.assert_array_equal(Obstacle(u_shape).reference_point, o.reference_point)


U_SHAPE = [[0, 0], [6, 0], [6, 5], [4, 5], [4, 1], [2, 1], [2, 5], [0, 5]]


@pytest.mark.parametrize(
    "a, b, overlap",
    [
        (square(5, 5, 1), square(7, 5, 1), False),  # a shared edge
        (square(5, 5, 1), square(7, 5.5, 1), False),  # part of an edge
        (square(5, 5, 1), square(7, 7, 1), False),  # a common corner
        (square(5, 5, 1), square(7.5, 5, 1), False),  # apart
        (square(5, 5, 1), square(6.5, 5, 1), True),  # half a metre deep
        (square(5, 5, 1), square(5, 5, 0.5), True),  # one inside the other
        (square(5, 5, 1), square(5, 5, 1), True),  # the same square
        (square(5, 5, 1), square(5, 5, 1)[::-1], True),  # the same, turned the other way
        (square(5, 5, 1), np.array([[5, 6], [5.5, 7], [4.5, 7]]), False),  # a vertex on an edge
        (square(5, 5, 1), np.array([[5, 5.5], [5.5, 7], [4.5, 7]]), True),  # a spike into it
        (U_SHAPE, [[2, 1], [4, 1], [4, 5], [2, 5]], False),  # filling the U's notch exactly
        (U_SHAPE, [[1.5, 1], [4, 1], [4, 5], [1.5, 5]], True),  # into the U's arm
    ],
)
def test_obstacles_overlap_only_with_a_common_area(a, b, overlap):
    from topotorch.topology import geometry as geo

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    assert geo.polygons_overlap(a, b) is overlap
    assert geo.polygons_overlap(b, a) is overlap


def test_touching_obstacles_are_accepted_and_logged(caplog):
    caplog.set_level("INFO")
    scene = Scene(boundary=BOX, obstacles=[Obstacle(square(5, 5, 1)), Obstacle(square(7, 5, 1))])
    assert scene.n_obstacles == 2
    assert "obstacles 1 and 2 touch" in caplog.text


def test_obstacle_names_are_unique():
    with pytest.raises(SceneError, match=r"obstacles 1 and 3 are both named 'a'"):
        Scene(boundary=BOX, obstacles=[Obstacle(square(2, 2), name="a"),
                                       Obstacle(square(5, 5), name="b"),
                                       Obstacle(square(8, 8), name="a")])


def test_yaml_aliases_are_refused_in_scene_files(tmp_path):
    path = tmp_path / "scene.yaml"
    path.write_text("boundary: &b [[0, 0], [10, 0], [10, 10], [0, 10]]\n"
                    "obstacles: [{polygon: [[4, 4], [6, 4], [6, 6], [4, 6]]}]\n"
                    "name: *b\n")
    with pytest.raises(SceneError, match=r"scene\.yaml, line 3: YAML aliases \(\*b\) are not "
                       r"allowed in a scene file"):
        Scene.from_yaml(path)


@pytest.mark.parametrize("direction", [[1.7e308, 1.7e308], [5e-324, 5e-324]],
                         ids=["overflowing-length", "subnormal"])
def test_ray_directions_of_any_finite_size_are_unit_vectors(direction):
    scene = Scene(boundary=BOX, obstacles=[Obstacle(square(5, 5, 1), ray_direction=direction)],
                  ray_direction=direction)
    for d in (scene.ray_direction, scene.ray_directions[0]):
        np.testing.assert_allclose(d, [0.5**0.5, 0.5**0.5], rtol=1e-15)
    assert np.isfinite(scene.ray_lengths).all()


def test_simplicity_and_edge_contacts_agree_with_every_pair_tested():
    """The sweep over edge boxes decides as testing all pairs of edges does, on lattice
    polygons (collinear edges, touching vertices) and random ones."""
    from topotorch.topology import geometry as geo

    rng = np.random.default_rng(0)
    for trial in range(600):
        m = int(rng.integers(3, 12))
        poly = (rng.integers(0, 5, (m, 2)).astype(float) if trial % 2
                else rng.normal(size=(m, 2)))
        a, b = geo.edges(poly)
        idx = np.arange(m)
        gap = np.abs(idx[:, None] - idx[None, :])
        hit = geo.segments_intersect(a, b, a, b) & (gap > 1) & (gap != m - 1)
        assert geo.is_simple(poly) == (not hit.any())
        other = rng.integers(0, 5, (int(rng.integers(3, 8)), 2)).astype(float)
        c, d = geo.edges(other)
        assert geo.any_segments_meet(a, b, c, d) == geo.segments_intersect(a, b, c, d).any()


def test_collisions_see_a_step_through_an_obstacle_as_well_as_a_point_inside():
    scene = Scene(BOX, [Obstacle([[4, 4], [6, 4], [6, 6], [4, 6]])])
    X = np.array([
        [[1, 5], [3, 5], [7, 5], [9, 5]],    # a step from x=3 to x=7 through the square
        [[1, 5], [3, 5], [5, 5], [9, 5]],    # a point inside it
        [[1, 1], [3, 1], [7, 1], [9, 1]],    # below it
        [[1, 3], [3.5, 3.5], [4.5, 3.9], [9, 3]],  # near its corner, not touching
    ], dtype=np.float64)
    assert scene.collisions(X).tolist() == [True, True, False, False]
    assert scene.in_obstacle(X).any(axis=1).tolist() == [False, True, False, False]
    assert Scene(BOX).collisions(X).tolist() == [False] * 4
    with pytest.raises(ValueError, match=r"expected shape \(N, T, 2\)"):
        scene.collisions(X[0])
