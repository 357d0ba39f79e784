"""Coverage of the central regions and the energy score, on cases whose answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topotorch.distributions import TrajectoryMixture
from topotorch.evaluation.driver import mixture_metrics
from topotorch.evaluation.metrics import coverage, energy_score, region_mass

COV = np.array([[2.0, 0.6], [0.6, 0.5]])
MEAN = np.array([1.0, -2.0])


def gaussian_mixture(weights, means, covs):
    """One step's mixture, broadcast over queries: (1, K) weights, (1, K, 1, 2) means."""
    w = np.asarray(weights, dtype=np.float64)
    k = len(w)
    return TrajectoryMixture(np.log(w)[None], np.asarray(means, float)[None, :, None, :],
                             np.asarray(covs, float)[None, :, None], np.full(k, -1))


def draw(weights, means, covs, n, seed):
    """n points (n, 1, 2) drawn from the mixture itself."""
    rng = np.random.default_rng(seed)
    comp = rng.choice(len(weights), size=n, p=weights)
    chol = np.linalg.cholesky(np.asarray(covs))
    z = rng.standard_normal((n, 2))
    return (np.asarray(means)[comp] + np.einsum("nij,nj->ni", chol[comp], z))[:, None, :]


def binomial_tolerance(p: float, n: int, sd: float = 4.0) -> float:
    return sd * math.sqrt(p * (1.0 - p) / n)


@pytest.mark.parametrize("level", [0.5, 0.9])
def test_points_drawn_from_a_gaussian_are_covered_at_its_level(level):
    n = 4000
    y = draw([1.0], [MEAN], [COV], n, seed=1)
    got = coverage(y, gaussian_mixture([1.0], [MEAN], [COV]), level).mean()
    assert abs(got - level) <= binomial_tolerance(level, n)


@pytest.mark.parametrize("level", [0.5, 0.9])
def test_points_drawn_from_a_mixture_are_covered_at_its_level(level):
    # three overlapping components: the Monte Carlo part decides many points
    w = [0.5, 0.3, 0.2]
    means = [[0.0, 0.0], [1.5, 0.5], [-1.0, 2.0]]
    covs = [COV, np.eye(2), [[0.3, -0.1], [-0.1, 0.8]]]
    n = 4000
    y = draw(w, means, covs, n, seed=2)
    got = coverage(y, gaussian_mixture(w, means, covs), level, seed=3).mean()
    assert abs(got - level) <= binomial_tolerance(level, n)


def test_one_component_mass_is_the_closed_form():
    y = draw([1.0], [MEAN], [COV], 200, seed=4)
    d = (y[:, 0] - MEAN) @ np.linalg.inv(np.linalg.cholesky(COV)).T
    want = 1.0 - np.exp(-0.5 * (d**2).sum(-1))
    got = region_mass(y, gaussian_mixture([1.0], [MEAN], [COV]))[:, 0]
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_two_identical_components_agree_with_the_closed_form():
    n_points, n_draws = 300, 4096
    y = draw([1.0], [MEAN], [COV], n_points, seed=5)
    d = (y[:, 0] - MEAN) @ np.linalg.inv(np.linalg.cholesky(COV)).T
    want = 1.0 - np.exp(-0.5 * (d**2).sum(-1))
    twice = gaussian_mixture([0.5, 0.5], [MEAN, MEAN], [COV, COV])
    got = region_mass(y, twice, n_draws=n_draws, seed=6)[:, 0]
    # each estimate's standard error is at most 1 / (2 sqrt(n_draws))
    se = 0.5 / math.sqrt(n_draws)
    assert np.abs(got - want).max() <= 5 * se
    assert abs((got - want).mean()) <= 5 * se / math.sqrt(n_points)
    assert np.isfinite(got).all() and (got >= 0).all() and (got <= 1).all()


@pytest.mark.parametrize("mixture", [
    gaussian_mixture([1.0], [MEAN], [COV]),
    gaussian_mixture([0.5, 0.5], [MEAN, MEAN], [COV, COV]),
])
def test_the_mean_is_covered_at_every_level_and_a_far_point_never(mixture):
    at_mean = MEAN[None, None, :]
    far = (MEAN + 40.0)[None, None, :]
    for level in (0.01, 0.5, 0.9, 0.99):
        assert coverage(at_mean, mixture, level)[0] == 1.0
        assert coverage(far, mixture, level)[0] == 0.0
    assert region_mass(at_mean, mixture)[0, 0] == 0.0
    assert region_mass(far, mixture)[0, 0] == 1.0


