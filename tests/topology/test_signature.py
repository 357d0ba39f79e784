import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import make_scene_a
from topotorch.errors import CollisionWarning, DataError
from topotorch.topology import (
    partial_signatures,
    signature,
    signatures,
)
from topotorch.topology.words import inverse, reduce

CCW = [(1, 0.5), (1, 1), (-1, 1), (-1, -1), (1, -1), (1, 0.5)]

WORKED = [
    ([(-1, 1), (1, 1)], (1,)),
    ([(1, 1), (-1, 1)], (-1,)),
    ([(-1, -1), (1, -1)], ()),
    ([(-1, 1), (3, 1)], (1, 2)),
    ([(3, 1), (-1, 1)], (-2, -1)),
    ([(-1, 1), (0, 1), (1, 1)], (1,)),
    ([(-1, 1), (0, 1), (-1, 1)], ()),
    ([(-1, 1), (0.5, 1), (-0.5, 2), (1, 1)], (1,)),
    (CCW, (-1,)),
    (CCW[::-1], (1,)),
]


@pytest.mark.parametrize("path, expected", WORKED)
def test_worked_examples(scene_a, path, expected):
    assert signature(np.array(path, float), scene_a) == expected


def test_raw_word_keeps_cancelling_pairs(scene_a):
    path = np.array([(-1, 1), (0.5, 1), (-0.5, 2), (1, 1)], float)
    assert signature(path, scene_a, reduce=False) == (1, -1, 1)
    assert signature(np.array([(-1, 1), (0, 1), (-1, 1)], float), scene_a, reduce=False) == (1, -1)


def test_crossings_within_one_segment_are_ordered_along_it(scene_a):
    # obstacle 2 is crossed first although it has the larger index
    assert signature(np.array([(3, 1), (-1, 1)], float), scene_a, reduce=False) == (-2, -1)


def test_segment_along_a_ray_crosses_nothing(scene_a):
    assert signature(np.array([(0, 1), (0, 3), (0, 5)], float), scene_a) == ()


def test_rows_with_nan_are_dropped(scene_a):
    path = np.array([(-1, 1), (np.nan, np.nan), (1, 1)], float)
    assert signature(path, scene_a) == (1,)
    assert partial_signatures(path, scene_a) == [(), (), (1,)]


def test_partial_signatures_worked_example(scene_a):
    path = np.array([(-1, 1), (0.5, 1), (-0.5, 2), (1, 1)], float)
    assert partial_signatures(path, scene_a) == [(), (1,), (), (1,)]


def test_batched_forms_agree_with_single(scene_a):
    paths = [np.array(p, float) for p, _ in WORKED]
    assert signatures(paths, scene_a) == [e for _, e in WORKED]
    same_length = np.array([p for p, _ in WORKED if len(p) == 2], float)
    assert signatures(same_length, scene_a) == [signature(p, scene_a) for p in same_length]
    assert partial_signatures(paths, scene_a) == [partial_signatures(p, scene_a) for p in paths]


def test_path_through_an_obstacle_is_reported(scene_a):
    path = np.array([(-1, 0), (0, 0.05), (1, 0)], float)
    with pytest.warns(CollisionWarning, match="inside an obstacle"):
        signature(path, scene_a)
    with pytest.raises(DataError, match="inside an obstacle"):
        signature(path, scene_a, on_collision="raise")


def test_bad_shapes_and_inf_are_errors(scene_a):
    with pytest.raises(DataError, match="trajectory 0"):
        signature(np.zeros((4, 3)), scene_a)
    with pytest.raises(DataError, match="inf"):
        signature(np.array([(0, 1), (np.inf, 1)]), scene_a)


def test_scene_without_obstacles_gives_empty_words():
    from topotorch.topology.scene import Scene

    s = Scene([[0, 0], [1, 0], [1, 1], [0, 1]], [])
    assert signatures(np.random.default_rng(0).random((3, 5, 2)), s) == [(), (), ()]


# ---- properties -------------------------------------------------------------
# Coordinates on a half-integer grid never hit a reference point exactly, so
# every path's word is well defined; crossings through vertices still happen.
coord = st.integers(-6, 6).map(lambda v: v + 0.5)
SCENE_A = make_scene_a()
point = st.tuples(coord, st.integers(-6, 6).map(float))
paths = st.lists(point, min_size=2, max_size=12).map(lambda p: np.array(p, float))


@settings(max_examples=500, deadline=None)
@given(paths, st.data())
def test_inserting_collinear_points_changes_nothing(path, data):
    i = data.draw(st.integers(0, len(path) - 2))
    t = data.draw(st.sampled_from([0.25, 0.5, 0.75]))
    extra = path[i] + t * (path[i + 1] - path[i])
    longer = np.insert(path, i + 1, extra, axis=0)
    assert signature(longer, SCENE_A, on_collision="ignore") == signature(
        path, SCENE_A, on_collision="ignore"
    )


@settings(max_examples=500, deadline=None)
@given(paths)
def test_reversing_a_path_inverts_its_word(path):
    fwd = signature(path, SCENE_A, reduce=False, on_collision="ignore")
    back = signature(path[::-1], SCENE_A, reduce=False, on_collision="ignore")
    assert back == inverse(fwd)


@settings(max_examples=500, deadline=None)
@given(paths, paths)
def test_word_of_concatenation_is_reduced_concatenation(a, b):
    b = b - b[0] + a[-1]  # b starts where a ends
    whole = np.concatenate([a, b[1:]])
    wa = signature(a, SCENE_A, on_collision="ignore")
    wb = signature(b, SCENE_A, on_collision="ignore")
    assert signature(whole, SCENE_A, on_collision="ignore") == reduce(wa + wb)


@settings(max_examples=500, deadline=None)
@given(paths)
def test_reduce_is_idempotent_on_signatures(path):
    w = signature(path, SCENE_A, on_collision="ignore")
    assert reduce(w) == w
    raw = signature(path, SCENE_A, reduce=False, on_collision="ignore")
    assert reduce(raw) == w


@settings(max_examples=500, deadline=None)
@given(paths)
def test_partial_signature_at_last_point_is_the_full_one(path):
    partial = partial_signatures(path, SCENE_A)
    assert len(partial) == len(path)
    assert partial[0] == ()
    assert partial[-1] == signature(path, SCENE_A, on_collision="ignore")
    for j in range(1, len(path)):
        assert partial[j] == signature(path[: j + 1], SCENE_A, on_collision="ignore")
