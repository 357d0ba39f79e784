"""Per-obstacle ray directions: a scene YAML option overriding the scene's direction."""

import numpy as np
import pytest

from tests.conftest import square
from topotorch.errors import SceneError
from topotorch.topology import partial_signatures, signature, signatures
from topotorch.topology.scene import Obstacle, Scene

BOX = [[-10, -10], [10, -10], [10, 10], [-10, 10]]


def two_rays_scene() -> Scene:
    """Obstacle 1 at (0, 0) with the scene's ray (up); obstacle 2 at (4, 0) with a ray down."""
    return Scene(BOX, [Obstacle(square(0, 0)), Obstacle(square(4, 0), ray_direction=(0, -2))])


def test_directions_and_rays_follow_each_obstacle():
    s = two_rays_scene()
    np.testing.assert_allclose(s.ray_directions, [[0, 1], [0, -1]])
    np.testing.assert_allclose(s.ray_normals, [[1, 0], [-1, 0]])
    np.testing.assert_allclose(s.rays(), [[[0, 0], [0, 10]], [[4, 0], [4, -10]]])


def test_signature_uses_each_obstacles_own_ray():
    s = two_rays_scene()
    # above both obstacles, left to right: crosses ray 1 only (ray 2 points down)
    assert signature(np.array([[-2, 2], [6, 2]]), s) == (1,)
    # below both: crosses ray 2 only; walking -> x is right to left for a downward ray
    assert signature(np.array([[-2, -2], [6, -2]]), s) == (-2,)
    assert signature(np.array([[6, -2], [-2, -2]]), s) == (2,)
    # a loop around obstacle 2 only is -2 counter-clockwise, as for an upward ray
    loop = np.array([[5, 0], [5, 1], [3, 1], [3, -1], [5, -1], [5, 0.5]])
    assert signature(loop, s) == (-2,)
    up = Scene(BOX, [Obstacle(square(0, 0)), Obstacle(square(4, 0))])
    assert signature(loop, up) == (-2,)


def test_same_direction_override_changes_nothing():
    rng = np.random.default_rng(3)
    paths = rng.uniform(-9, 9, size=(200, 12, 2))
    plain = Scene(BOX, [Obstacle(square(0, 0)), Obstacle(square(4, 0))], ray_direction=(1, 1))
    override = Scene(
        BOX,
        [Obstacle(square(0, 0), ray_direction=(1, 1)),
         Obstacle(square(4, 0), ray_direction=(1, 1))],
        ray_direction=(0, 1),
    )
    a = signatures(paths, plain, on_collision="ignore")
    b = signatures(paths, override, on_collision="ignore")
    assert a == b and len(set(a)) > 3
    assert partial_signatures(paths[:5], plain) == partial_signatures(paths[:5], override)
    assert plain.same_as(override) and not plain.same_as(two_rays_scene())


def test_yaml_round_trip_keeps_the_override(tmp_path):
    s = two_rays_scene()
    s.to_yaml(tmp_path / "s.yaml")
    text = (tmp_path / "s.yaml").read_text()
    assert text.count("ray_direction") == 2  # the scene's and obstacle 2's, not obstacle 1's
    back = Scene.from_yaml(tmp_path / "s.yaml")
    assert back.same_as(s)
    assert back.obstacles[0].ray_direction is None


def test_bad_override_is_named():
    with pytest.raises(SceneError, match="obstacle 'b': ray_direction must be a non-zero"):
        Obstacle(square(0, 0), name="b", ray_direction=(0, 0))
    with pytest.raises(SceneError, match="ray_direction must be a non-zero"):
        Scene.from_dict(
            {"boundary": BOX, "obstacles": [{"polygon": square(0, 0).tolist(),
                                            "ray_direction": [1]}]}
        )


def test_symmetric_obstacle_reference_point_is_exact():
    # paths through the centre must not be decided by rounding of the centroid
    assert Obstacle(square(2, 0)).reference_point.tolist() == [2.0, 0.0]
    s = Scene(BOX, [Obstacle(square(2, 0))])
    path = np.array([[1.5, -1.0], [4.5, 5.0]])  # passes through (2, 0) exactly
    assert signature(path[::-1], s, reduce=False) == tuple(-a for a in signature(path, s))
