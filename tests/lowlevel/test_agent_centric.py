"""AgentCentric: an expert in each track's own frame, its mixture moved back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from topotorch.data.frames import agent_frame, to_frame, to_world
from topotorch.errors import DataError
from topotorch.lowlevel.adapted import AdaptedGMM
from topotorch.lowlevel.agent_centric import AgentCentric
from topotorch.lowlevel.gmm import NaiveGMM

T, ANCHOR = 12, 5


def walkers(n: int, seed: int, turn_north: bool = False) -> np.ndarray:
    """(n, T, 2) walkers from random places in random directions at random speeds,
    curving a little; with ``turn_north`` every one heads north (+y) after the anchor,
    whatever its heading: a future the world's axes tell and the heading frame does not."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-20, 20, (n, 2))
    heading = rng.uniform(-np.pi, np.pi, n)
    speed = rng.uniform(0.5, 1.5, n)
    turn = rng.normal(0, 0.08, n)
    angle = heading[:, None] + turn[:, None] * np.arange(T)[None, :]
    if turn_north:
        angle[:, ANCHOR:] = np.pi / 2
    steps = speed[:, None, None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    X = start[:, None] + np.cumsum(steps, axis=1)
    return X + rng.normal(0, 0.02, X.shape)


def rotation(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def test_the_frame_and_its_inverse():
    X = walkers(30, 0)
    for rotate in (False, True):
        origin, rot = agent_frame(X, ANCHOR, rotate)
        local = to_frame(X, origin, rot)
        np.testing.assert_allclose(local[:, ANCHOR - 1], 0.0, atol=1e-12)
        np.testing.assert_allclose(to_world(local, origin, rot), X, atol=1e-12)
        np.testing.assert_allclose(np.einsum("bij,bkj->bik", rot, rot),
                                   np.broadcast_to(np.eye(2), rot.shape), atol=1e-12)
    origin, rot = agent_frame(X, ANCHOR, True)
    step = to_frame(X, origin, rot)[:, ANCHOR - 1] - to_frame(X, origin, rot)[:, ANCHOR - 2]
    assert np.all(step[:, 0] > 0) and np.allclose(step[:, 1], 0.0, atol=1e-12)  # along +x
    still = np.zeros((1, T, 2))
    np.testing.assert_allclose(agent_frame(still, ANCHOR, True)[1][0], np.eye(2))


@pytest.fixture(scope="module")
def heading_expert():
    X, V = walkers(400, 1), walkers(150, 2)
    words = [()] * len(X)
    return AgentCentric(NaiveGMM(n_components=2, covariance="full", basis="none",
                                 pooling="none", random_state=0),
                        anchor=ANCHOR, frame="heading").fit(X, words, X_val=V,
                                                             words_val=[()] * len(V),
                                                             horizons_val=[ANCHOR])


def test_moving_a_mixture_moves_its_density_with_it(heading_expert):
    Y = walkers(6, 3)
    mix = heading_expert.expert_.posterior(Y, ANCHOR + 2)
    rng = np.random.default_rng(0)
    origin, rot = rng.normal(0, 5, (6, 2)), np.stack([rotation(a) for a in rng.uniform(0, 6, 6)])
    moved = mix.moved(origin, rot)
    truth = walkers(6, 4)
    moved_truth = to_world(truth, origin, rot)
    before = mix.to_distribution().log_prob(mix.flatten_future(truth))
    after = moved.to_distribution().log_prob(moved.flatten_future(moved_truth))
    torch.testing.assert_close(after, before, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(moved.means, to_world(mix.means, origin, rot), atol=1e-12)
    tril = moved.future_scale_tril
    assert np.allclose(tril, np.tril(tril))  # refactored: a Cholesky factor again


def test_the_heading_frame_predicts_alike_however_the_scene_is_placed(heading_expert):
    Y = walkers(20, 5)
    R, shift = rotation(1.1), np.array([7.0, -3.0])
    moved = Y @ R.T + shift
    a = heading_expert.posterior(Y, ANCHOR)
    b = heading_expert.posterior(moved, ANCHOR)
    np.testing.assert_allclose(b.means, a.means @ R.T + shift, atol=1e-8)
    np.testing.assert_allclose(b.log_weights, a.log_weights, atol=1e-9)
    np.testing.assert_allclose(b.covs, R @ a.covs @ R.T, atol=1e-9)


def test_the_frame_is_chosen_by_how_well_it_predicts_the_validation_tracks():
    # every walker heads north after the anchor: the world's axes tell that, the
    # heading frame cannot, so validation must keep the world's axes
    X, V = walkers(400, 6, turn_north=True), walkers(150, 7, turn_north=True)
    fitted = AgentCentric(NaiveGMM(n_components=2, covariance="full", basis="none",
                                   pooling="none", random_state=0), anchor=ANCHOR).fit(
        X, [()] * len(X), X_val=V, words_val=[()] * len(V), horizons_val=[ANCHOR])
    assert fitted.frame_ == "world" and fitted.frame_source_ == "validation"
    assert fitted.frame_scores_["world"] > fitted.frame_scores_["heading"]
    # without validation tracks nothing is chosen: the heading frame, said so
    plain = AgentCentric(NaiveGMM(n_components=2, covariance="full", basis="none",
                                  pooling="none", random_state=0), anchor=ANCHOR).fit(
        X, [()] * len(X))
    assert (plain.frame_, plain.frame_source_) == ("heading", "default")


def test_a_query_must_observe_the_frames_points(heading_expert):
    with pytest.raises(DataError, match=f"observe at least {ANCHOR}; got t_obs=3"):
        heading_expert.posterior(walkers(2, 8), 3)
    with pytest.raises(DataError, match="tracks of shape"):
        heading_expert.posterior(walkers(2, 8)[:, :2], ANCHOR)


def test_the_naive_twin_is_the_shared_fit_in_the_same_frame():
    X = walkers(300, 9)
    words = [(1,) if x[-1, 0] > x[0, 0] else (-1,) for x in X]
    ours = AgentCentric(AdaptedGMM(NaiveGMM(covariance="full", basis="none", pooling="none",
                                            random_state=0), n_components=2,
                                   relevance=10.0, covariance_relevance=float("inf")),
                        anchor=ANCHOR, frame="heading").fit(X, words)
    twin = ours.naive_twin()
    assert isinstance(twin.expert_, NaiveGMM) and twin.frame_ == "heading"
    Y = walkers(5, 10)
    shared = twin.posterior(Y, ANCHOR)
    origin, rot = agent_frame(Y, ANCHOR, True)
    direct = ours.expert_.shared_.posterior(to_frame(Y, origin, rot), ANCHOR).moved(origin, rot)
    np.testing.assert_allclose(shared.means, direct.means, atol=1e-12)
