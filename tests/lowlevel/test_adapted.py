"""The MAP-adapted expert: its two limits, its choice by prediction, and its file."""

import math

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal
from sklearn.base import clone
from sklearn.model_selection import KFold

from topotorch.errors import ConfigError, DataError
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


def plain_shared(**kw) -> NaiveGMM:
    """A shared fit of one plain structure, nothing chosen: the adaptation itself is tested."""
    return NaiveGMM(**{**dict(obs_noise=0.05, random_state=0, covariance="full", basis="none",
                              pooling="none"), **kw})


def fitted(**kw):
    X, words = tracks()
    shared = {k: kw.pop(k) for k in ("covariance", "basis", "n_basis") if k in kw}
    params = dict(shared_components=3, shared=plain_shared(**shared))
    params.update(kw)
    return AdaptedGMM(**params).fit(X, words), X, words


def test_infinite_relevance_is_the_naive_gmm():
    model, X, _ = fitted(relevance=math.inf, covariance_relevance=math.inf)
    assert (model.component_class_ == -1).all()  # nothing copied: the pool is the shared fit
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


@pytest.mark.parametrize("covariance", ["full", "tied"])
def test_copies_of_one_covariance_predict_as_separate_components(covariance):
    """Class copies that keep their shared component's covariance (and a tied fit's
    components, which all have one) whiten through one factor; the prediction is still
    each component's own Gaussian, computed here from the public arrays alone."""
    model, _, _ = fitted(relevance=3.0, covariance_relevance=math.inf, covariance=covariance)
    assert (model.component_class_ >= 0).any() and (model.component_class_ == -1).any()
    Y, _ = tracks(seed=1, n=10)
    probs = np.random.default_rng(3).dirichlet(np.ones(2), size=(10, 3))
    hs, cands = [2, 4, 6], [(), (1,)]
    got = model.future_log_likelihood(Y, hs, probs, cands)
    flat = Y.reshape(len(Y), -1)
    cov = model.covariances_ + model.obs_noise * np.eye(2 * T)
    for j, t in enumerate(hs):
        lp = model.component_log_prior(probs[:, j], cands)  # (B, K)
        whole, seen = (np.array([multivariate_normal(m[:d], c[:d, :d]).logpdf(flat[:, :d])
                                 for m, c in zip(model.means_, cov, strict=True)]).T
                       for d in (2 * T, 2 * t))
        want = logsumexp(lp + whole, axis=1) - logsumexp(lp + seen, axis=1)
        np.testing.assert_allclose(got[:, j], want, rtol=1e-9, atol=1e-9)


def _responsibilities(gmm, X):
    """Per track (N, K): responsibilities under one mixture of the shared covariances."""
    return np.exp(gmm.posterior(X, T).log_weights)


def test_zero_relevance_takes_each_class_from_its_own_tracks():
    model, X, words = fitted(relevance=0.0, covariance_relevance=math.inf)
    resp = _responsibilities(model.shared_, X)
    flat = X.reshape(len(X), -1)
    for ci, w in enumerate(model.classes_):
        rows = [i for i, v in enumerate(words) if v == w]
        g = resp[rows]
        n_k = g.sum(0)
        own = np.flatnonzero(model.component_class_ == ci)
        copied = np.flatnonzero(n_k >= model.min_tracks)
        assert len(own) == len(copied) >= 1  # a copy exactly where the class has tracks
        for c, j in zip(own, copied, strict=True):
            np.testing.assert_allclose(model.means_[c], g[:, j] @ flat[rows] / n_k[j], atol=1e-8)
        # weights (n_k + r w_k) / (N + r) with r = 0: the class's shares, floored
        w_own = np.exp(model.component_log_weights_[own])
        expected = np.maximum(n_k / len(rows), 1e-12)
        expected = expected / expected.sum()
        np.testing.assert_allclose(w_own, expected[copied], atol=1e-9)
        pooled = model.pool_components_
        in_pool = np.isfinite(model.pool_log_weights_[ci])
        np.testing.assert_allclose(np.exp(model.pool_log_weights_[ci][in_pool]),
                                   expected[pooled[in_pool]], atol=1e-9)


