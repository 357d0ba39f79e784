"""ConstantVelocity and LinearExtrapolation: exact extrapolation, random-walk scale by
maximum likelihood, masks."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.exceptions import NotFittedError

from topotorch.distributions import GridPosterior
from topotorch.errors import ConfigError, DataError
from topotorch.lowlevel.constant_velocity import ConstantVelocity, random_walk_scale_tril
from topotorch.lowlevel.linear import LinearExtrapolation

T = 30


def straight(n=20, t=T, seed=0):
    rng = np.random.default_rng(seed)
    start = rng.uniform(-5, 5, size=(n, 1, 2))
    vel = rng.uniform(-0.5, 0.5, size=(n, 1, 2))
    return start + np.arange(t)[None, :, None] * vel


def drifting_walk(n, t, q, seed):
    """Tracks x_s = x_0 + s v + W_s, W a random walk with N(0, q I) increments."""
    rng = np.random.default_rng(seed)
    vel = rng.uniform(-0.5, 0.5, size=(n, 1, 2))
    steps = vel + rng.normal(scale=np.sqrt(q), size=(n, t, 2))
    steps[:, 0] = rng.uniform(-5, 5, size=(n, 2))
    return np.cumsum(steps, axis=1)


def test_exact_on_straight_constant_speed_tracks():
    X = straight()
    model = ConstantVelocity().fit(X)
    assert model.scale_ == model.min_scale  # no residual at all
    assert model.n_components_ == 1 and model.classes_ == [] and model.n_steps_ == T
    for t_obs in (2, 3, 10, T - 1, T):
        mix = model.posterior(X, t_obs)
        assert mix.log_weights.shape == (len(X), 1) and np.all(mix.log_weights == 0)
        assert mix.component_class.tolist() == [-1] and mix.classes == []
        np.testing.assert_allclose(mix.means[:, 0], X, rtol=0, atol=1e-12)
        assert mix.t_obs == t_obs
        assert mix.future_scale_tril.shape == (1, 1, 2 * (T - t_obs), 2 * (T - t_obs))
    # one observed point: no velocity, it stays put
    mix = model.posterior(X, 1)
    np.testing.assert_array_equal(mix.means[:, 0, 1:], np.broadcast_to(X[:, :1], (20, T - 1, 2)))


def test_covariances_grow_linearly_and_match_the_factor():
    model = ConstantVelocity(obs_noise=0.05).fit(drifting_walk(50, T, 0.01, 0))
    mix = model.posterior(drifting_walk(3, T, 0.01, 1), 10)
    want_obs = np.broadcast_to(0.05 * np.eye(2), (3, 10, 2, 2))
    np.testing.assert_allclose(mix.covs[:, 0, :10], want_obs)
    h = np.arange(1, T - 10 + 1)
    np.testing.assert_allclose(mix.covs[0, 0, 10:, 0, 0], model.scale_ * h, rtol=1e-12)
    np.testing.assert_allclose(mix.covs[0, 0, 10:, 0, 1], 0.0)
    lt = mix.future_scale_tril[0, 0]
    hh = np.repeat(h, 2)
    same_axis = np.equal.outer(np.arange(len(hh)) % 2, np.arange(len(hh)) % 2)
    want = model.scale_ * np.minimum.outer(hh, hh) * same_axis
    np.testing.assert_allclose(lt @ lt.T, want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(random_walk_scale_tril(len(h), model.scale_), lt)


def test_samples_have_the_random_walk_covariance():
    model = ConstantVelocity().fit(drifting_walk(50, T, 0.02, 0))
    mix = model.posterior(drifting_walk(1, T, 0.02, 3), T - 6)
    n = 40_000
    s = mix.sample(n, seed=2)[:, 0]
    obs = np.broadcast_to(mix.means[0, 0, : T - 6], (n, T - 6, 2))
    np.testing.assert_array_equal(s[:, : T - 6], obs)
    fut = s[:, T - 6 :].reshape(n, -1)
    want = mix.future_scale_tril[0, 0] @ mix.future_scale_tril[0, 0].T
    got = np.cov(fut, rowvar=False)
    se = np.sqrt((np.outer(np.diag(want), np.diag(want)) + want**2) / n)
    assert np.all(np.abs(got - want) < 5 * se)


def test_fitted_scale_recovers_the_random_walk_noise():
    # The velocity estimate y[t-1] - y[t-2] carries one increment of the walk, so the
    # extrapolation residual's increments are W_s - W_{s-1} minus that one: variance 2 q
    # per coordinate. Maximum likelihood of the model recovers 2 q.
    q = 0.01
    model = ConstantVelocity(random_state=0).fit(drifting_walk(300, 60, q, 4))
    assert model.scale_ == pytest.approx(2 * q, rel=0.05)
    assert model.n_residuals_ > 300 * 8 * 10


@pytest.mark.parametrize("cls", [ConstantVelocity, LinearExtrapolation])
def test_fitted_scale_maximises_the_likelihood_of_the_prefixes(cls):
    # n_prefixes = T - 2: one stratum per observed count, so the fit scores every prefix
    # (2 to T - 1 points) of every track, whatever the seed
    X = drifting_walk(40, 20, 0.03, 5)
    model = cls(n_prefixes=18, random_state=1).fit(X)

    def loglik(scale):
        m = cls(n_prefixes=18, random_state=1).fit(X)
        m.scale_ = scale
        total = 0.0
        for t in range(2, 20):
            mix = m.posterior(X, t)
            lp = mix.to_distribution().log_prob(mix.flatten_future(X))
            assert lp.shape == (len(X),)
            total += float(lp.sum())
        return total

    best = loglik(model.scale_)
    assert best > loglik(model.scale_ * 0.95) and best > loglik(model.scale_ * 1.05)


def test_valid_mask_ignores_held_steps():
    X = straight(n=15)
    exit_at = np.random.default_rng(0).integers(8, T - 2, size=len(X))
    held = X.copy()
    valid = np.arange(T)[None, :] < exit_at[:, None]
    for i, e in enumerate(exit_at):
        held[i, e:] = held[i, e - 1]  # held at the exit point (fixed time base)
    assert ConstantVelocity().fit(held).scale_ > 1e-3  # the hold looks like noise
    assert ConstantVelocity().fit(held, valid=valid).scale_ == 1e-6  # ignored: exact again
    # whatever sits at invalid steps cannot change the fit
    walk = drifting_walk(30, T, 0.02, 6)
    junk = walk.copy()
    vmask = np.arange(T)[None, :] < np.random.default_rng(1).integers(5, T, size=30)[:, None]
    junk[~vmask] = 1e6
    a = ConstantVelocity().fit(walk, valid=vmask).scale_
    b = ConstantVelocity().fit(junk, valid=vmask).scale_
    assert a == b
    assert a != ConstantVelocity().fit(walk).scale_


def test_prior_is_the_training_mean_and_covariance():
    X = drifting_walk(60, T, 0.02, 7)
    model = ConstantVelocity().fit(X, words=[()] * 60, X_val=X[:5], words_val=[()] * 5)
    mix = model.posterior(X[:4], 0)
    np.testing.assert_allclose(mix.means[:, 0], np.broadcast_to(X.mean(0), (4, T, 2)))
    cov = np.cov(X.reshape(60, -1), rowvar=False, bias=True)
    np.testing.assert_allclose(mix.covs[0, 0, 3], cov[6:8, 6:8], rtol=1e-4)
    lt = mix.future_scale_tril[0, 0]
    np.testing.assert_allclose(lt @ lt.T, model.prior_covariance_, rtol=1e-10, atol=1e-12)


def test_posterior_grid_holds_the_posterior_of_every_horizon():
    # the base class's posterior_grid: one GridPosterior, whatever the expert
    X = drifting_walk(40, T, 0.02, 3)
    hs = [0, 2, 11, T]
    for model in (ConstantVelocity().fit(X), LinearExtrapolation(n_fit=4).fit(X)):
        grid = model.posterior_grid(X[:5], hs)
        assert isinstance(grid, GridPosterior)
        assert grid.log_weights.shape == (5, len(hs), 1)
        assert grid.means.shape == (5, len(hs), 1, T, 2)
        for j, t in enumerate(hs):
            mix, one = grid.mixture(j), model.posterior(X[:5], t)
            assert mix.t_obs == t and mix.classes == one.classes
            np.testing.assert_array_equal(mix.log_weights, one.log_weights)
            np.testing.assert_array_equal(mix.means, one.means)
            np.testing.assert_array_equal(mix.covs, one.covs)
            np.testing.assert_array_equal(mix.future_scale_tril, one.future_scale_tril)
            np.testing.assert_array_equal(mix.sample(3, seed=1), one.sample(3, seed=1))
        with pytest.raises(DataError, match="horizons"):
            model.posterior_grid(X[:5], [])


def test_bad_input_is_explained():
    with pytest.raises(NotFittedError):
        ConstantVelocity().posterior(np.zeros((1, 5, 2)), 2)
    with pytest.raises(DataError, match="shape"):
        ConstantVelocity().fit(np.zeros((4, 2, 2)))
    X = straight()
    bad = X.copy()
    bad[3, 4, 0] = np.nan
    with pytest.raises(DataError, match=r"non-finite points in trajectories \[3\]"):
        ConstantVelocity().fit(bad)
    with pytest.raises(DataError, match="valid must be a boolean mask"):
        ConstantVelocity().fit(X, valid=np.ones((len(X), T)))
    with pytest.raises(DataError, match="no training prefix"):
        ConstantVelocity().fit(X, valid=np.zeros((len(X), T), dtype=bool))
    with pytest.raises(ConfigError, match="obs_noise"):
        ConstantVelocity(obs_noise=0.0).fit(X)
    with pytest.raises(DataError, match="X_val must have shape"):
        ConstantVelocity().fit(X, X_val=np.zeros((3, T + 1, 2)))
    model = ConstantVelocity().fit(X)
    with pytest.raises(DataError, match="t_obs must be in"):
        model.posterior(X, T + 1)
    with pytest.raises(DataError, match=">= t_obs"):
        model.posterior(X[:, :3], 5)
    with pytest.raises(DataError, match=r"queries \[1\]"):
        model.posterior(np.where(np.arange(len(X))[:, None, None] == 1, np.inf, X), 5)
    with pytest.raises(DataError, match="too large"):
        model.posterior(np.array([[[-1e308, 0.0], [1e308, 0.0]]]), 2)


# --- the Linear baseline: a least-squares line through the observed points -----------


def test_linear_is_exact_on_lines_and_is_the_least_squares_line():
    X = straight()
    model = LinearExtrapolation().fit(X)
    for t in (2, 5, 12):
        np.testing.assert_allclose(model.posterior(X, t).means[:, 0], X, atol=1e-9)
    assert model.scale_ == 1e-6  # exact lines: the floor
    walk = drifting_walk(5, T, 0.05, 8)
    got = LinearExtrapolation(n_fit=6).fit(walk).posterior(walk, 10).means[:, 0, 10:]
    s = np.arange(4, 10)
    for i in range(5):
        for k in range(2):
            line = np.polyfit(s, walk[i, 4:10, k], 1)
            np.testing.assert_allclose(got[i, :, k], np.polyval(line, np.arange(10, T)))
    one = model.posterior(walk, 1).means[:, 0]  # one point: no slope, the point held
    np.testing.assert_allclose(one[:, 1:], np.broadcast_to(walk[:, :1], (5, T - 1, 2)))


def test_linear_ignores_what_sits_at_steps_that_are_not_real():
    walk = drifting_walk(30, T, 0.02, 6)
    junk = walk.copy()
    vmask = np.arange(T)[None, :] < np.random.default_rng(1).integers(5, T, size=30)[:, None]
    vmask[:5, 2] = False  # holes inside the observed part too
    junk[~vmask] = 1e6
    a = LinearExtrapolation().fit(walk, valid=vmask).scale_
    assert a == pytest.approx(LinearExtrapolation().fit(junk, valid=vmask).scale_, rel=1e-12)
    assert a != LinearExtrapolation().fit(walk).scale_
    with pytest.raises(ConfigError, match="n_fit"):
        LinearExtrapolation(n_fit=1).fit(walk)
    with pytest.raises(DataError, match="no training prefix"):
        LinearExtrapolation().fit(walk, valid=np.zeros((30, T), dtype=bool))
