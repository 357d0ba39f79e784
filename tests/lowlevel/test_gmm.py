"""ClassGMM / NaiveGMM: conditioning against dense linear algebra, weights, numerics."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from scipy.stats import multivariate_normal
from sklearn.base import clone

from topotorch.data.toy import make_toy_dataset
from topotorch.errors import ConfigError, DataError
from topotorch.evaluation.driver import COVERAGE_METRICS, horizon_metrics
from topotorch.lowlevel.covariance import fit_structure, forget_fits, mixture_log_likelihood
from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
from topotorch.selection import (
    holdout_split,
    mixture_prediction_scores,
    prediction_horizons,
    prediction_scores,
)

T = 6
D = 2 * T
NOISE = 0.1


def random_model(seed=0, n_classes=2, per_class=2, t=T):
    rng = np.random.default_rng(seed)
    k, d = n_classes * per_class, 2 * t
    means = rng.normal(scale=2.0, size=(k, d))
    covs = []
    for _ in range(k):
        a = rng.normal(size=(d, d))
        covs.append(a @ a.T / d + 0.05 * np.eye(d))
    comp = np.repeat(np.arange(n_classes), per_class)
    log_w = np.log(rng.dirichlet(np.ones(per_class), size=n_classes).ravel())
    model = ClassGMM.from_components(
        means,
        np.array(covs),
        comp,
        [(c + 1,) for c in range(n_classes)],
        log_weights=log_w,
        class_counts=np.arange(1, n_classes + 1) * 10,
        obs_noise=NOISE,
    )
    return model, means, np.array(covs), log_w, comp


def dense_posterior(means, covs, log_w, y, t, noise):
    """Straightforward per-horizon conditioning with numpy.linalg."""
    k, d = means.shape
    o = 2 * t
    lw, mu, blocks = np.empty(k), np.empty((k, d)), np.empty((k, d // 2, 2, 2))
    for c in range(k):
        m, S = means[c], covs[c]
        if o == 0:
            lw[c], mu[c], post = log_w[c], m, S
        else:
            A = S[:o, :o] + noise * np.eye(o)
            res = y[:o] - m[:o]
            lw[c] = log_w[c] + multivariate_normal(m[:o], A).logpdf(y[:o])
            gain = np.linalg.solve(A, S[:o, :]).T  # (d, o): S[:, o] A^{-1}
            mu[c] = m + gain @ res
            post = S - gain @ S[:o, :]
        for s in range(d // 2):
            blocks[c, s] = post[2 * s : 2 * s + 2, 2 * s : 2 * s + 2]
    lw -= np.logaddexp.reduce(lw)
    return lw, mu, blocks


def test_conditioning_matches_dense_solve_at_every_horizon():
    model, means, covs, log_w, comp = random_model()
    rng = np.random.default_rng(1)
    Y = rng.normal(scale=2.0, size=(3, T, 2))
    probs = np.array([[0.3, 0.7], [1.0, 0.0], [0.5, 0.5]])
    grid = model.posterior_grid(Y, list(range(T + 1)), np.repeat(probs[:, None], T + 1, 1))
    for t in range(T + 1):
        mix = model.posterior(Y, t, probs)
        for b in range(3):
            with np.errstate(divide="ignore"):
                prior = log_w + np.log(probs[b][comp])
            lw, mu, blocks = dense_posterior(means, covs, prior, Y[b].ravel(), t, NOISE)
            finite = np.isfinite(lw)
            for got in (mix.log_weights[b], grid.log_weights[b, t]):
                np.testing.assert_array_equal(np.isfinite(got), finite)
                np.testing.assert_allclose(got[finite], lw[finite], rtol=0, atol=1e-8)
            np.testing.assert_allclose(mix.means[b].reshape(-1, D), mu, rtol=0, atol=1e-8)
            np.testing.assert_allclose(grid.means[b, t].reshape(-1, D), mu, rtol=0, atol=1e-8)
            np.testing.assert_allclose(mix.covs[b], blocks, rtol=0, atol=1e-8)
            np.testing.assert_allclose(grid.covs[0, t], blocks, rtol=0, atol=1e-8)


def test_one_component_reduces_to_the_gaussian_formula():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(D, D))
    S = a @ a.T / D + 0.1 * np.eye(D)
    m = rng.normal(size=D)
    model = ClassGMM.from_components(m[None], S[None], [0], [()], obs_noise=NOISE)
    y = rng.normal(size=(1, T, 2))
    t, o = 2, 4
    mix = model.posterior(y, t)
    np.testing.assert_allclose(mix.log_weights, [[0.0]], atol=1e-12)
    # x_u | y_o = N(m_u + S_uo (S_oo + s I)^-1 (y_o - m_o), S_uu - S_uo (S_oo + s I)^-1 S_ou)
    A = S[:o, :o] + NOISE * np.eye(o)
    mean_u = m[o:] + S[o:, :o] @ np.linalg.solve(A, y.ravel()[:o] - m[:o])
    cov_u = S[o:, o:] - S[o:, :o] @ np.linalg.solve(A, S[:o, o:])
    np.testing.assert_allclose(mix.means[0, 0].ravel()[o:], mean_u, atol=1e-10)
    np.testing.assert_allclose(mix.covs[0, 0, t], cov_u[:2, :2], atol=1e-10)
    # the observed steps: posterior of the noise-free position
    mean_o = m[:o] + S[:o, :o] @ np.linalg.solve(A, y.ravel()[:o] - m[:o])
    np.testing.assert_allclose(mix.means[0, 0].ravel()[:o], mean_o, atol=1e-10)


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(300, seed=0)


@pytest.fixture(scope="module")
def fitted(toy):
    return ClassGMM(allocation="fixed", covariance="full", basis="none",
                    random_state=0).fit(toy.train.trajectories, toy.train.words)


def test_weights_sum_to_one_and_are_finite_at_every_horizon(fitted, toy):
    Y = toy.test.trajectories[:10]
    hs = list(range(0, fitted.n_steps_ + 1))
    grid = fitted.posterior_grid(Y, hs)
    np.testing.assert_allclose(np.logaddexp.reduce(grid.log_weights, axis=-1), 0.0, atol=1e-12)
    assert np.isfinite(grid.log_weights).all()
    assert np.isfinite(grid.means).all() and np.isfinite(grid.covs).all()


def finite_but_empty_futures(name, values, horizons, n_steps) -> bool:
    """Every value finite, but the coverage of the future points where t = T leaves none:
    NaN there (nothing to score)."""
    if name not in COVERAGE_METRICS:
        return bool(np.isfinite(values).all())
    empty = np.asarray(horizons) >= n_steps
    return bool(np.isfinite(values[:, ~empty]).all() and np.isnan(values[:, empty]).all())


def test_zero_probability_classes_get_exact_zero_weight_and_finite_metrics(fitted, toy):
    Y = toy.test.trajectories[:8]
    n_c = len(fitted.classes_)
    hs = np.arange(1, fitted.n_steps_ + 1)
    onehot = np.zeros((len(Y), len(hs), n_c))
    onehot[..., 0] = 1.0
    grid = fitted.posterior_grid(Y, hs, onehot)
    dead = fitted.component_class_ != 0
    assert np.all(grid.log_weights[..., dead] == -np.inf)
    assert np.isfinite(grid.log_weights[..., ~dead]).all()
    res = horizon_metrics(fitted, Y, hs, class_probs=onehot, full_class_probs=onehot[:, 0])
    for name, v in res.items():
        assert v.shape == (len(Y), len(hs)), name
        assert finite_but_empty_futures(name, v, hs, fitted.n_steps_), name


def test_unmodelled_candidates_lose_mass_and_empty_rows_fall_back(fitted, toy):
    Y = toy.test.trajectories[:2]
    cands = [fitted.classes_[0], (9, 9)]
    mix = fitted.posterior(Y, 5, np.array([[0.2, 0.8], [0.0, 1.0]]), cands)
    cls = mix.class_log_probs()
    # row 0: all modelled mass is on class 0; row 1: nothing modelled -> frequencies
    assert np.all(cls[0, 1:] == -np.inf)
    assert fitted.n_fallbacks_ == 1
    assert np.isfinite(cls[1]).all()


def test_singular_sample_covariance_stays_finite(toy):
    X, words = toy.train.trajectories, list(toy.train.words)
    small = [i for i, w in enumerate(words) if w == (1, 2)][:8]  # 8 tracks in 100 dims
    keep = [i for i, w in enumerate(words) if w != (1, 2)] + small
    model = ClassGMM(allocation="fixed", covariance="full", basis="none",
                     random_state=0).fit(X[keep], [words[i] for i in keep])
    assert (1, 2) in model.classes_
    hs = np.arange(0, model.n_steps_ + 1)
    res = horizon_metrics(model, toy.test.trajectories[:6], hs)
    for name, v in res.items():
        assert finite_but_empty_futures(name, v, hs, model.n_steps_), name


def test_small_classes_are_skipped_with_a_warning(toy, caplog):
    X, words = toy.train.trajectories, list(toy.train.words)
    keep = [i for i, w in enumerate(words) if w != (1, 2)]
    keep += [i for i, w in enumerate(words) if w == (1, 2)][:3]
    with caplog.at_level(logging.WARNING):
        model = ClassGMM(allocation="fixed", covariance="full", basis="none",
                         min_class_size=5).fit(X[keep], [words[i] for i in keep])
    assert (1, 2) not in model.classes_
    assert "skipping 1 classes" in caplog.text


@pytest.mark.parametrize("allocation", ["fixed", "proportional", "bic"])
def test_naive_baseline_has_as_many_components(toy, allocation):
    X, words = toy.train.trajectories, toy.train.words
    model = ClassGMM(basis="none", allocation=allocation, covariance="diag", max_iter=20).fit(X,
                                                                                              words)
    naive = NaiveGMM.matching(model, max_iter=20).fit(X)
    assert naive.n_components_ == model.n_components_
    assert model.n_components_ <= 3 * len(model.classes_)
    mix = naive.posterior(toy.test.trajectories[:3], 10)
    assert mix.classes == [] and np.all(mix.component_class == -1)
    assert mix.n_components == model.n_components_


def test_proportional_allocation_follows_class_sizes(toy):
    model = ClassGMM(basis="none", allocation="proportional", total_components=6, covariance="diag")
    model.fit(toy.train.trajectories, toy.train.words)
    counts = [model.n_components_per_class_[w] for w in model.classes_]
    assert sum(counts) == 6 and min(counts) >= 1
    assert counts == sorted(counts, reverse=True)  # classes_ go largest first


def test_fast_and_generic_horizon_metrics_agree(fitted, toy):
    class Generic:  # hides iter_posterior_grid so that horizon_metrics asks posterior()
        def __init__(self, inner):
            self.inner, self.n_steps_ = inner, inner.n_steps_

        def posterior(self, *a, **kw):
            return self.inner.posterior(*a, **kw)

    Y = toy.test.trajectories[:5]
    hs = [0, 3, 17, 30, 50]
    fast = horizon_metrics(fitted, Y, hs, chunk_size=2)
    slow = horizon_metrics(Generic(fitted), Y, hs)
    for name in fast:
        np.testing.assert_allclose(fast[name], slow[name], rtol=1e-9, atol=1e-9, err_msg=name)


def test_same_seed_same_numbers(toy):
    X, w = toy.train.trajectories, toy.train.words
    a = ClassGMM(allocation="fixed", basis="none", random_state=3, covariance="diag").fit(X, w)
    b = ClassGMM(allocation="fixed", basis="none", random_state=3, covariance="diag").fit(X, w)
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.chol_, b.chol_)


def test_time_stride_fits_coarse_and_predicts_all_steps(toy):
    X, w = toy.train.trajectories, toy.train.words
    model = ClassGMM(allocation="fixed", basis="none", time_stride=5, covariance="diag").fit(X, w)
    assert model.means_.shape[1] == 2 * X.shape[1]
    ll = model.score_samples(toy.test.trajectories, toy.test.words)
    assert np.isfinite(ll).all()
    mix = model.posterior(toy.test.trajectories[:4], 20)
    assert mix.means.shape == (4, model.n_components_, X.shape[1], 2)
    # observed steps sit near the observations; the interpolation does not distort them
    top = mix.means[np.arange(4), mix.top_component()]
    assert np.abs(top[:, :20] - toy.test.trajectories[:4, :20]).max() < 1


def test_small_recording_structures_and_auto(toy):
    X, w = toy.train.trajectories[:60], toy.train.words[:60]
    test = toy.test
    scores = {}
    for cov in ["full", "diag", "tied", "spherical", "shrunk", "lowrank", "auto"]:
        # the structures as fitted (pooling is applied after the structure is chosen)
        model = ClassGMM(allocation="fixed", basis="none", covariance=cov, min_class_size=5,
                         random_state=0, pooling="none").fit(X, w)
        keep = [i for i, word in enumerate(test.words) if word in model.classes_]
        ll = model.score_samples(test.trajectories[keep], [test.words[i] for i in keep])
        assert np.isfinite(ll).all(), cov
        grid = model.posterior_grid(test.trajectories[:3], [0, 10, 25, 50])
        assert np.isfinite(grid.log_weights).all() and np.isfinite(grid.means).all(), cov
        scores[cov] = float(np.mean(ll))
    assert scores["auto"] >= scores["full"]


def test_score_samples_matches_the_dense_density():
    model, means, covs, log_w, comp = random_model(seed=5)
    X = np.random.default_rng(6).normal(size=(4, T, 2))
    got = model.score_samples(X, [(1,)] * 4)
    sel = comp == 0
    flat = X.reshape(4, -1)
    want = mixture_log_likelihood(flat, np.exp(log_w[sel]), means[sel], covs[sel], NOISE)
    np.testing.assert_allclose(got, want, atol=1e-10)


def test_bad_input_is_explained(fitted):
    with pytest.raises(ValueError, match="shape"):
        fitted.posterior(np.zeros((2, 3)), 2)
    with pytest.raises(ValueError, match="horizons"):
        fitted.posterior_grid(np.zeros((1, 50, 2)), [51])
    with pytest.raises(ValueError, match="class_probs"):
        fitted.posterior(np.zeros((1, 50, 2)), 4, np.ones((1, 7)))
    bad = np.zeros((1, 50, 2))
    bad[0, 1, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        fitted.posterior(bad, 4)
    with pytest.raises(ValueError, match="covariance"):
        ClassGMM(covariance="banana").fit(np.zeros((10, 5, 2)), [()] * 10)


def correlated_class(n, seed, t=8):
    """Tracks with strongly correlated steps: a random offset, slope and wiggle per track."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, t)[None, :, None]
    a, b, c = (rng.normal(size=(n, 1, 2)) for _ in range(3))
    return a + b * s + 0.5 * c * np.sin(np.pi * s)


