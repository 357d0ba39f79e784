"""The sampler: sample_mixture, TrajectoryMixture.sample and to_distribution."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from topotorch.distributions import TrajectoryMixture, sample_mixture
from topotorch.errors import ConfigError, DataError


def random_mixture(seed=0, b=2, k=3, t=5, t_obs=2, per_query=False):
    rng = np.random.default_rng(seed)
    lw = rng.normal(size=(b, k))
    lw -= logsumexp(lw, axis=1, keepdims=True)
    means = rng.normal(size=(b, k, t, 2))
    a = rng.normal(size=(b, k, t, 2, 2))
    covs = a @ np.swapaxes(a, -1, -2) + 0.2 * np.eye(2)
    du = 2 * (t - t_obs)
    lead = b if per_query else 1
    m = rng.normal(size=(lead, k, du, du))
    fac = np.linalg.cholesky(m @ np.swapaxes(m, -1, -2) + 0.5 * np.eye(du))
    return TrajectoryMixture(lw, means, covs, np.zeros(k, int), [()], t_obs, fac)


# -- the sampler ---------------------------------------------------------------------------


@pytest.mark.parametrize("per_query", [False, True])
def test_sample_covariance_matches_the_factor(per_query):
    mix = random_mixture(seed=1, per_query=per_query)
    mix.log_weights[:] = [[0.0, -np.inf, -np.inf], [-np.inf, -np.inf, 0.0]]
    n = 40_000
    s = mix.sample(n, seed=5)
    assert s.shape == (n, 2, 5, 2)
    for b, c in ((0, 0), (1, 2)):
        # observed steps are exactly the component mean
        np.testing.assert_array_equal(s[:, b, :2], np.broadcast_to(mix.means[b, c, :2], (n, 2, 2)))
        fut = s[:, b, 2:].reshape(n, -1)
        lt = mix.future_scale_tril[b if per_query else 0, c]
        want = lt @ lt.T
        got = np.cov(fut, rowvar=False)
        se = np.sqrt((np.outer(np.diag(want), np.diag(want)) + want**2) / n)
        assert np.all(np.abs(got - want) < 5 * se), np.max(np.abs(got - want) / se)
        se_mean = np.sqrt(np.diag(want) / n)
        assert np.all(np.abs(fut.mean(0) - mix.means[b, c, 2:].reshape(-1)) < 5 * se_mean)


def test_zero_weight_components_are_never_drawn():
    mix = random_mixture(seed=2, b=3, k=3)
    mix.means[:, 1] += 1000.0  # component 1 is recognisable from its observed steps
    mix.log_weights[:] = [np.log(0.5), -np.inf, np.log(0.5)]
    s = mix.sample(5000, seed=0)
    for b in range(3):
        obs = s[:, b, : mix.t_obs]
        is0 = np.all(obs == mix.means[b, 0, : mix.t_obs], axis=(1, 2))
        is2 = np.all(obs == mix.means[b, 2, : mix.t_obs], axis=(1, 2))
        assert np.all(is0 | is2)
        assert 2200 < is0.sum() < 2800
    assert np.abs(s).max() < 500


def test_shared_and_per_query_factors_give_the_same_draws():
    mix = random_mixture(seed=3, b=4)
    wide = dataclasses.replace(
        mix, future_scale_tril=np.repeat(mix.future_scale_tril, mix.batch_size, axis=0)
    )
    np.testing.assert_allclose(wide.sample(300, seed=9), mix.sample(300, seed=9), atol=1e-12)


def test_seed_and_generator_are_repeatable():
    mix = random_mixture(seed=4)
    a = mix.sample(50, generator=torch.Generator().manual_seed(11))
    b = mix.sample(50, seed=11)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, mix.sample(50, seed=12))
    direct = sample_mixture(
        mix.log_weights, mix.means, mix.future_scale_tril, mix.covs, mix.t_obs, 50, seed=11
    )
    np.testing.assert_array_equal(direct, a)


def test_without_a_factor_steps_are_drawn_from_their_blocks():
    mix = dataclasses.replace(random_mixture(seed=5), future_scale_tril=None)
    mix.log_weights[:] = [[0.0, -np.inf, -np.inf]] * 2
    n = 40_000
    s = mix.sample(n, seed=1)
    np.testing.assert_array_equal(s[:, 0, :2], np.broadcast_to(mix.means[0, 0, :2], (n, 2, 2)))
    for step in (2, 4):
        got = np.cov(s[:, 0, step], rowvar=False)
        want = mix.covs[0, 0, step]
        se = np.sqrt((np.outer(np.diag(want), np.diag(want)) + want**2) / n)
        assert np.all(np.abs(got - want) < 5 * se)
    # steps independent within a component
    cross = np.cov(s[:, 0, 2, 0], s[:, 0, 3, 0])[0, 1]
    assert abs(cross) < 5 * np.sqrt(mix.covs[0, 0, 2, 0, 0] * mix.covs[0, 0, 3, 0, 0] / n)
    # t_obs = None draws every step (the old behaviour)
    s_all = dataclasses.replace(mix, t_obs=None).sample(10, seed=1)
    assert not np.any(s_all[:, 0, 0] == mix.means[0, 0, 0])


def test_to_distribution_is_the_flattened_future_mixture():
    mix = random_mixture(seed=6, per_query=True)
    dist = mix.to_distribution()
    du = 2 * (mix.n_steps - mix.t_obs)
    assert dist.event_shape == (du,)
    x = np.random.default_rng(0).normal(size=(2, mix.n_steps, 2))
    got = dist.log_prob(mix.flatten_future(x)).numpy()
    for b in range(2):
        terms = [
            mix.log_weights[b, c]
            + multivariate_normal(
                mix.means[b, c, mix.t_obs :].reshape(-1),
                mix.future_scale_tril[b, c] @ mix.future_scale_tril[b, c].T,
            ).logpdf(x[b, mix.t_obs :].reshape(-1))
            for c in range(mix.n_components)
        ]
        np.testing.assert_allclose(got[b], logsumexp(terms), rtol=1e-10)
    # without a factor: the old per-step independent form over (T, 2)
    old = dataclasses.replace(mix, future_scale_tril=None).to_distribution()
    assert old.event_shape == (mix.n_steps, 2)


def test_bad_sampler_input_is_explained():
    mix = random_mixture(seed=7)
    with pytest.raises(DataError, match="NaN"):
        sample_mixture(np.full((2, 3), np.nan), mix.means, None, mix.covs, 2, 5)
    with pytest.raises(DataError, match="future_scale_tril must have shape"):
        sample_mixture(mix.log_weights, mix.means, mix.future_scale_tril[:, :, 1:], None, 2, 5)
    with pytest.raises(DataError, match="needs t_obs"):
        TrajectoryMixture(mix.log_weights, mix.means, mix.covs, mix.component_class, [], None,
                          mix.future_scale_tril)
    with pytest.raises(DataError, match="t_obs must be in"):
        sample_mixture(mix.log_weights, mix.means, None, mix.covs, 9, 5)
    with pytest.raises(ConfigError, match="n must be >= 1"):
        mix.sample(0)
