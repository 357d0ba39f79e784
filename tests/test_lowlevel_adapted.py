"""The MAP-adapted expert: its two limits, its choice by prediction, and its file."""

import math

import numpy as np
import pytest
from scipy.special import logsumexp
from sklearn.base import clone

from topotorch.errors import ConfigError
from topotorch.io import load_component, save_component
from topotorch.lowlevel import AdaptedGMM, NaiveGMM

T = 8


def tracks(seed: int = 0, n: int = 60):
    """Two classes of straight walks that part after the start, with noise."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, T)
    X, words = [], []
    for i in range(n):
        up = i % 2 == 0
        end = np.array([4.0, 2.0 if up else -2.0]) + rng.normal(0, 0.3, 2)
        start = rng.normal(0, 0.2, 2)
        path = start[None] + s[:, None] * (end - start)[None]
        X.append(path + rng.normal(0, 0.05, (T, 2)))
        words.append((1,) if up else ())
    return np.array(X), words


def fitted(**kw):
    X, words = tracks()
    params = dict(shared_components=3, obs_noise=0.05, random_state=0)
    params.update(kw)
    return AdaptedGMM(**params).fit(X, words), X, words


def test_infinite_relevance_is_the_naive_gmm():
    model, X, _ = fitted(relevance=math.inf, covariance_relevance=math.inf)
    # the naive baseline beside it: a NaiveGMM of the same settings, fitted on its own
    naive = model.shared_model()
    assert isinstance(naive, NaiveGMM) and naive.n_components == 3
    naive.fit(X)
    Y, _ = tracks(seed=1, n=10)
    rng = np.random.default_rng(2)
    probs = rng.dirichlet(np.ones(2), size=(10, 3))  # any P(h | p) at all
    ours = model.future_log_likelihood(Y, [2, 4, 6], probs, [(), (1,)])
    theirs = naive.future_log_likelihood(Y, [2, 4, 6])
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-8)
    mix = model.posterior(Y, 4, probs[:, 1], [(), (1,)])
    ref = naive.posterior(Y, 4)
    mean = np.einsum("bk,bktd->btd", np.exp(mix.log_weights), mix.means)
    ref_mean = np.einsum("bk,bktd->btd", np.exp(ref.log_weights), ref.means)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-8)


def _responsibilities(gmm, X):
    """Per track (N, K): responsibilities under one mixture of the shared covariances."""
    return np.exp(gmm.posterior(X, T).log_weights)


def test_zero_relevance_takes_each_class_from_its_own_tracks():
    model, X, words = fitted(relevance=0.0, covariance_relevance=math.inf)
    resp = _responsibilities(model.shared_, X)
    flat = X.reshape(len(X), -1)
    k = model.shared_components_
    for ci, w in enumerate(model.classes_):
        rows = [i for i, v in enumerate(words) if v == w]
        g = resp[rows]
        n_k = g.sum(0)
        means = model.means_[model.component_class_ == ci]
        for j in range(k):
            if n_k[j] > 1e-8:
                np.testing.assert_allclose(means[j], g[:, j] @ flat[rows] / n_k[j], atol=1e-8)
            else:  # no tracks of this class: the shared component stays
                np.testing.assert_allclose(means[j], model.shared_.means_[j], atol=1e-8)
        weights = np.exp(model.component_log_weights_[model.component_class_ == ci])
        np.testing.assert_allclose(weights, np.maximum(n_k / len(rows), 1e-12)
                                   / np.maximum(n_k / len(rows), 1e-12).sum(), atol=1e-9)


def test_zero_relevance_iterated_is_em_of_each_class():
    model, X, words = fitted(relevance=0.0, covariance_relevance=math.inf, n_adapt_iter=60)
    flat = X.reshape(len(X), -1)
    for ci, w in enumerate(model.classes_):
        rows = [i for i, v in enumerate(words) if v == w]
        own = model.component_class_ == ci
        # the class's own mixture, noisy model: its responsibilities reproduce its means
        def loglik(c, rows=rows):
            z = np.linalg.solve(model.chol_[c], (flat[rows] - model.means_[c]).T)
            return -0.5 * np.sum(z**2, 0) - np.log(np.diag(model.chol_[c])).sum()

        ll = np.stack([loglik(c) for c in np.flatnonzero(own)], 1)
        a = ll + model.component_log_weights_[own]
        g = np.exp(a - logsumexp(a, 1, keepdims=True))
        for j, c in enumerate(np.flatnonzero(own)):
            if g[:, j].sum() > 1e-3:
                np.testing.assert_allclose(model.means_[c], g[:, j] @ flat[rows] / g[:, j].sum(),
                                           atol=1e-6)


def test_relevance_between_the_limits_moves_means_part_way():
    lo, _, _ = fitted(relevance=0.0, covariance_relevance=math.inf)
    mid, _, _ = fitted(relevance=10.0, covariance_relevance=math.inf)
    shared = np.tile(mid.shared_.means_, (len(mid.classes_), 1))
    d_lo = np.linalg.norm(lo.means_ - shared, axis=1)
    d_mid = np.linalg.norm(mid.means_ - shared, axis=1)
    moved = d_lo > 1e-6
    assert moved.any() and (d_mid[moved] < d_lo[moved]).all() and (d_mid[moved] > 0).all()


def test_covariance_relevance_limits():
    shared_cov, _, _ = fitted(relevance=0.0, covariance_relevance=math.inf)
    own, _, _ = fitted(relevance=0.0, covariance_relevance=0.0)
    np.testing.assert_allclose(shared_cov.covariances_,
                               np.tile(shared_cov.shared_.covariances_, (2, 1, 1)))
    assert not np.allclose(own.covariances_, shared_cov.covariances_)


def test_relevance_chosen_by_prediction_on_validation():
    X, words = tracks()
    Xv, wv = tracks(seed=5, n=20)
    model = AdaptedGMM(shared_components=3, obs_noise=0.05,
                       relevance_grid=[0.0, 10.0, math.inf]).fit(X, words, X_val=Xv, words_val=wv)
    assert model.relevance_source_ == "validation"
    assert set(model.relevance_scores_) == {0.0, 10.0, math.inf}
    assert model.relevance_ in model.relevance_scores_
    assert model.covariance_relevance_source_ == "validation"


def test_without_validation_the_defaults_are_used():
    model, _, _ = fitted()
    assert model.relevance_ == 10.0 and model.relevance_source_ == "default"
    assert math.isinf(model.covariance_relevance_)


def test_roundtrip_and_clone(tmp_path):
    model, X, _ = fitted(relevance=3.0, covariance_relevance=30.0)
    save_component(tmp_path / "adapted.pt", model)
    back = load_component(tmp_path / "adapted.pt", AdaptedGMM)
    Y, _ = tracks(seed=3, n=5)
    np.testing.assert_array_equal(back.future_log_likelihood(Y, [3]),
                                  model.future_log_likelihood(Y, [3]))
    assert clone(model).get_params() == model.get_params()


@pytest.mark.parametrize("key,value", [("relevance", -1.0), ("covariance_relevance", "big"),
                                       ("n_adapt_iter", 0), ("shared_components", 0)])
def test_bad_settings_are_named(key, value):
    X, words = tracks()
    with pytest.raises(ConfigError, match=key):
        AdaptedGMM(**{key: value}).fit(X, words)