def test_auto_structure_follows_the_validation_tracks(caplog):
    X = correlated_class(200, 0)
    words = [(1,)] * 100 + [(2,)] * 100
    params = dict(allocation="fixed", basis="none", covariance="auto",
                  auto_candidates=("full", "diag"), n_components=1, obs_noise=0.01,
                  min_class_size=5)
    # validation A: tracks like the training ones (correlated steps) -> full
    val_a = correlated_class(40, 1)
    # validation B: the class mean plus independent per-step noise of the same marginal
    # spread -> every correlation the full structure learnt is wrong; diag wins
    rng = np.random.default_rng(2)
    val_b = X.mean(0) + X.std(0) * rng.normal(size=(40, *X.shape[1:]))
    words_val = [(1,)] * 20 + [(2,)] * 20
    with caplog.at_level(logging.INFO, logger="topotorch"):
        a = ClassGMM(**params).fit(X, words, X_val=val_a, words_val=words_val)
    assert not any("holdout" in r.message for r in caplog.records)
    b = ClassGMM(**params).fit(X, words, X_val=val_b, words_val=words_val)
    assert a.covariance_ == {(1,): "full", (2,): "full"}
    assert b.covariance_ == {(1,): "diag", (2,): "diag"}
    assert a.auto_source_ == b.auto_source_ == {(1,): "validation", (2,): "validation"}
    for w in a.classes_:
        assert a.auto_scores_[w]["full"] > a.auto_scores_[w]["diag"]
        assert b.auto_scores_[w]["diag"] > b.auto_scores_[w]["full"]
    # the scores are how well the candidate fitted on all of the class's training tracks
    # (which is what was kept) predicts the class's validation tracks from their starts
    p = b.gmms_[(2,)]
    covs = np.einsum("kd,de->kde", p.covariances_, np.eye(2 * X.shape[1]))
    want = mixture_prediction_scores(val_b[20:], p.weights_, p.means_, covs, 0.01,
                                     prediction_horizons(X.shape[1])).mean()
    assert b.auto_scores_[(2,)]["diag"] == pytest.approx(want, rel=1e-10)


