"""The Gaussian mixtures' conditioning: one horizon alone gives what all horizons give."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info

from topotorch.data.toy import make_toy_dataset
from topotorch.lowlevel.gmm import ClassGMM


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(200, seed=0)


@pytest.fixture(scope="module")
def fitted(toy):
    # the paper's structure: fixed counts, full covariances, no basis (quick to fit)
    return ClassGMM(n_components=2, allocation="fixed", covariance="full", basis="none",
                    random_state=0).fit(toy.train.trajectories, toy.train.words)


def test_one_horizon_posterior_equals_the_all_horizon_grid(fitted, toy):
    Y = toy.test.trajectories[:4]
    n_steps = fitted.n_steps_
    hs = list(range(n_steps + 1))
    grid = fitted.posterior_grid(Y, hs)
    for t in (0, 1, 2, n_steps // 3, n_steps - 1, n_steps):
        # only the observed prefix is given: the one-horizon path never sees the rest
        mix = fitted.posterior(Y[:, :t], t)
        np.testing.assert_allclose(mix.log_weights, grid.log_weights[:, t], rtol=0, atol=1e-10)
        np.testing.assert_allclose(mix.means, grid.means[:, t], rtol=0, atol=1e-10)
        np.testing.assert_allclose(mix.covs, np.broadcast_to(grid.covs[:, t], mix.covs.shape),
                                   rtol=0, atol=1e-10)


def test_horizons_in_any_order_give_the_grid_of_every_horizon(fitted, toy):
    Y = toy.test.trajectories[:3]
    n_steps = fitted.n_steps_
    every = fitted.posterior_grid(Y, list(range(n_steps + 1)))
    some = [n_steps, 3, 0, 17, 3]  # unsorted, repeated: each step is added once
    grid = fitted.posterior_grid(Y, some)
    for j, t in enumerate(some):
        np.testing.assert_allclose(grid.log_weights[:, j], every.log_weights[:, t], atol=1e-10)
        np.testing.assert_allclose(grid.means[:, j], every.means[:, t], rtol=0, atol=1e-10)
        np.testing.assert_allclose(grid.covs[:, j], every.covs[:, t], rtol=0, atol=1e-10)


def _blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_conditioning_leaves_the_callers_thread_counts_as_they_were(fitted, toy):
    before_torch, before_blas = torch.get_num_threads(), _blas_threads()
    torch.set_num_threads(2)
    try:
        fitted.posterior(toy.test.trajectories[:2, :5], 5)
        log_w, _, per_horizon = fitted.iter_posterior_grid(toy.test.trajectories[:2], [1, 9])
        for _ in per_horizon:  # between horizons the caller's own code runs
            assert torch.get_num_threads() == 2
        assert _blas_threads() == before_blas
    finally:
        torch.set_num_threads(before_torch)