def test_zero_relevance_iterated_is_em_of_each_class():
    model, X, words = fitted(relevance=0.0, covariance_relevance=math.inf, n_adapt_iter=60)
    flat = X.reshape(len(X), -1)
    for ci, w in enumerate(model.classes_):
        rows = [i for i, v in enumerate(words) if v == w]
        own = model.component_class_ == ci
        assert own.any()
        # the pooled components hold no mass of this class at r = 0 (weight floored)
        assert (model.pool_log_weights_[ci] < np.log(1e-6)).all()

        def loglik(c, rows=rows):
            z = np.linalg.solve(model.chol_[c], (flat[rows] - model.means_[c]).T)
            return -0.5 * np.sum(z**2, 0) - np.log(np.diag(model.chol_[c])).sum()

        # the class's copies, noisy model: their responsibilities reproduce their means
        ll = np.stack([loglik(c) for c in np.flatnonzero(own)], 1)
        a = ll + model.component_log_weights_[own]
        g = np.exp(a - logsumexp(a, 1, keepdims=True))
        for j, c in enumerate(np.flatnonzero(own)):
            np.testing.assert_allclose(model.means_[c], g[:, j] @ flat[rows] / g[:, j].sum(),
                                       atol=1e-6)


def _shift(model):
    """Per class and shared component: how far the class moved it (0 if pooled)."""
    out = np.zeros((len(model.classes_), model.shared_components_))
    nk = model.class_n_tracks_
    for ci in range(len(model.classes_)):
        copied = np.flatnonzero(nk[ci] >= model.min_tracks)
        own = np.flatnonzero(model.component_class_ == ci)
        for c, j in zip(own, copied, strict=True):
            out[ci, j] = np.linalg.norm(model.means_[c] - model.shared_.means_[j])
    return out


def test_relevance_between_the_limits_moves_means_part_way():
    lo, _, _ = fitted(relevance=0.0, covariance_relevance=math.inf)
    mid, _, _ = fitted(relevance=10.0, covariance_relevance=math.inf)
    d_lo, d_mid = _shift(lo), _shift(mid)
    moved = d_lo > 1e-6
    assert moved.any() and (d_mid[moved] < d_lo[moved]).all() and (d_mid[moved] > 0).all()


def test_covariance_relevance_limits():
    shared_cov, _, _ = fitted(relevance=0.0, covariance_relevance=math.inf)
    own, _, _ = fitted(relevance=0.0, covariance_relevance=0.0)
    origin = np.concatenate([np.flatnonzero(r >= shared_cov.min_tracks)
                             for r in shared_cov.class_n_tracks_]
                            + [shared_cov.pool_components_])
    np.testing.assert_allclose(shared_cov.covariances_, shared_cov.shared_.covariances_[origin])
    copies = own.component_class_ >= 0
    assert not np.allclose(own.covariances_[copies], shared_cov.covariances_[copies])
    np.testing.assert_allclose(own.covariances_[~copies], shared_cov.covariances_[~copies])


@pytest.mark.parametrize("relevance", [0.0, 10.0])
def test_a_class_covariance_is_its_scatter_around_its_adapted_means(relevance):
    """With covariance relevance 0 a class's copy of component k has the covariance of
    its tracks around the copy's adapted mean, each weighted by its responsibility
    under the shared fit (one MAP step), plus reg_covar: recomputed here with scipy."""
    model, X, words = fitted(relevance=relevance, covariance_relevance=0.0)
    shared = model.shared_
    flat = X.reshape(len(X), -1)
    noisy = shared.covariances_ + model.obs_noise * np.eye(flat.shape[1])
    cls, comp = np.nonzero(model.class_n_tracks_ >= model.min_tracks)
    copies = np.flatnonzero(model.component_class_ >= 0)
    assert len(copies) == len(cls) > 0
    for p, ci, j in zip(copies, cls, comp, strict=True):
        x = flat[[i for i, w in enumerate(words) if w == model.classes_[ci]]]
        ll = np.stack([multivariate_normal(shared.means_[c], noisy[c]).logpdf(x)
                       for c in range(len(noisy))], axis=1) + shared.component_log_weights_
        resp = np.exp(ll - logsumexp(ll, axis=1, keepdims=True))[:, j]
        diff = x - model.means_[p]
        expected = (resp[:, None] * diff).T @ diff / resp.sum()
        expected += model.shared.reg_covar * np.eye(flat.shape[1])
        np.testing.assert_allclose(model.covariances_[p], expected, rtol=1e-8, atol=1e-12)


def test_class_covariances_live_in_the_shared_fits_basis():
    """With a trajectory basis, a class's own covariance is a covariance of its basis
    weights, expanded to all T steps, plus the shared fit's residual off the basis."""
    model, _, _ = fitted(basis="bspline", n_basis=4, relevance=0.0, covariance_relevance=0.0)
    shared = model.shared_
    copies = np.flatnonzero(model.component_class_ >= 0)
    assert copies.size
    resid = np.diag(shared.residual_variance_)
    for j in copies:
        within = model.covariances_[j] - resid
        assert np.linalg.matrix_rank(within, tol=1e-9) <= 2 * 4 < 2 * T