def test_auto_without_validation_uses_the_seeded_holdout(caplog):
    X = correlated_class(200, 0)
    words = [(1,)] * 100 + [(2,)] * 100
    params = dict(allocation="fixed", basis="none", covariance="auto",
                  auto_candidates=("full", "diag"), n_components=1, obs_noise=0.01,
                  min_class_size=5)
    with caplog.at_level(logging.INFO, logger="topotorch"):
        plain = ClassGMM(**params).fit(X, words)
    notes = [r.message for r in caplog.records if "holdout" in r.message]
    assert len(notes) == 1 and "no validation tracks given" in notes[0]
    assert plain.auto_source_ == {(1,): "holdout", (2,): "holdout"}
    # the holdout scores: each candidate fitted on the class's seeded split, predicting
    # the held-out tracks from their starts
    seeds = np.random.SeedSequence(0).generate_state(2)
    for ci, w in enumerate(plain.classes_):
        Xc = X[[i for i, word in enumerate(words) if word == w]]
        fit_idx, held = holdout_split(len(Xc), plain.auto_holdout, int(seeds[ci]))
        for structure in ("full", "diag"):
            p = fit_structure(Xc[fit_idx].reshape(len(fit_idx), -1), 1, structure,
                              reg_covar=plain.reg_covar, max_iter=plain.max_iter,
                              n_init=plain.n_init, random_state=int(seeds[ci]),
                              n_factors=plain.n_factors)
            want = mixture_prediction_scores(Xc[held], p.weights, p.means, p.covs, 0.01,
                                             prediction_horizons(X.shape[1])).mean()
            assert plain.auto_scores_[w][structure] == pytest.approx(want, rel=1e-10)
        assert plain.covariance_[w] == max(plain.auto_scores_[w], key=plain.auto_scores_[w].get)
    # validation tracks of class (2,) only: class (1,) falls back, (2,) follows them
    rng = np.random.default_rng(2)
    val_b = X.mean(0) + X.std(0) * rng.normal(size=(20, *X.shape[1:]))
    mixed = ClassGMM(**params).fit(X, words, X_val=val_b, words_val=[(2,)] * 20)
    assert mixed.auto_source_ == {(1,): "holdout", (2,): "validation"}
    assert mixed.auto_scores_[(1,)] == plain.auto_scores_[(1,)]
    assert mixed.covariance_[(2,)] == "diag"
    # NaiveGMM accepts the same keywords and ignores them
    naive = NaiveGMM(basis="none", n_components=1, covariance="diag")
    a = naive.fit(X, X_val=val_b, words_val=[(2,)] * 20).means_
    np.testing.assert_array_equal(
        a, NaiveGMM(basis="none", n_components=1, covariance="diag").fit(X).means_)


