"""Coherent samples of the GMMs: whole futures, and the conditional factors they carry."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from topotorch.data.toy import make_toy_dataset
from topotorch.lowlevel.gmm import ClassGMM


def second_diff(x: np.ndarray) -> np.ndarray:
    """Second differences along the step axis (-2) of (..., T, 2) paths."""
    return np.diff(x, n=2, axis=-2)


# -- coherence on real-looking data ----------------------------------------------------


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(seed=0)


def test_toy_samples_are_coherent_futures(toy):
    t_obs = 10
    model = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=3,
                     obs_noise=0.1).fit(toy.train.trajectories,
                                                                 toy.train.words)
    truth = toy.test.trajectories[:, t_obs:]
    mix = model.posterior(toy.test.trajectories, t_obs)
    assert mix.t_obs == t_obs and mix.future_scale_tril.shape[1:] == (
        mix.n_components,
        2 * (mix.n_steps - t_obs),
        2 * (mix.n_steps - t_obs),
    )
    fut = mix.sample(20, seed=1)[:, :, t_obs:]
    jitter = dataclasses.replace(mix, t_obs=None, future_scale_tril=None).sample(20, seed=1)
    # The toy paths are polylines: their second differences are zero except at a few
    # corners, which no Gaussian reproduces, so the mean absolute value of a calibrated
    # Gaussian's is ~2.4x the truth's here. The root mean square is what a Gaussian
    # with the right covariance matches: it must agree within 2x.
    rms = np.sqrt(np.mean(second_diff(fut) ** 2))
    rms_truth = np.sqrt(np.mean(second_diff(truth) ** 2))
    assert rms_truth / 2 < rms < 2 * rms_truth, (rms, rms_truth)
    mad = np.abs(second_diff(fut)).mean()
    mad_jitter = np.abs(second_diff(jitter[:, :, t_obs:])).mean()
    assert mad < mad_jitter / 50, (mad, mad_jitter)


def _gc_root() -> Path:
    return Path(os.environ.get("TOPOTORCH_GC_ROOT", "/work/shared/data/gc"))


def test_grand_central_samples_are_coherent_futures():
    root = _gc_root()
    if not (root / "Annotation").is_dir():
        pytest.skip(f"Grand Central data not found under {root}")
    from topotorch.data.gc import make_gc_dataset

    data = make_gc_dataset(root, limit=1500, split={
        "n_train": None, "n_test": 100, "min_class_train": 20, "per_class_caps": (20, 5)})
    t_obs = 10
    model = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=3,
                     obs_noise=0.1).fit(data.train.trajectories,
                                                                 data.train.words)
    truth = data.test.trajectories[:, t_obs:]
    fut = model.posterior(data.test.trajectories, t_obs).sample(20, seed=0)[:, :, t_obs:]
    mad, mad_truth = np.abs(second_diff(fut)).mean(), np.abs(second_diff(truth)).mean()
    assert mad_truth / 2 < mad < 2 * mad_truth, (mad, mad_truth)


# -- the GMM's factors ---------------------------------------------------------------------


def test_gmm_future_factor_is_the_conditional_covariance():
    rng = np.random.default_rng(0)
    t, k = 6, 2
    a = rng.normal(size=(k, 2 * t, 2 * t))
    covs = a @ np.swapaxes(a, 1, 2) / (2 * t) + 0.05 * np.eye(2 * t)
    model = ClassGMM.from_components(
        rng.normal(size=(k, t, 2)), covs, np.array([0, 1]), [(1,), (2,)], obs_noise=0.3
    )
    for t_obs in (0, 2, 5, 6):
        o = 2 * t_obs
        fac = model.future_scale_tril(t_obs)
        assert fac.shape == (k, 2 * t - o, 2 * t - o)
        for c in range(k):
            s = covs[c]
            gain = np.linalg.solve(s[:o, :o] + 0.3 * np.eye(o), s[:o, o:]) if o else 0.0
            want = s[o:, o:] - (s[o:, :o] @ gain if o else 0.0)
            np.testing.assert_allclose(fac[c] @ fac[c].T, want, rtol=1e-10, atol=1e-12)
            np.testing.assert_array_equal(np.triu(fac[c], 1), 0.0)
    assert model.future_scale_tril(2) is model.future_scale_tril(2)  # cached
    mix = model.posterior(rng.normal(size=(3, t, 2)), 2)
    np.testing.assert_array_equal(mix.future_scale_tril[0], model.future_scale_tril(2))
    # the per-step blocks the mixture reports are the factor's diagonal blocks
    full = np.einsum("kij,klj->kil", mix.future_scale_tril[0], mix.future_scale_tril[0])
    idx = np.arange(t - 2)
    blocks = full.reshape(k, t - 2, 2, t - 2, 2)[:, idx, :, idx, :].transpose(1, 0, 2, 3)
    np.testing.assert_allclose(mix.covs[0, :, 2:], blocks, rtol=1e-9, atol=1e-12)
    grid = model.posterior_grid(rng.normal(size=(3, t, 2)), [1, 4])
    assert grid.mixture(1).t_obs == 4 and grid.mixture(1).future_scale_tril.shape == (1, k, 4, 4)


def test_gmm_factor_cache_is_cleared_on_refit(toy):
    X, w = toy.train.trajectories[:300], toy.train.words[:300]
    model = ClassGMM(allocation="fixed", basis="none", covariance="diag", max_iter=20).fit(X, w)
    before = model.future_scale_tril(10)
    model.fit(X[:200], w[:200])
    after = model.future_scale_tril(10)
    assert after is not before and not np.allclose(after, before)
