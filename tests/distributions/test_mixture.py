"""TrajectoryMixture: torch distributions and sampling agree with the arrays."""

from __future__ import annotations

import numpy as np
import torch
from scipy.stats import multivariate_normal

from topotorch.distributions import TrajectoryMixture


def make(seed=0, b=2, k=3, t=4):
    rng = np.random.default_rng(seed)
    lw = rng.normal(size=(b, k))
    lw -= np.logaddexp.reduce(lw, axis=1, keepdims=True)
    a = rng.normal(size=(b, k, t, 2, 2))
    covs = a @ np.swapaxes(a, -1, -2) + 0.2 * np.eye(2)
    return TrajectoryMixture(lw, rng.normal(size=(b, k, t, 2)), covs, np.arange(k) % 2, [(), (1,)])


def test_step_distribution_matches_scipy():
    mix = make()
    x = np.random.default_rng(1).normal(size=(2, 4, 2))
    got = mix.step_distribution().log_prob(torch.as_tensor(x)).numpy()
    want = np.zeros((2, 4))
    for b in range(2):
        for s in range(4):
            dens = [
                np.exp(mix.log_weights[b, k])
                * multivariate_normal(mix.means[b, k, s], mix.covs[b, k, s]).pdf(x[b, s])
                for k in range(3)
            ]
            want[b, s] = np.log(sum(dens))
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_class_log_probs_sum_component_weights():
    mix = make()
    cls = mix.class_log_probs()
    np.testing.assert_allclose(np.logaddexp.reduce(cls, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(cls[:, 1], mix.log_weights[:, 1], atol=1e-12)


def test_sample_is_seeded_and_follows_the_weights():
    mix = make()
    mix.log_weights[:] = np.log([[1.0, 1e-300, 1e-300]] * 2)
    s1, s2 = mix.sample(2000, seed=3), mix.sample(2000, seed=3)
    np.testing.assert_array_equal(s1, s2)
    assert s1.shape == (2000, 2, 4, 2)
    np.testing.assert_allclose(s1.mean(0), mix.means[:, 0], atol=0.15)