def test_validation_arguments_are_checked():
    X = correlated_class(20, 0)
    with pytest.raises(DataError, match="without words_val"):
        ClassGMM(covariance="auto").fit(X, [(1,)] * 20, X_val=X[:3])
    with pytest.raises(DataError, match="X_val must have shape"):
        ClassGMM(covariance="auto").fit(X, [(1,)] * 20, X_val=X[:3, :4], words_val=[(1,)] * 3)
    with pytest.raises(DataError, match="2 words_val for 3"):
        ClassGMM(covariance="auto").fit(X, [(1,)] * 20, X_val=X[:3], words_val=[(1,)] * 2)


def _bundles(rng, n, offsets, word, t=5):
    """n straight tracks split between bundles at the given y offsets, all with one word."""
    base = np.linspace(0.0, 4.0, t)
    parts = [np.stack([base, np.full(t, y0)], -1)[None]
             + rng.normal(0.0, 0.05, (len(chunk), t, 2))
             for y0, chunk in zip(offsets, np.array_split(np.arange(n), len(offsets)),
                                  strict=True)]
    X = np.concatenate(parts)
    return X, [word] * len(X)


def _join(*sets):
    return np.concatenate([x for x, _ in sets]), [w for _, ws in sets for w in ws]


def test_validation_allocation_follows_the_validation_split():
    """Both classes want two components, the budget allows one of them two: the class
    whose validation tracks gain more gets them, so swapping the validation counts swaps
    the allocation (the training tracks are the same)."""
    rng = np.random.default_rng(0)
    X, words = _join(_bundles(rng, 60, [0.0, 3.0], (1,)), _bundles(rng, 60, [8.0, 11.0], ()))
    params = dict(basis="none", allocation="validation", total_components=3, covariance="diag",
                  obs_noise=0.01)
    v1 = _join(_bundles(rng, 20, [0.0, 3.0], (1,)), _bundles(rng, 2, [8.0, 11.0], ()))
    v2 = _join(_bundles(rng, 2, [0.0, 3.0], (1,)), _bundles(rng, 20, [8.0, 11.0], ()))
    a = ClassGMM(**params).fit(X, words, X_val=v1[0], words_val=v1[1])
    b = ClassGMM(**params).fit(X, words, X_val=v2[0], words_val=v2[1])
    assert a.allocation_source_ == {(1,): "validation", (): "validation"}
    assert a.n_components_per_class_ == {(1,): 2, (): 1}
    assert b.n_components_per_class_ == {(1,): 1, (): 2}
    # a class without validation tracks falls back to BIC, and says so
    v3 = _bundles(rng, 20, [0.0, 3.0], (1,))
    c = ClassGMM(**params).fit(X, words, X_val=v3[0], words_val=v3[1])
    assert c.allocation_source_ == {(1,): "validation", (): "bic"}


