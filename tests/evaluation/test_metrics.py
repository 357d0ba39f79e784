"""Each metric alone, on cases small enough to compute by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topotorch.distributions import TrajectoryMixture
from topotorch.evaluation.metrics import (
    LOG_FLOOR,
    ade,
    amd,
    amd_sqrt,
    fde,
    kld,
    min_ade_k,
    min_fde_k,
    nll,
)


def mixture(weights, offsets, covs=None, t=2):
    """One query; component k's mean is offsets[k] at every step (truth is 0)."""
    w = np.asarray(weights, dtype=np.float64)
    k = len(w)
    means = np.broadcast_to(np.asarray(offsets, float)[:, None, :], (k, t, 2)).copy()
    if covs is None:
        covs = np.broadcast_to(np.eye(2), (k, t, 2, 2)).copy()
    with np.errstate(divide="ignore"):
        lw = np.log(w)
    return TrajectoryMixture(lw[None], means[None], np.asarray(covs)[None], np.zeros(k, int))


TRUTH = np.zeros((1, 2, 2))


def test_ade_and_fde_use_the_highest_weight_component():
    mix = mixture([0.6, 0.4], [(3.0, 4.0), (0.0, 0.0)])
    assert ade(TRUTH, mix) == pytest.approx([5.0])
    assert fde(TRUTH, mix) == pytest.approx([5.0])
    # different errors per step: ADE averages, FDE takes the last
    mix.means[0, 0, 1] = (0.0, 1.0)
    assert ade(TRUTH, mix) == pytest.approx([3.0])
    assert fde(TRUTH, mix) == pytest.approx([1.0])


def test_amd_squared_and_square_root_forms():
    mix = mixture([0.25, 0.75], [(1.0, 0.0), (2.0, 0.0)])
    assert amd(TRUTH, mix) == pytest.approx([0.25 * 1 + 0.75 * 4])
    assert amd_sqrt(TRUTH, mix) == pytest.approx([0.25 * 1 + 0.75 * 2])


def test_amd_uses_each_steps_covariance_block():
    covs = np.broadcast_to(np.array([[2.0, 1.0], [1.0, 2.0]]), (1, 2, 2, 2))
    mix = mixture([1.0], [(1.0, 1.0)], covs=covs)
    # (1, 1) [[2, 1], [1, 2]]^-1 (1, 1)^T = 2/3
    assert amd(TRUTH, mix) == pytest.approx([2.0 / 3.0])
    covs = np.broadcast_to(np.diag([4.0, 1.0]), (1, 2, 2, 2))
    assert amd(TRUTH, mixture([1.0], [(2.0, 0.0)], covs=covs)) == pytest.approx([1.0])


def test_zero_weight_components_add_nothing():
    mix = mixture([1.0, 0.0], [(1.0, 0.0), (1e6, 0.0)])
    assert amd(TRUTH, mix) == pytest.approx([1.0])
    assert nll(TRUTH, mix) == pytest.approx(nll(TRUTH, mixture([1.0], [(1.0, 0.0)])))
    assert np.isfinite(nll(TRUTH, mix)).all()


def test_nll_of_a_standard_gaussian_at_its_mean():
    mix = mixture([1.0], [(0.0, 0.0)])
    assert nll(TRUTH, mix) == pytest.approx([math.log(2 * math.pi)])
    # two identical components: the same density
    assert nll(TRUTH, mixture([0.5, 0.5], [(0, 0), (0, 0)])) == pytest.approx(
        [math.log(2 * math.pi)]
    )
    # offset (1, 0): adds half the squared distance
    assert nll(TRUTH, mixture([1.0], [(1.0, 0.0)])) == pytest.approx(
        [math.log(2 * math.pi) + 0.5]
    )


def test_kld_hand_values():
    lw = np.log([[0.5, 0.5]])
    assert kld(lw, lw) == pytest.approx([0.0])
    with np.errstate(divide="ignore"):
        full = np.log([[1.0, 0.0]])
    assert kld(full, lw) == pytest.approx([math.log(2.0)])
    # a component ruled out by the prefix: finite, at the documented floor
    with np.errstate(divide="ignore"):
        obs = np.log([[0.0, 1.0]])
    assert kld(full, obs) == pytest.approx([-LOG_FLOOR])


def test_min_ade_and_min_fde_over_the_top_k():
    # weights order: comp 0 (far), comp 2 (near), comp 1 (nearest but low weight)
    mix = mixture([0.5, 0.1, 0.4], [(10.0, 0.0), (0.0, 1.0), (0.0, 2.0)])
    assert min_ade_k(TRUTH, mix, k=1) == pytest.approx(ade(TRUTH, mix))
    assert min_ade_k(TRUTH, mix, k=2) == pytest.approx([2.0])
    assert min_ade_k(TRUTH, mix, k=3) == pytest.approx([1.0])
    assert min_fde_k(TRUTH, mix, k=3) == pytest.approx([1.0])
    # a zero-weight component never counts, even when k covers it
    with np.errstate(divide="ignore"):
        mix.log_weights[0, 1] = -np.inf
    assert min_ade_k(TRUTH, mix, k=3) == pytest.approx([2.0])