def test_relevance_chosen_by_prediction_on_validation():
    X, words = tracks()
    Xv, wv = tracks(seed=5, n=20)
    model = AdaptedGMM(shared_components=3, shared=plain_shared(),
                       relevance_grid=[0.0, 10.0, math.inf]
                       ).fit(X, words, X_val=Xv, words_val=wv)
    assert model.relevance_source_ == "validation"
    assert set(model.relevance_scores_) == {0.0, 10.0, math.inf}
    assert model.relevance_ in model.relevance_scores_
    assert model.covariance_relevance_source_ == "validation"


def test_without_validation_or_folds_the_defaults_are_used():
    model, _, _ = fitted(relevance_folds=0)
    assert model.relevance_ == 10.0 and model.relevance_source_ == "default"
    assert math.isinf(model.covariance_relevance_)
    assert model.relevance_folds_ == 0


def test_held_out_folds_score_each_training_track_as_a_validation_track():
    """Each fold's score is that of an expert fitted without the fold, exactly: a shared
    fit refitted on the rest at the same settings, adapted at each relevance."""
    grid = [0.0, 3.0, math.inf]
    model, X, words = fitted(relevance_grid=grid, covariance_relevance=math.inf)
    assert model.relevance_source_ == "folds" and model.relevance_folds_ == 5
    hs = [2, 4, 6]  # 25 / 50 / 75% of T = 8
    per_r = {r: np.empty(len(X)) for r in grid}
    for fit_idx, out_idx in KFold(5, shuffle=True, random_state=0).split(X):
        for r in grid:
            fold = AdaptedGMM(shared_components=3, shared=plain_shared(), relevance=r,
                              covariance_relevance=math.inf, relevance_folds=0
                              ).fit(X[fit_idx], [words[i] for i in fit_idx])
            ll = fold.future_log_likelihood(X[out_idx], hs)
            per_r[r][out_idx] = np.mean(ll / (2.0 * (T - np.array(hs)))[None], axis=1)
    for r in grid:
        assert model.relevance_scores_[r] == pytest.approx(np.mean(per_r[r]), abs=1e-10)
    # the classes part, so adapting pays on held-out tracks: the folds choose a finite r
    assert model.relevance_scores_[0.0] > model.relevance_scores_[math.inf]
    assert math.isfinite(model.relevance_)


def test_relevance_is_chosen_again_given_the_chosen_covariances():
    """Coordinate ascent: r (shared covariances), r_cov given r, then r given r_cov; the
    last choice of r is the one made with the covariance relevance held where it ended."""
    grid = [0.0, 3.0, 30.0, math.inf]
    both, X, words = fitted(relevance_grid=grid)
    assert both.covariance_relevance_source_ == "folds"
    assert math.isfinite(both.covariance_relevance_)
    held, _, _ = fitted(relevance_grid=grid, covariance_relevance=both.covariance_relevance_)
    assert held.relevance_ == both.relevance_
    for r in grid:
        assert both.relevance_scores_[r] == pytest.approx(held.relevance_scores_[r], abs=1e-12)


def test_folds_join_the_validation_tracks():
    X, words = tracks()
    Xv, wv = tracks(seed=5, n=20)
    params = dict(shared_components=3, shared=plain_shared(), relevance_grid=[0.0, 10.0, math.inf],
                  covariance_relevance=math.inf)
    both = AdaptedGMM(**params).fit(X, words, X_val=Xv, words_val=wv)
    val = AdaptedGMM(**params, relevance_folds=0).fit(X, words, X_val=Xv, words_val=wv)
    folds = AdaptedGMM(**params).fit(X, words)
    assert both.relevance_source_ == "validation" and both.relevance_folds_ == 5
    # the pooled mean score weighs each track alike: 20 validation and 60 held-out tracks
    for r in params["relevance_grid"]:
        pooled = (20 * val.relevance_scores_[r] + 60 * folds.relevance_scores_[r]) / 80
        assert both.relevance_scores_[r] == pytest.approx(pooled, abs=1e-10)


def test_class_conditional_scores_use_the_class_weights():
    model, X, words = fitted(relevance=3.0, covariance_relevance=30.0)
    own = model.score_samples(X, words)
    other = model.score_samples(X, [() if w else (1,) for w in words])
    assert np.isfinite(own).all() and (own > other).mean() > 0.9
    assert (model.score_samples(X[:2], [(9,), ()])[0]) == -np.inf