# -- pooling strength across classes ------------------------------------------------------


def independent_class(n, seed, t=8, centre=5.0):
    """Tracks whose steps scatter independently (unit variance) around a fixed point."""
    return centre + np.random.default_rng(seed).normal(size=(n, t, 2))


def within_component_covariance(model, X, words, reg):
    """The documented S_pooled, straight from the fitted scikit-learn mixtures:
    sum over tracks and components of r_ik (x_i - m_k)(x_i - m_k)^T over N - K, + reg I."""
    flat = X.reshape(len(X), -1)
    scatter, n, k = np.zeros((flat.shape[1],) * 2), 0, 0
    for w in model.classes_:
        rows = flat[[i for i, v in enumerate(words) if v == w]]
        gmm = model.gmms_[w]
        n += len(rows)
        if gmm is None:  # a class of one track: one component on it
            k += 1
            continue
        k += gmm.n_components
        resp = gmm.predict_proba(rows)
        for c in range(gmm.n_components):
            d = rows - gmm.means_[c]
            scatter += (resp[:, c, None] * d).T @ d
    return scatter / (n - k) + reg * np.eye(len(scatter))


@pytest.mark.parametrize("pooling", ["shrink", "none"])
def test_a_one_track_class_is_its_track_with_the_pooled_covariance(pooling, caplog):
    X = np.concatenate([correlated_class(40, 0), independent_class(30, 1),
                        independent_class(1, 2, centre=-4.0)])
    words = [(1,)] * 40 + [(2,)] * 30 + [(3,)]
    with caplog.at_level(logging.INFO, logger="topotorch"):
        model = ClassGMM(allocation="fixed", covariance="full", basis="none", min_class_size=1,
                         n_components=2, obs_noise=0.01, pooling=pooling).fit(X, words)
    assert "1 classes of one track" in caplog.text
    assert model.classes_[-1] == (3,) and model.n_components_per_class_[(3,)] == 1
    (k,) = np.flatnonzero(model.component_class_ == 2)
    np.testing.assert_array_equal(model.means_[k], X[-1].ravel())
    np.testing.assert_array_equal(model.covariances_[k], model.pooled_covariance_)
    assert model.pooling_basis_ == "components" and model.pooling_weights_[k] == 0.0
    want = within_component_covariance(model, X, words, model.reg_covar)
    # summation order: entries near zero (1e-3 of the largest) differ by ~1e-12
    np.testing.assert_allclose(model.pooled_covariance_, want, rtol=1e-9, atol=1e-10)
    # the pooled covariance is a real spread (not reg_covar * I, all one track could give):
    # fresh tracks of the one-track class score far better under it
    assert np.linalg.eigvalsh(model.pooled_covariance_).min() > 100 * model.reg_covar
    fresh = independent_class(10, 3, centre=-4.0)
    lone = mixture_log_likelihood(fresh.reshape(10, -1), np.ones(1), X[-1].reshape(1, -1),
                                  model.reg_covar * np.eye(16)[None], noise=0.01)
    assert model.score_samples(fresh, [(3,)] * 10).mean() > lone.mean() + 100
    np.linalg.cholesky(model.covariances_[k] + model.obs_noise * np.eye(16))