def test_coverage_is_seeded_and_per_query():
    w = [0.6, 0.4]
    means = [[0.0, 0.0], [1.0, 0.3]]
    covs = [COV, np.eye(2)]
    y = draw(w, means, covs, 50, seed=7)
    mix = gaussian_mixture(w, means, covs)
    a = region_mass(y, mix, seed=1)
    np.testing.assert_array_equal(a, region_mass(y, mix, seed=1))
    assert not np.array_equal(a, region_mass(y, mix, seed=2))


def test_a_points_draws_do_not_depend_on_the_other_points_scored():
    # two overlapping components over 4 steps: the Monte Carlo part decides each point
    w = np.array([0.6, 0.4])
    means = np.stack([np.zeros((4, 2)), np.full((4, 2), 0.8)])[None]  # (1, 2, 4, 2)
    covs = np.broadcast_to(np.stack([COV, np.eye(2)])[:, None], (2, 4, 2, 2))[None]
    mix = TrajectoryMixture(np.log(w)[None], means, covs.copy(), np.full(2, -1))
    y = draw(list(w), [[0.0, 0.0], [0.8, 0.8]], [COV, np.eye(2)], 4, seed=8)[:, 0][None]
    every = region_mass(y, mix, seed=3)
    for keep in ([True, False, True, False], [False, False, False, True]):
        steps = np.array([keep])
        some = region_mass(y, mix, steps=steps, seed=3)
        np.testing.assert_array_equal(some[steps], every[steps])
        assert np.isnan(some[~steps]).all()


def test_components_of_negligible_weight_are_left_out_without_moving_the_mass():
    w = np.array([0.5, 0.3, 0.2])
    means = [[0.0, 0.0], [1.5, 0.5], [-1.0, 2.0]]
    covs = [COV, np.eye(2), [[0.3, -0.1], [-0.1, 0.8]]]
    y = draw(list(w), means, covs, 300, seed=10)
    base = region_mass(y, gaussian_mixture(w, means, covs), seed=4)
    # the same mixture with two components of weight 1e-40 of the others' inserted among
    # them (far away, and narrow at the points themselves): neither may move the mass
    far, narrow = [60.0, -60.0], y[0, 0]
    heavy = np.r_[w[0], 1e-40, w[1], 1e-40, w[2]]
    more = gaussian_mixture(heavy / heavy.sum(), [means[0], far, means[1], narrow, means[2]],
                            [covs[0], np.eye(2), covs[1], 1e-6 * np.eye(2), covs[2]])
    got = region_mass(y, more, seed=4)
    np.testing.assert_allclose(got, base, rtol=0, atol=1e-12)


def test_coverage_honours_the_steps_scored():
    y = np.stack([MEAN, MEAN + 40.0, MEAN])[None]  # (1, 3, 2): covered, missed, covered
    mix = TrajectoryMixture(np.zeros((1, 1)), np.broadcast_to(MEAN, (1, 1, 3, 2)).copy(),
                            np.broadcast_to(COV, (1, 1, 3, 2, 2)).copy(), np.full(1, -1))
    assert coverage(y, mix, 0.9)[0] == pytest.approx(2 / 3)
    assert coverage(y, mix, 0.9, steps=np.array([[True, False, True]]))[0] == 1.0
    assert np.isnan(coverage(y, mix, 0.9, steps=np.zeros((1, 3), bool))[0])
    with pytest.raises(ValueError, match="coverage level"):
        coverage(y, mix, 1.0)


def test_energy_score_equals_a_direct_computation():
    rng = np.random.default_rng(8)
    m, b, t = 7, 3, 5
    samples = rng.normal(size=(m, b, t, 2)) * 3.0 + 10.0
    truth = rng.normal(size=(b, t, 2)) + 10.0
    steps = np.ones((b, t), bool)
    steps[:, :2] = False  # observed
    steps[1, 4] = False  # held after the track ended
    got = energy_score(truth, samples, steps)
    for q in range(b):
        x = samples[:, q][:, steps[q]].reshape(m, -1)
        y = truth[q][steps[q]].reshape(-1)
        first = np.mean([np.linalg.norm(x[i] - y) for i in range(m)])
        second = sum(np.linalg.norm(x[i] - x[j]) for i in range(m) for j in range(m))
        assert got[q] == pytest.approx(first - second / (2 * m * m), rel=1e-12)
    assert (got >= 0).all()
    assert np.isnan(energy_score(truth, samples, np.zeros((b, t), bool))).all()
    assert np.isnan(energy_score(truth, samples[:1], steps)).all()


