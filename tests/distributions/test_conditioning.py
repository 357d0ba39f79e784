"""The conditioning algebra on its own: Gaussian components over flattened trajectories,
conditioned on a noisy observed prefix, against the dense conditional Gaussian."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import LinAlgError, solve_triangular
from scipy.stats import multivariate_normal

from topotorch.distributions import conditioning as gaussian
from topotorch.errors import ConfigError, DataError

T, NOISE = 5, 0.3
D = 2 * T


def components(k=3, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(k, D, D))
    covs = a @ np.swapaxes(a, 1, 2) / D + 0.05 * np.eye(D)
    return rng.normal(size=(k, D)), covs


def dense(mean, cov, y, t):
    """Log-likelihood of the first t noisy points, the conditional mean (the observed
    steps noise-free) and the conditional covariance, by dense solves."""
    o = 2 * t
    a = cov[:o, :o] + NOISE * np.eye(o)
    gain = np.linalg.solve(a, cov[:o, :]).T
    loglik = multivariate_normal(mean[:o], a).logpdf(y[:o]) if o else 0.0
    return loglik, mean + gain @ (y[:o] - mean[:o]), cov - gain @ cov[:o, :]


@pytest.mark.parametrize("groups", ["own", "shared"])
def test_every_horizon_equals_the_dense_conditional_gaussian(groups):
    means, covs = components()
    if groups == "shared":  # components 0 and 2 share one covariance, so one factor
        covs[2] = covs[0]
    chol = gaussian.noisy_cholesky(covs, NOISE)
    rows = gaussian.identical_factor_groups(chol)
    assert [list(r) for r in rows] == ([[0], [1], [2]] if groups == "own" else [[0, 2], [1]])
    y = np.random.default_rng(1).normal(scale=2.0, size=(4, D))
    horizons = np.array([5, 0, 2, 3])
    r, z = gaussian.whitened_residuals(y, means, chol, rows)
    logdet = gaussian.prefix_logdet_table(chol)
    loglik = gaussian.prefix_log_likelihoods(y, z, logdet, horizons)
    # the likelihoods alone, without the residuals: the same at the same horizons
    direct = gaussian.prefix_log_likelihoods_at(y, means, chol, rows, logdet, horizons)
    np.testing.assert_allclose(direct, loglik, rtol=0, atol=1e-9)
    table = gaussian.whitening_table(chol)
    steps = gaussian.step_covariance_table(chol, np.linalg.inv(chol), covs, NOISE)
    seen = []
    for j, got in gaussian.conditional_means(horizons, y, r, z, means, chol, table, NOISE):
        t = int(horizons[j])
        seen.append(t)
        for b in range(len(y)):
            for k in range(len(means)):
                ll, mu, cov = dense(means[k], covs[k], y[b], t)
                np.testing.assert_allclose(loglik[b, j, k], ll, rtol=0, atol=1e-9)
                np.testing.assert_allclose(got[b, k], mu, rtol=0, atol=1e-9)
                blocks = [cov[2 * s:2 * s + 2, 2 * s:2 * s + 2] for s in range(T)]
                np.testing.assert_allclose(steps[k, t], blocks, rtol=0, atol=1e-9)
        o = 2 * t
        factor = gaussian.future_scale_tril(chol, covs, t)
        for k in range(len(means)):
            cov = dense(means[k], covs[k], y[0], t)[2][o:, o:]
            np.testing.assert_allclose(factor[k] @ factor[k].T, cov, rtol=0, atol=1e-9)
    assert seen == [0, 2, 3, 5]  # in increasing horizon order


def test_whole_trajectories_score_as_the_dense_density():
    means, covs = components(k=2, seed=2)
    chol = gaussian.noisy_cholesky(covs, NOISE)
    x = np.random.default_rng(3).normal(size=(3, D))
    got = gaussian.trajectory_log_densities(x, means, chol,
                                            gaussian.prefix_logdet_table(chol)[:, -1])
    want = [[multivariate_normal(m, c + NOISE * np.eye(D)).logpdf(xi) for m, c in
             zip(means, covs, strict=True)] for xi in x]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_a_covariance_not_positive_definite_is_named():
    means, covs = components()
    covs[1] = -np.eye(D)
    with pytest.raises(ConfigError, match=r"^component 1: Sigma \+ sigma\^2 I is not positive"):
        gaussian.noisy_cholesky(covs, NOISE)


def test_a_query_too_far_to_condition_on_is_a_data_error_naming_it():
    means, covs = components()
    chol = gaussian.noisy_cholesky(covs, NOISE)
    y = np.zeros((3, D))
    y[1, 0] = 1e200
    r, z = gaussian.whitened_residuals(y, means, chol, gaussian.identical_factor_groups(chol))
    with pytest.raises(DataError, match=r"queries \[1\] are too far"):
        gaussian.prefix_log_likelihoods(y, z, gaussian.prefix_logdet_table(chol),
                                        np.array([T]))
    with pytest.raises(DataError, match=r"queries \[1\] are too far"):
        gaussian.prefix_log_likelihoods_at(y, means, chol, gaussian.identical_factor_groups(chol),
                                           gaussian.prefix_logdet_table(chol), np.array([T]))


@pytest.mark.parametrize("dy", [200, 120, 2])
def test_the_lower_solve_is_scipys_exactly(dy):
    """The per-component solve skips scipy's checks, not its arithmetic: the same LAPACK
    call, so the same bits, for a C- or Fortran-ordered factor and block, and the
    right-hand side left as it was."""
    rng = np.random.default_rng(dy)
    a = rng.normal(size=(200, 200))
    chol = np.linalg.cholesky(a @ a.T + 200 * np.eye(200))
    for factor in (chol[:dy, :dy], np.asfortranarray(chol[:dy, :dy])):
        for rhs in (rng.normal(size=(dy, 7)), np.ascontiguousarray(rng.normal(size=(7, dy))).T):
            before = rhs.copy()
            np.testing.assert_array_equal(
                gaussian.solve_lower(factor, rhs), solve_triangular(factor, rhs, lower=True))
            np.testing.assert_array_equal(rhs, before)


def test_a_singular_factor_is_refused_by_the_lower_solve():
    factor = np.tril(np.ones((3, 3)))
    factor[1, 1] = 0.0
    with pytest.raises(LinAlgError, match="singular matrix"):
        gaussian.solve_lower(factor, np.ones((3, 1)))