def test_without_pooling_no_pooled_covariance_is_made():
    """pooling="none" with every class of two tracks or more keeps each component's own
    covariance, the EM's, even one of a single track's weight, and makes no pooled
    covariance (it would be read by nothing)."""
    X = np.concatenate([correlated_class(40, 0), independent_class(30, 1)])
    words = [(1,)] * 40 + [(2,)] * 30
    plain = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2,
                     pooling="none").fit(X, words)
    assert plain.pooled_covariance_ is None and plain.pooling_basis_ is None
    assert plain.component_n_tracks_.min() < 2  # a component shrinkage would pool
    em = np.concatenate([plain.gmms_[w].covariances_ for w in plain.classes_])
    np.testing.assert_allclose(plain.covariances_, em, rtol=0, atol=1e-12)
    # the same fit with shrinkage pools that component's covariance
    shrunk = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2,
                      pooling="shrink", pooling_kappa=0.0).fit(
        X, words)
    single = shrunk.component_n_tracks_ < 2
    np.testing.assert_array_equal(shrunk.covariances_[single][0], shrunk.pooled_covariance_)


@pytest.mark.parametrize("covariance", ["full", "diag", "tied", "spherical", "shrunk",
                                        "lowrank", "auto"])
@pytest.mark.parametrize("pooling", ["shrink", "none"])
def test_classes_of_one_to_six_tracks_never_raise(covariance, pooling):
    X = np.concatenate([independent_class(s, s, centre=3.0 * s) for s in range(1, 7)])
    words = [(s,) for s in range(1, 7) for _ in range(s)]
    Xv = np.concatenate([independent_class(2, 10 + s, centre=3.0 * s) for s in range(1, 7)])
    wv = [(s,) for s in range(1, 7) for _ in range(2)]
    for val in ({}, {"X_val": Xv, "words_val": wv}):
        model = ClassGMM(allocation="fixed", basis="none", min_class_size=1, n_components=3,
                         covariance=covariance, pooling=pooling, obs_noise=0.01).fit(X, words,
                                                                                     **val)
        assert model.classes_ == [(s,) for s in range(6, 0, -1)]
        assert model.n_components_per_class_ == {(s,): min(3, s) for s in range(1, 7)}
        ll = model.score_samples(Xv, wv)
        assert np.isfinite(ll).all()
        grid = model.posterior_grid(Xv, [0, 3, 8])
        assert np.isfinite(grid.log_weights).all() and np.isfinite(grid.means).all()
        for c in model.covariances_:  # every covariance positive definite on its own
            np.linalg.cholesky(c)
        if pooling == "shrink":
            # a component of fewer than two tracks' worth of weight takes the pooled one
            single = model.component_n_tracks_ < 2
            assert single.any()
            np.testing.assert_array_equal(model.pooling_weights_[single], 0.0)
            for c in np.flatnonzero(single):
                np.testing.assert_array_equal(model.covariances_[c], model.pooled_covariance_)


def test_pooling_kappa_is_chosen_on_the_validation_split():
    X = np.concatenate([correlated_class(40, 0), independent_class(40, 1)])
    words = [(1,)] * 40 + [(2,)] * 40
    wv = [(1,)] * 20 + [(2,)] * 20 + [(9,)] * 3  # class (9,) is not modelled: left out
    # A: fresh tracks like the training ones -> each class's own covariance (small kappa)
    va = np.concatenate([correlated_class(20, 2), independent_class(20, 3),
                         independent_class(3, 7, centre=50.0)])
    # B: the classes' spreads swapped -> only the pooled covariance knows both (large kappa)
    vb = np.concatenate([independent_class(20, 5, centre=0.0), correlated_class(20, 6) + 5.0,
                         independent_class(3, 7, centre=50.0)])
    params = dict(allocation="fixed", covariance="full", basis="none", pooling="shrink",
                  min_class_size=1, n_components=1, obs_noise=0.01)
    a = ClassGMM(**params).fit(X, words, X_val=va, words_val=wv)
    b = ClassGMM(**params).fit(X, words, X_val=vb, words_val=wv)
    assert a.pooling_source_ == b.pooling_source_ == "validation"
    assert a.pooling_kappa_ == 0.0 and b.pooling_kappa_ == 300.0
    for m, v in ((a, va), (b, vb)):
        assert list(m.pooling_scores_) == [0.0, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0]
        assert m.pooling_kappa_ == max(m.pooling_scores_, key=m.pooling_scores_.get)
        # the score: how well each modelled class's kept mixture predicts its own
        # validation tracks from their starts (class (9,) is left out)
        hs = prediction_horizons(X.shape[1])
        per_class = []
        for ci, c in enumerate(m.classes_):
            sel = m.component_class_ == ci
            rows = [i for i, word in enumerate(wv[:40]) if word == c]
            per_class.append(mixture_prediction_scores(
                v[rows], np.exp(m.component_log_weights_[sel]), m.means_[sel],
                m.covariances_[sel], m.obs_noise, hs))
        want = np.concatenate(per_class).mean()
        assert m.pooling_scores_[m.pooling_kappa_] == pytest.approx(want, rel=1e-10)
        n_k = m.component_n_tracks_
        np.testing.assert_allclose(n_k, [40.0, 40.0], rtol=1e-12)
        w = n_k / (n_k + m.pooling_kappa_)
        np.testing.assert_array_equal(m.pooling_weights_, w)
    # the EM fits are shared: only the covariances differ
    np.testing.assert_array_equal(a.means_, b.means_)
    raw = ClassGMM(allocation="fixed", covariance="full", basis="none", min_class_size=1,
                   n_components=1, obs_noise=0.01, pooling="none").fit(X, words)
    np.testing.assert_array_equal(a.covariances_, raw.covariances_)
    w = b.pooling_weights_[:, None, None]
    np.testing.assert_allclose(b.covariances_, w * raw.covariances_
                               + (1 - w) * b.pooled_covariance_[None], rtol=1e-12, atol=1e-15)