def test_metrics_broadcast_over_leading_axes():
    rng = np.random.default_rng(0)
    b, h, k, t = 3, 4, 5, 6
    lw = rng.normal(size=(b, h, k))
    lw -= np.logaddexp.reduce(lw, axis=-1, keepdims=True)
    means = rng.normal(size=(b, h, k, t, 2))
    a = rng.normal(size=(k, t, 2, 2))
    covs = (a @ np.swapaxes(a, -1, -2) + 0.1 * np.eye(2))[None, None]
    truth = rng.normal(size=(b, 1, t, 2))

    grid = TrajectoryMixture(lw, means, covs, np.zeros(k, int))
    for fn in (ade, fde, amd, amd_sqrt, nll):
        out = fn(truth, grid)
        assert out.shape == (b, h)
        one = TrajectoryMixture(
            lw[1, 2][None], means[1, 2][None], covs[0, 0][None], np.zeros(k, int)
        )
        assert out[1, 2] == pytest.approx(fn(truth[1], one)[0], rel=1e-12)


# --- the field's protocol, best-of-N and topology metrics ------------------------------
def test_future_only_ade_and_fde_equal_a_direct_computation():
    from topotorch.evaluation.metrics import step_mask

    rng = np.random.default_rng(0)
    t, t_obs = 6, 2
    truth = rng.normal(size=(1, t, 2))
    means = rng.normal(size=(1, 1, t, 2))
    mix = TrajectoryMixture(np.zeros((1, 1)), means, np.broadcast_to(np.eye(2), (1, 1, t, 2, 2)),
                            np.zeros(1, int))
    future = step_mask(t, t_obs, future_only=True)
    assert future.tolist() == [False, False, True, True, True, True]
    dist = np.linalg.norm(truth[0] - means[0, 0], axis=-1)
    assert ade(truth, mix, future) == pytest.approx([dist[2:].mean()])
    assert fde(truth, mix, future) == pytest.approx([dist[-1]])
    # held steps (a track that ended at step 4) are never scored
    valid = np.array([[True] * 4 + [False] * 2])
    mask = step_mask(t, t_obs, valid, future_only=True)
    assert ade(truth, mix, mask) == pytest.approx([dist[2:4].mean()])
    assert fde(truth, mix, mask) == pytest.approx([dist[3]])
    # nothing left to score: NaN, which summaries leave out
    assert np.isnan(ade(truth, mix, step_mask(t, 6, valid, future_only=True)))
    # NLL over the same steps: the mean of the per-step values
    per_step = 0.5 * ((truth[0] - means[0, 0]) ** 2).sum(-1) + math.log(2 * math.pi)
    assert nll(truth, mix, future) == pytest.approx([per_step[2:].mean()])


def test_best_of_n_takes_the_closest_sample():
    from topotorch.evaluation.metrics import min_ade_n, min_fde_n

    truth = np.zeros((1, 3, 2))
    samples = np.zeros((3, 1, 3, 2))
    samples[0, 0, :, 0] = [3.0, 3.0, 3.0]
    samples[1, 0, :, 0] = [1.0, 2.0, 0.0]  # best on average, exact at the end
    samples[2, 0, :, 0] = [2.0, 2.0, 2.0]
    assert min_ade_n(truth, samples) == pytest.approx([1.0])
    assert min_fde_n(truth, samples) == pytest.approx([0.0])
    steps = np.array([False, True, True])
    assert min_ade_n(truth, samples, steps) == pytest.approx([1.0])


def _box_scene():
    from topotorch.topology.scene import Obstacle, Scene

    box = np.array([[4.0, 4.0], [6.0, 4.0], [6.0, 6.0], [4.0, 6.0]])
    return Scene(boundary=np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]),
                 obstacles=[Obstacle(polygon=box)])


def test_obstacle_cut_on_hand_made_paths():
    from topotorch.evaluation.metrics import cuts_obstacle

    scene = _box_scene()
    around = np.array([[1.0, 5.0], [1.0, 8.0], [9.0, 8.0], [9.0, 5.0]])  # goes round
    through = np.array([[1.0, 5.0], [3.0, 5.0], [7.0, 5.0], [9.0, 5.0]])  # jumps across
    inside = np.array([[1.0, 5.0], [3.0, 5.0], [5.0, 5.0], [9.0, 5.0]])  # a point inside
    corner = np.array([[1.0, 1.0], [3.0, 3.0], [7.0, 7.0], [9.0, 9.0]])  # the diagonal
    paths = np.stack([around, through, inside, corner])
    assert cuts_obstacle(paths, scene).tolist() == [False, True, True, True]
    # only the scored (future) part counts, with the step into it: leaving the box from
    # step 2 to step 3 still crosses its edge
    late = np.array([False, False, False, True])
    assert cuts_obstacle(paths, scene, late).tolist() == [False, False, True, False]
    from_two = np.array([False, False, True, True])
    assert cuts_obstacle(paths, scene, from_two).tolist() == [False, True, True, True]
    # samples axis in front
    assert cuts_obstacle(np.stack([paths, paths[::-1]]), scene).shape == (2, 4)


def test_class_accuracy_on_hand_made_paths():
    from topotorch.evaluation.metrics import class_accuracy
    from topotorch.topology import signature

    scene = _box_scene()
    above = np.array([[1.0, 8.0], [5.0, 8.0], [9.0, 8.0]])
    below = np.array([[1.0, 2.0], [5.0, 2.0], [9.0, 2.0]])
    w_above, w_below = signature(above, scene), signature(below, scene)
    assert w_above != w_below
    got = class_accuracy(np.stack([above, below]), [w_above, w_above], scene)
    assert got.tolist() == [True, False]
    samples = np.stack([np.stack([above, below]), np.stack([below, below])])
    assert class_accuracy(samples, [w_above, w_below], scene).tolist() == [
        [True, True], [False, True]]
