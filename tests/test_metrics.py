"""Each metric alone, on cases small enough to compute by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topotorch.lowlevel.mixture import TrajectoryMixture
from topotorch.metrics import (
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