def test_pooling_kappa_given_or_defaulted(caplog):
    X = np.concatenate([correlated_class(40, 0), independent_class(40, 1)])
    words = [(1,)] * 40 + [(2,)] * 40
    given = ClassGMM(allocation="fixed", covariance="full", basis="none", pooling="shrink",
                     min_class_size=1, n_components=1, pooling_kappa=30)
    given.fit(X, words, X_val=X[:3], words_val=words[:3])
    assert (given.pooling_kappa_, given.pooling_source_, given.pooling_scores_) == (30.0,
                                                                                    "given", {})
    np.testing.assert_array_equal(given.pooling_weights_, [40 / 70, 40 / 70])
    with caplog.at_level(logging.INFO, logger="topotorch"):
        plain = ClassGMM(allocation="fixed", covariance="full", basis="none", pooling="shrink",
                         min_class_size=1, n_components=1, pooling_kappa=None).fit(X, words)
    assert (plain.pooling_kappa_, plain.pooling_source_) == (3.0, "default")
    assert "no validation tracks to choose pooling_kappa on" in caplog.text
    # validation tracks only of classes the model lacks: nothing to choose on either
    other = ClassGMM(allocation="fixed", covariance="full", basis="none", pooling="shrink",
                     min_class_size=1, n_components=1).fit(
        X, words, X_val=X[:2], words_val=[(7,), (7,)])
    assert other.pooling_source_ == "default"


def test_pooling_none_is_the_plain_per_class_fit(toy):
    X, words = toy.train.trajectories, list(toy.train.words)
    model = ClassGMM(allocation="fixed", covariance="full", basis="none", min_class_size=1,
                     pooling="none").fit(X, words)
    zero = ClassGMM(allocation="fixed", covariance="full", basis="none", pooling="shrink",
                    min_class_size=1, pooling_kappa=0.0).fit(X, words)
    assert model.pooling_kappa_ is None and model.pooling_source_ == "none"
    seeds = np.random.SeedSequence(0).generate_state(len(model.classes_))
    start = 0
    for ci, w in enumerate(model.classes_):
        rows = X[[i for i, v in enumerate(words) if v == w]].reshape(-1, 2 * X.shape[1])
        p = fit_structure(rows, 3, "full", random_state=int(seeds[ci]))
        sel = slice(start, start + p.n_components)
        start += p.n_components
        np.testing.assert_array_equal(model.means_[sel], p.means)
        np.testing.assert_array_equal(model.covariances_[sel], p.covs)
        np.testing.assert_array_equal(model.component_log_weights_[sel], np.log(p.weights))
    assert start == model.n_components_
    # kappa = 0 changes nothing where every component has two tracks or more
    assert model.component_n_tracks_.min() >= 2
    np.testing.assert_array_equal(zero.covariances_, model.covariances_)
    np.testing.assert_array_equal(zero.chol_, model.chol_)