def test_roundtrip_and_clone(tmp_path):
    model, X, _ = fitted(relevance=3.0, covariance_relevance=30.0)
    save_component(tmp_path / "adapted.pt", model)
    back = load_component(tmp_path / "adapted.pt", AdaptedGMM)
    Y, _ = tracks(seed=3, n=5)
    np.testing.assert_array_equal(back.future_log_likelihood(Y, [3]),
                                  model.future_log_likelihood(Y, [3]))
    # the shared fit is a nested estimator: its settings are the expert's deep parameters
    deep = model.get_params(deep=True)
    assert deep["shared__covariance"] == "full" and deep["shared__obs_noise"] == 0.05
    copy = clone(model)
    assert copy.shared is not model.shared
    assert ({k: v for k, v in copy.get_params(deep=True).items() if k != "shared"}
            == {k: v for k, v in deep.items() if k != "shared"})
    assert copy.set_params(shared__covariance="diag").shared.covariance == "diag"
    assert model.shared.covariance == "full"


def test_the_naive_twin_is_the_shared_fit():
    """The baseline beside the expert is its shared fit, fitted already; with another
    seed it is the same settings, unfitted."""
    model, X, _ = fitted(relevance=3.0, covariance_relevance=30.0)
    twin = model.naive_twin()
    assert isinstance(twin, NaiveGMM) and twin is not model.shared_
    np.testing.assert_array_equal(twin.means_, model.shared_.means_)
    other = model.naive_twin(random_state=7)
    assert not hasattr(other, "means_") and other.n_components == model.shared_components_
    assert other.get_params()["covariance"] == "full"


@pytest.mark.parametrize("key,value", [("relevance", -1.0), ("covariance_relevance", "big"),
                                       ("n_adapt_iter", 0), ("shared_components", 0)])
def test_bad_settings_are_named(key, value):
    X, words = tracks()
    with pytest.raises(ConfigError, match=key):
        AdaptedGMM(**{key: value}).fit(X, words)


def test_training_class_probabilities_of_the_wrong_shape_are_refused():
    X, words = tracks()
    with pytest.raises(DataError, match=r"class_probs_train must have shape \(N=60, H=3"):
        AdaptedGMM(shared_components=3, shared=plain_shared()).fit(
            X, words, class_probs_train=np.ones((59, 3, 2)) / 2, candidates=[(), (1,)])


def test_the_held_out_refits_give_the_same_expert_on_one_thread_or_several():
    """The refits run in threads, each EM on one BLAS thread: the count changes nothing."""
    one, _, _ = fitted(relevance_grid=[0.0, 3.0, math.inf], n_jobs=1)
    two, _, _ = fitted(relevance_grid=[0.0, 3.0, math.inf], n_jobs=2)
    assert one.relevance_folds_ == two.relevance_folds_ == 5
    assert one.relevance_scores_ == two.relevance_scores_
    assert one.covariance_relevance_scores_ == two.covariance_relevance_scores_
    np.testing.assert_array_equal(one.means_, two.means_)


def test_a_refit_at_the_chosen_settings_is_the_same_expert():
    """The relevances, K and the shared fit's choices, given to a clone, fit the same
    expert with no search and no held-out refits."""
    X, words = tracks()
    Xv, wv = tracks(seed=5, n=20)
    searched = AdaptedGMM(shared_components=3, shared=NaiveGMM(obs_noise=0.05, random_state=0,
                                                               n_jobs=1),
                          relevance_grid=[0.0, 10.0, math.inf], n_jobs=1
                          ).fit(X, words, X_val=Xv, words_val=wv)
    assert searched.relevance_source_ == "validation" and searched.relevance_folds_ == 5
    params = searched.chosen_params()
    assert params["relevance"] == searched.relevance_
    assert params["shared"].get_params()["covariance"] == searched.shared_.covariance_
    refit = clone(searched).set_params(**params).fit(X, words, X_val=Xv, words_val=wv)
    assert refit.relevance_source_ == refit.covariance_relevance_source_ == "given"
    assert refit.relevance_folds_ == 0
    assert refit.shared_.auto_source_ == refit.shared_.basis_source_ == "given"
    np.testing.assert_array_equal(refit.means_, searched.means_)
    np.testing.assert_array_equal(refit.covariances_, searched.covariances_)
    probs = np.full((20, 3, 2), 0.5)
    np.testing.assert_array_equal(
        refit.future_log_likelihood(Xv, [2, 4, 6], probs, [(), (1,)]),
        searched.future_log_likelihood(Xv, [2, 4, 6], probs, [(), (1,)]))
