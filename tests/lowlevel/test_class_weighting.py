"""How P(h | p) and the observed points combine: joint, the paper's, tempered."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from topotorch.data.toy import make_toy_dataset
from topotorch.errors import ConfigError
from topotorch.highlevel.vomp import VOMP
from topotorch.lowlevel.gmm import ClassGMM
from topotorch.lowlevel.weighting import combine_log_weights, log_normalise
from topotorch.online import OnlinePredictor
from topotorch.predictor import TAU_GRID, TopologyInformedPredictor
from topotorch.selection import one_standard_error_choice


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(300, seed=3, n_steps=20)


def _case(seed=0):
    rng = np.random.default_rng(seed)
    log_prior = np.log(np.array([0.1, 0.3, 0.25, 0.25, 0.1]))
    loglik = rng.normal(0.0, 20.0, size=(6, 5))
    return log_prior, loglik, np.array([0, 0, 1, 1, 2])


def test_joint_is_the_normalised_product_and_tempered_spans_paper_to_joint():
    lp, ll, cc = _case()
    joint = combine_log_weights(lp, ll, cc, "joint")
    np.testing.assert_allclose(joint, log_normalise(lp + ll))
    # the general tempered path near tau = 1 approaches joint, tau = 0 is the paper's
    near = combine_log_weights(lp, ll, cc, "tempered", 1.0 - 1e-9)
    np.testing.assert_allclose(np.exp(near), np.exp(joint), atol=1e-7)
    np.testing.assert_allclose(combine_log_weights(lp, ll, cc, "tempered", 0.0),
                               combine_log_weights(lp, ll, cc, "paper"))


def test_paper_class_weights_are_the_prior_whatever_the_points():
    lp, ll, cc = _case()
    w = np.exp(combine_log_weights(lp, ll, cc, "paper"))
    per_class = np.stack([w[:, cc == c].sum(1) for c in range(3)], 1)
    np.testing.assert_allclose(per_class, np.broadcast_to([0.4, 0.5, 0.1], (6, 3)))
    # within a class the points decide
    inside = w[:, :2] / w[:, :2].sum(1, keepdims=True)
    np.testing.assert_allclose(inside, np.exp(log_normalise(lp[:2] + ll[:, :2])))
    # a class ruled out by P(h | p) keeps weight exactly zero
    lp0 = lp.copy()
    lp0[4] = -np.inf
    for mode in ("paper", "tempered"):
        out = combine_log_weights(lp0, ll, cc, mode, 0.3)
        assert np.all(out[:, 4] == -np.inf) and np.allclose(np.exp(out).sum(1), 1.0)
    # components without a class (the naive GMM): always joint
    np.testing.assert_allclose(combine_log_weights(lp, ll, np.full(5, -1), "paper"),
                               log_normalise(lp + ll))


def test_class_gmm_paper_weighting_keeps_p_h_given_p(toy):
    Y = toy.test.trajectories[:5]
    probs = np.tile([0.5, 0.3, 0.2], (5, 1))
    for mode in ("joint", "paper"):
        model = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2,
                         class_weighting=mode).fit(toy.train.trajectories,
                                                                    toy.train.words)
        mix = model.posterior(Y, 12, probs, model.classes_)
        cls = np.exp(mix.class_log_probs())
        if mode == "paper":
            np.testing.assert_allclose(cls, probs, atol=1e-12)
        else:  # with twelve points seen the likelihood overrides the prior
            assert np.abs(cls - probs).max() > 0.2


def test_future_log_likelihood_is_the_conditional_density():
    rng = np.random.default_rng(2)
    t, o = 4, 2
    a = rng.normal(size=(2 * t, 2 * t))
    cov = a @ a.T + 0.5 * np.eye(2 * t)
    mean = rng.normal(size=2 * t)
    model = ClassGMM.from_components(mean[None], cov[None], np.zeros(1, int), [()],
                                     obs_noise=0.1)
    y = rng.normal(size=(1, t, 2))
    got = model.future_log_likelihood(y, [o])[0, 0]
    s = cov + 0.1 * np.eye(2 * t)
    flat = y.reshape(-1)
    d_o = 2 * o
    cond_mean = mean[d_o:] + s[d_o:, :d_o] @ np.linalg.solve(s[:d_o, :d_o], flat[:d_o] - mean[:d_o])
    cond_cov = s[d_o:, d_o:] - s[d_o:, :d_o] @ np.linalg.solve(s[:d_o, :d_o], s[:d_o, d_o:])
    want = multivariate_normal(cond_mean, cond_cov).logpdf(flat[d_o:])
    assert got == pytest.approx(want, rel=1e-10)


def test_tau_is_chosen_on_the_validation_split(toy):
    low = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2,
                   class_weighting="tempered", tau="auto")
    model = TopologyInformedPredictor(VOMP(), low).fit(toy.train, toy.val)
    assert low.tau_source_ == "validation" and set(low.tau_scores_) == set(TAU_GRID)
    # the scores are the whole model's prediction scores on validation, and the choice
    # is the one-SE rule's, within noise the larger tau
    picked, per_track = low.tau_, {}
    for tau in TAU_GRID:
        low.tau_ = float(tau)
        per_track[float(tau)] = model.prediction_scores(toy.val)
        assert low.tau_scores_[float(tau)] == pytest.approx(per_track[float(tau)].mean())
    low.tau_ = picked
    assert one_standard_error_choice(per_track, lambda t: t)[0] == picked
    assert picked >= max(low.tau_scores_, key=low.tau_scores_.get)
    # without validation: tau = 1, the joint rule, and said so
    other = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2,
                     class_weighting="tempered", tau="auto")
    TopologyInformedPredictor(VOMP(), other).fit(toy.train)
    assert (other.tau_, other.tau_source_) == (1.0, "default")
    assert model.lowlevel is low


def test_online_follows_the_weighting(toy):
    model = TopologyInformedPredictor(
        VOMP(), ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2,
                         class_weighting="tempered", tau=0.1)
    ).fit(toy.train)
    online = OnlinePredictor(model)
    Y = toy.test.trajectories[0]
    for t in range(1, toy.test.n_steps + 1):
        pred = online.update(Y[t - 1])
        batch = model.posterior(Y[None, :t], t)
        np.testing.assert_allclose(pred.mixture.weights, batch.weights, atol=1e-8)


@pytest.mark.parametrize("params, key", [({"class_weighting": "bayes"}, "class_weighting"),
                                         ({"tau": -1.0}, "tau"), ({"tau": "big"}, "tau")])
def test_bad_weighting_settings_name_the_key(toy, params, key):
    with pytest.raises(ConfigError, match=key):
        ClassGMM(**params).fit(toy.train.trajectories, toy.train.words)