def test_naive_gmm_pools_toward_its_own_within_component_covariance():
    X = np.concatenate([correlated_class(40, 0), independent_class(40, 1)])
    raw = NaiveGMM(covariance="full", basis="none", n_components=2, obs_noise=0.01,
                   pooling="none").fit(X)
    shrunk = NaiveGMM(covariance="full", basis="none", pooling="shrink", n_components=2,
                      obs_noise=0.01, pooling_kappa=10).fit(X)
    np.testing.assert_array_equal(shrunk.means_, raw.means_)
    flat = X.reshape(len(X), -1)
    resp = raw.gmm_.predict_proba(flat)
    scatter = sum((resp[:, c, None] * (flat - raw.gmm_.means_[c])).T
                  @ (flat - raw.gmm_.means_[c]) for c in range(2))
    pooled = scatter / (len(X) - 2) + raw.reg_covar * np.eye(flat.shape[1])
    np.testing.assert_allclose(shrunk.pooled_covariance_, pooled, rtol=1e-9, atol=1e-12)
    n_k = np.exp(raw.component_log_weights_) * len(X)
    np.testing.assert_allclose(shrunk.component_n_tracks_, n_k, rtol=1e-12)
    w = (n_k / (n_k + 10.0))[:, None, None]
    np.testing.assert_allclose(shrunk.covariances_, w * raw.covariances_
                               + (1 - w) * pooled[None], rtol=1e-9, atol=1e-12)
    # matching() copies the pooling setting; "auto" lets the baseline choose its own kappa
    # on the same validation tracks by how well its whole mixture predicts them
    words = [(1,)] * 40 + [(2,)] * 40
    vb = np.concatenate([independent_class(20, 5, centre=0.0), correlated_class(20, 6) + 5.0])
    wv = [(1,)] * 20 + [(2,)] * 20
    ours = ClassGMM(allocation="fixed", covariance="full", basis="none", pooling="shrink",
                    min_class_size=1, n_components=1, obs_noise=0.01)
    ours.fit(X, words, X_val=vb, words_val=wv)
    naive = NaiveGMM.matching(ours)
    assert (naive.pooling, naive.pooling_kappa) == ("shrink", "auto")
    naive.fit(X, X_val=vb)
    assert naive.pooling_source_ == "validation"
    assert naive.pooling_kappa_ == max(naive.pooling_scores_, key=naive.pooling_scores_.get)
    assert naive.pooling_scores_[naive.pooling_kappa_] == pytest.approx(
        prediction_scores(naive, vb, prediction_horizons(vb.shape[1])).mean(), rel=1e-10)
    fixed = NaiveGMM.matching(ClassGMM(allocation="fixed", covariance="full", basis="none",
                                       pooling="shrink", min_class_size=1, n_components=1,
                                       pooling_kappa=3).fit(X, words))
    assert fixed.fit(X, X_val=vb).pooling_kappa_ == 3.0 and fixed.pooling_source_ == "given"
    raw_class = ClassGMM(allocation="fixed", covariance="full", basis="none", min_class_size=1,
                         n_components=1, pooling="none").fit(X, words)
    assert NaiveGMM.matching(raw_class).pooling == raw_class.pooling == "none"
    # a single track: its mean, reg_covar * I (no spread to pool)
    one = NaiveGMM(covariance="full", basis="none", pooling="shrink", n_components=3).fit(X[:1])
    assert one.n_components_ == 1 and one.pooling_basis_ == "none"
    np.testing.assert_array_equal(one.covariances_[0], one.reg_covar * np.eye(16))


@pytest.mark.parametrize("params, key", [
    ({"pooling": "banana"}, "pooling must be 'none' or 'shrink', got 'banana'"),
    ({"pooling": None}, "pooling must be 'none' or 'shrink', got None"),
    ({"pooling_kappa": -1.0}, "pooling_kappa must be a finite number >= 0, 'auto' or None"),
    ({"pooling_kappa": float("nan")}, "pooling_kappa must be a finite number >= 0"),
    ({"pooling_kappa": float("inf")}, "pooling_kappa must be a finite number >= 0"),
    ({"pooling_kappa": "big"}, "pooling_kappa must be a finite number >= 0"),
    ({"pooling_kappa": True}, "pooling_kappa must be a finite number >= 0"),
    ({"min_class_size": 0}, "min_class_size must be an integer >= 1"),
])
def test_bad_pooling_settings_name_the_key(params, key):
    X = correlated_class(10, 0)
    with pytest.raises(ConfigError, match=key) as info:
        ClassGMM(**params).fit(X, [(1,)] * 10)
    assert "\n" not in str(info.value)
    if "min_class_size" not in params:
        with pytest.raises(ConfigError, match=key):
            NaiveGMM(**params).fit(X)


def test_the_naive_gmms_structure_search_is_the_same_on_one_thread_or_several(toy):
    """The candidate structures are fitted in threads, each EM on one BLAS thread: the
    thread count changes neither the scores nor the choice nor the fit."""
    X, xv = toy.train.trajectories[:120], toy.val.trajectories
    one = NaiveGMM(n_components=4, basis="none", n_jobs=1).fit(X, X_val=xv)
    two = NaiveGMM(n_components=4, basis="none", n_jobs=2).fit(X, X_val=xv)
    assert one.auto_source_ == "validation" and len(one.auto_scores_) > 1
    assert one.auto_scores_ == two.auto_scores_
    assert one.covariance_ == two.covariance_
    np.testing.assert_array_equal(one.means_, two.means_)
    np.testing.assert_array_equal(one.covariances_, two.covariances_)


def test_a_refit_at_the_chosen_settings_is_the_same_mixture(toy):
    """Choosing apart from fitting: the settings a search chose, given to a clone, fit
    the same mixture with nothing chosen (its EM run again, not served from the first)."""
    X, xv = toy.train.trajectories[:120], toy.val.trajectories
    searched = NaiveGMM(n_components=4, n_jobs=1).fit(X, X_val=xv)
    assert searched.basis_source_ == searched.auto_source_ == "validation"
    params = searched.chosen_params()
    assert "auto" not in params.values() and params["covariance"] == searched.covariance_
    forget_fits()
    refit = clone(searched).set_params(**params).fit(X, X_val=xv)
    assert refit.basis_source_ == refit.auto_source_ == refit.pooling_source_ == "given"
    assert (refit.basis_, refit.n_basis_) == (searched.basis_, searched.n_basis_)
    np.testing.assert_array_equal(refit.means_, searched.means_)
    np.testing.assert_array_equal(refit.covariances_, searched.covariances_)
    hs = [5, 10]
    np.testing.assert_array_equal(refit.future_log_likelihood(xv, hs),
                                  searched.future_log_likelihood(xv, hs))