def test_the_driver_scores_coverage_always_and_the_energy_score_from_two_samples():
    rng = np.random.default_rng(9)
    b, k, t = 4, 2, 6
    means = rng.normal(size=(b, k, t, 2))
    covs = np.broadcast_to(np.eye(2) * 0.5, (b, k, t, 2, 2)).copy()
    mix = TrajectoryMixture(np.log(np.full((b, k), 0.5)), means, covs, np.full(k, -1), t_obs=2)
    y = means[:, 0] + rng.normal(size=(b, t, 2)) * 0.3
    one = mixture_metrics(y, None, None, 2, mix, mix.log_weights, n_samples=1)
    assert "min_ade_n" in one and "energy_score" not in one
    two = mixture_metrics(y, None, None, 2, mix, mix.log_weights, n_samples=5)
    assert np.isfinite(two["energy_score"]).all()
    for name in ("coverage_50", "coverage_90"):
        assert ((two[name] >= 0) & (two[name] <= 1)).all()
        np.testing.assert_array_equal(two[name], one[name])  # not moved by the samples
    # the future steps only, whatever the protocol: the same under both
    paper = mixture_metrics(y, None, None, 2, mix, mix.log_weights, protocol="paper")
    future = mixture_metrics(y, None, None, 2, mix, mix.log_weights, protocol="future")
    np.testing.assert_array_equal(paper["coverage_90"], future["coverage_90"])
    assert (two["coverage_90"] >= two["coverage_50"]).all()


@pytest.mark.parametrize("name", ["ConstantVelocity", "LinearExtrapolation"])
def test_the_one_component_baselines_get_coverage_and_the_energy_score(name):
    from topotorch import lowlevel
    from topotorch.data.toy import make_toy_dataset
    from topotorch.evaluation.driver import horizon_metrics

    data = make_toy_dataset(120, seed=0, n_steps=20)
    expert = getattr(lowlevel, name)().fit(data.train.trajectories, data.train.words)
    res = horizon_metrics(expert, data.test.trajectories, [5, 10, 15], n_samples=8)
    for metric in ("coverage_50", "coverage_90", "energy_score"):
        assert np.isfinite(res[metric]).all(), metric
    assert (res["coverage_90"] >= res["coverage_50"]).all()


def test_the_drivers_metrics_leave_out_zero_weight_components_and_agree_with_each_metric():
    """The driver takes each query's components of positive weight only (most, after a
    few observed steps): its numbers are every metric's own over all K components."""
    from topotorch.evaluation.metrics import amd, fde, min_ade_k, nll, step_mask

    rng = np.random.default_rng(11)
    b, k, t = 4, 7, 6
    lw = rng.normal(size=(b, k))
    lw[0, [1, 4, 5]] = -800.0  # weight exactly 0 in float64, yet finite
    lw[1, :5] = -np.inf  # two components left: fewer than the top-k's 5
    lw -= np.logaddexp.reduce(lw, axis=-1, keepdims=True)
    means = rng.normal(scale=2.0, size=(b, k, t, 2))
    a = rng.normal(size=(k, t, 2, 2))
    covs = a @ np.swapaxes(a, -1, -2) + 0.2 * np.eye(2)
    mix = TrajectoryMixture(lw, means, covs, np.full(k, -1))
    y = rng.normal(scale=2.0, size=(b, t, 2))
    got = mixture_metrics(y, None, None, 2, mix, lw)
    np.testing.assert_allclose(got["fde"], fde(y, mix), rtol=1e-12)
    np.testing.assert_allclose(got["min_ade_k"], min_ade_k(y, mix, 5), rtol=1e-12)
    np.testing.assert_allclose(got["amd"], amd(y, mix), rtol=1e-12)
    np.testing.assert_allclose(got["nll"], nll(y, mix), rtol=1e-12)
    future = step_mask(t, 2, np.ones((b, t), bool), future_only=True)
    for name, level in (("coverage_50", 0.5), ("coverage_90", 0.9)):
        np.testing.assert_array_equal(got[name], coverage(y, mix, level, steps=future,
                                                          seed=0))
