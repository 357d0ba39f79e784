"""ClassConditionedMDN: exact conditioning, evidence, training, checkpoints, determinism."""

from __future__ import annotations

import logging
import math
import os

import numpy as np
import pytest
import torch

from topotorch.data.toy import make_toy_dataset
from topotorch.errors import ConfigError, DataError, ModelFileError
from topotorch.lowlevel.basis import basis_matrix
from topotorch.lowlevel.mdn import (
    FORMAT_VERSION,
    ClassConditionedMDN,
    MDNDataModule,
    MDNNetwork,
    MDNSystem,
    conditional_log_prob,
    lowrank_log_prob,
    masked_lowrank_log_prob,
    mixture_log_prob,
)
from topotorch.lowlevel.mixture import TrajectoryMixture

T = 20
TINY = dict(
    hidden_sizes=(32,),
    embedding_dim=4,
    rank=4,
    n_basis=8,
    max_epochs=15,
    batch_size=128,
    patience=5,
    trainer={"accelerator": "cpu"},
    random_state=0,
)


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(400, seed=0, n_steps=T)


@pytest.fixture(scope="module")
def fitted(toy):
    return ClassConditionedMDN(**TINY).fit(
        toy.train.trajectories, toy.train.words, X_val=toy.val.trajectories,
        words_val=toy.val.words,
    )


def one_hot(model, words):
    index = {w: i for i, w in enumerate(model.classes_)}
    probs = np.zeros((len(words), len(model.classes_)))
    probs[np.arange(len(words)), [index[w] for w in words]] = 1.0
    return probs


def top_ade(mix: TrajectoryMixture, truth: np.ndarray) -> np.ndarray:
    best = mix.means[np.arange(mix.batch_size), mix.top_component()]
    return np.linalg.norm(best - truth, axis=-1).mean(axis=1)


def dense_components(model):
    comp = model.components()
    f = comp["factor"]
    covs = f @ np.swapaxes(f, 1, 2) + np.stack([np.diag(d) for d in comp["diag"]])
    return comp["log_weights"], comp["means"], covs


# ----------------------------------------------------------------------------- network


def test_lowrank_log_prob_matches_a_dense_gaussian():
    gen = torch.Generator().manual_seed(0)
    d, r = 12, 3
    x = torch.randn(5, 2, d, generator=gen, dtype=torch.float64)
    mu = torch.randn(2, d, generator=gen, dtype=torch.float64)
    w = torch.randn(2, d, r, generator=gen, dtype=torch.float64)
    diag = torch.rand(2, d, generator=gen, dtype=torch.float64) + 0.1
    cov = w @ w.transpose(-1, -2) + torch.diag_embed(diag) + 0.3 * torch.eye(d)
    dense = torch.distributions.MultivariateNormal(mu, covariance_matrix=cov).log_prob(x)
    torch.testing.assert_close(lowrank_log_prob(x, mu, w, diag, noise=0.3), dense)
    # rank 0: a diagonal Gaussian
    none = lowrank_log_prob(x, mu, w[..., :0], diag)
    direct = torch.distributions.Normal(mu, diag.sqrt()).log_prob(x).sum(-1)
    torch.testing.assert_close(none, direct)
    log_w = torch.log_softmax(torch.randn(5, 2, generator=gen, dtype=torch.float64), -1)
    mixed = mixture_log_prob(x[:, 0], log_w, mu.expand(5, 2, d), w.expand(5, 2, d, r),
                             diag.expand(5, 2, d), noise=0.3)
    comp = torch.distributions.MultivariateNormal(mu, covariance_matrix=cov)
    want = torch.logsumexp(log_w + comp.log_prob(x[:, 0, None]), -1)
    torch.testing.assert_close(mixed, want)


def test_conditional_log_prob_is_the_exact_predictive_density():
    gen = torch.Generator().manual_seed(0)
    b, k, d, r, noise = 3, 2, 8, 3, 0.3
    x = torch.randn(b, d, generator=gen, dtype=torch.float64)
    mu = torch.randn(b, k, d, generator=gen, dtype=torch.float64)
    w = torch.randn(b, k, d, r, generator=gen, dtype=torch.float64)
    diag = torch.rand(b, k, d, generator=gen, dtype=torch.float64) + 0.1
    log_w = torch.log_softmax(torch.randn(b, k, generator=gen, dtype=torch.float64), -1)
    n_obs = torch.tensor([0, 2, 3])
    got = conditional_log_prob(x, log_w, mu, w, diag, n_obs, noise)
    mvn = torch.distributions.MultivariateNormal
    for i in range(b):
        o = 2 * int(n_obs[i])
        cov = w[i] @ w[i].transpose(-1, -2) + torch.diag_embed(diag[i])
        seen = torch.diag(torch.cat([torch.ones(o), torch.zeros(d - o)]).double())
        joint = torch.logsumexp(log_w[i] + mvn(mu[i], cov + noise * seen).log_prob(x[i]), -1)
        prefix = 0.0
        if o:
            noisy = (cov + noise * torch.eye(d))[:, :o, :o]
            prefix = torch.logsumexp(log_w[i] + mvn(mu[i, :, :o], noisy).log_prob(x[i, :o]), -1)
        torch.testing.assert_close(got[i], joint - prefix)
    # the marginal over a subset of entries
    mask = torch.tensor([1.0] * 5 + [0.0] * 3, dtype=torch.float64)
    cov = w[0] @ w[0].transpose(-1, -2) + torch.diag_embed(diag[0])
    torch.testing.assert_close(masked_lowrank_log_prob(x[0], mu[0], w[0], diag[0], mask),
                               mvn(mu[0, :, :5], cov[:, :5, :5]).log_prob(x[0, :5]))


def test_network_outputs_and_set_outputs():
    basis = basis_matrix("bspline", 6, 4)
    net = MDNNetwork(n_classes=3, basis=basis, n_components=2, rank=2, hidden_sizes=(16,),
                     min_var=1e-3).double()
    assert not net.means.requires_grad  # the location is learnt only on request
    log_w, means, factor, diag = net(torch.tensor([0, 2, 2]))
    assert log_w.shape == (3, 2) and means.shape == (3, 2, 12)
    assert factor.shape == (3, 2, 12, 2) and diag.shape == (3, 2, 12)
    assert (diag >= 1e-3).all()
    torch.testing.assert_close(log_w.exp().sum(-1), torch.ones(3, dtype=torch.float64))
    gen = torch.Generator().manual_seed(1)
    want_w = torch.log_softmax(torch.randn(3, 2, generator=gen, dtype=torch.float64), -1)
    want_m = torch.randn(3, 2, 12, generator=gen, dtype=torch.float64)
    want_a = torch.randn(3, 2, 8, 2, generator=gen, dtype=torch.float64)
    want_d = torch.rand(3, 2, 12, generator=gen, dtype=torch.float64) + 0.01
    net.set_outputs(want_w, want_m, want_a, want_d)
    log_w, means, factor, diag = net.per_class()
    torch.testing.assert_close(log_w, want_w)
    torch.testing.assert_close(means, want_m)
    torch.testing.assert_close(diag, want_d)
    # the loadings live in the basis: W = (B kron I_2) A
    full = torch.kron(torch.as_tensor(basis), torch.eye(2, dtype=torch.float64))
    torch.testing.assert_close(factor, full @ want_a)


# ----------------------------------------------------------------------------- fitting


def test_learned_attributes(fitted, toy):
    counts = toy.train.class_counts()
    assert set(fitted.classes_) == set(counts)
    assert fitted.class_counts_ == {w: counts[w] for w in fitted.classes_}
    assert fitted.n_steps_ == T
    assert fitted.n_components_ == 3 * len(counts)
    assert 1 <= fitted.n_epochs_ <= TINY["max_epochs"]
    assert -1 <= fitted.best_epoch_ < fitted.n_epochs_
    assert np.isfinite(fitted.best_val_nll_)
    assert fitted.validation_source_ == "validation"
    assert fitted.tau_ == 1.0
    assert fitted.component_class_.tolist() == np.repeat(np.arange(len(counts)), 3).tolist()
    # every component is alive: the k-means start gives each its share of the class
    assert (np.exp(fitted.component_log_weights_) > 0.02).all()


def test_validation_tracks_choose_the_epoch(fitted, toy, caplog):
    # the validation NLL of the kept weights is what best_val_nll_ records
    index = {w: i for i, w in enumerate(fitted.classes_)}
    # the network's units: metres less the fitted centre, over the fitted scale
    norm = lambda x: ((x - fitted.center_) / fitted.scale_).astype(np.float32)  # noqa: E731
    data = MDNDataModule(
        norm(toy.train.trajectories), np.array([index[w] for w in toy.train.words]),
        X_val=norm(toy.val.trajectories), labels_val=np.array([index[w] for w in toy.val.words]),
    )
    assert len(data.train_set) == len(toy.train) and len(data.val_set) == len(toy.val)
    system = MDNSystem(fitted.network_).eval()
    assert system.validation_nll(data) == pytest.approx(fitted.best_val_nll_, rel=1e-5)
    # in metres: the same number shifted by the normaliser's log-Jacobian
    nll_m = fitted.nll(toy.val.trajectories, toy.val.words).mean()
    # (float32 training, float64 here)
    assert nll_m == pytest.approx(fitted.best_val_nll_ + 2 * math.log(fitted.scale_), abs=1e-3)
    # without X_val (or with no usable track) the internal holdout validates
    params = {**TINY, "max_epochs": 1}
    X, words = toy.train.trajectories, toy.train.words
    assert ClassConditionedMDN(**params).fit(X, words).validation_source_ == "holdout"
    with caplog.at_level(logging.INFO, logger="topotorch.lowlevel.mdn"):
        other = ClassConditionedMDN(**params).fit(
            X, words, X_val=toy.val.trajectories[:3], words_val=[(9, 9)] * 3
        )
    assert other.validation_source_ == "holdout"
    assert "no usable validation tracks" in caplog.text


def test_training_does_not_lose_to_its_start_on_validation(fitted, toy):
    data = dict(X_val=toy.val.trajectories, words_val=toy.val.words)
    X, words = toy.train.trajectories, toy.train.words
    start = ClassConditionedMDN(**{**TINY, "max_epochs": 0}).fit(X, words, **data)
    assert start.n_epochs_ == 0 and start.best_epoch_ == -1
    # monitor="ade" (the default): the kept epoch predicts the validation tracks at least
    # as well as the k-means start
    assert fitted.best_val_score_ <= start.best_val_score_
    assert np.isfinite(fitted.best_val_score_)
    # monitor="nll": the kept epoch has at most the start's validation NLL
    by_nll = ClassConditionedMDN(**{**TINY, "monitor": "nll"}).fit(X, words, **data)
    val = toy.val
    assert by_nll.nll(val.trajectories, val.words).mean() <= start.nll(
        val.trajectories, val.words).mean() + 1e-4
    assert by_nll.best_val_score_ == pytest.approx(by_nll.best_val_nll_, rel=1e-5)


# ----------------------------------------------------------------------------- conditioning


def test_observed_steps_reproduce_the_observations(fitted, toy):
    Y = toy.test.trajectories
    probs = one_hot(fitted, toy.test.words)
    sigma = math.sqrt(fitted.obs_noise)
    for t in (3, T // 2, T):
        mix = fitted.posterior(Y, t, probs)
        top = mix.means[np.arange(len(Y)), mix.top_component()]
        err = np.linalg.norm(top[:, :t] - Y[:, :t], axis=-1)
        # the posterior of the noise-free points: the observations, shrunk by less than sigma
        assert np.median(err) < 0.5 * sigma, t
        prior = fitted.posterior(Y, 0, probs)
        prior_err = np.linalg.norm(
            prior.means[np.arange(len(Y)), prior.top_component()][:, :t] - Y[:, :t], axis=-1)
        assert np.median(err) < 0.5 * np.median(prior_err), t


def test_ade_falls_with_the_observed_steps(fitted, toy):
    Y = toy.test.trajectories
    horizons = [0, T // 4, T // 2, 3 * T // 4, T]
    probs = np.repeat(one_hot(fitted, toy.test.words)[:, None], len(horizons), axis=1)
    grid = fitted.posterior_grid(Y, horizons, probs)
    ade = [np.median(top_ade(grid.mixture(j), Y)) for j in range(len(horizons))]
    assert all(b < a * 1.02 for a, b in zip(ade, ade[1:], strict=False)), ade
    assert ade[-1] < 0.25 * ade[0], ade
    # uniform class probabilities: the observed points also find the class
    uniform = np.full_like(probs, 1.0 / len(fitted.classes_))
    grid = fitted.posterior_grid(Y, horizons, uniform)
    ade_u = [np.median(top_ade(grid.mixture(j), Y)) for j in range(len(horizons))]
    assert ade_u[-1] < ade_u[2] < ade_u[0], ade_u


def test_conditioning_matches_hand_computed_gaussian_conditioning(fitted, toy):
    log_w, means, covs = dense_components(fitted)
    np.testing.assert_allclose(fitted.engine_.covariances_, covs, rtol=1e-12, atol=1e-12)
    noise = fitted.obs_noise
    y = toy.test.trajectories[:2]
    c = 1  # the class whose components we check
    probs = np.zeros((2, len(fitted.classes_)))
    probs[:, c] = 1.0
    ks = np.flatnonzero(fitted.component_class_ == c)
    for t in (0, 4, 13, T):
        mix = fitted.posterior(y, t, probs)
        o = 2 * t
        loglik = np.empty((2, len(ks)))
        for i, k in enumerate(ks):
            mu, s = means[k], covs[k]
            s_oo = s[:o, :o] + noise * np.eye(o)
            for b in range(2):
                r = y[b].reshape(-1)[:o] - mu[:o]
                sol = np.linalg.solve(s_oo, r)
                future = mu[o:] + s[o:, :o] @ sol
                observed = y[b].reshape(-1)[:o] - noise * sol
                want = np.concatenate([observed, future]).reshape(T, 2)
                np.testing.assert_allclose(mix.means[b, k], want, rtol=1e-8, atol=1e-8)
                _, logdet = np.linalg.slogdet(s_oo) if o else (1.0, 0.0)
                loglik[b, i] = -0.5 * (r @ sol + logdet + o * math.log(2 * math.pi))
            if t < T:
                cond = s[o:, o:] - s[o:, :o] @ np.linalg.solve(s_oo, s[:o, o:]) if o else s
                fac = mix.future_scale_tril[0, k]
                np.testing.assert_allclose(fac @ fac.T, cond, rtol=1e-7, atol=1e-9)
                blocks = np.stack([cond[2 * j:2 * j + 2, 2 * j:2 * j + 2]
                                   for j in range(T - t)])
                np.testing.assert_allclose(mix.covs[0, k, t:], blocks, rtol=1e-7, atol=1e-9)
        want_w = log_w[ks] + loglik
        want_w -= np.logaddexp.reduce(want_w, axis=1, keepdims=True)
        np.testing.assert_allclose(mix.log_weights[:, ks], want_w, rtol=1e-7, atol=1e-7)
        assert np.isneginf(np.delete(mix.log_weights, ks, axis=1)).all()


def test_class_weighting_is_the_shared_rule(fitted, toy):
    Y = toy.test.trajectories[:8]
    probs = np.full((8, len(fitted.classes_)), 1.0 / len(fitted.classes_))
    paper = ClassConditionedMDN.from_dict(
        {**fitted.to_dict(), "params": {**fitted.get_params(), "class_weighting": "paper"}})
    mix = paper.posterior(Y, T // 2, probs)
    # paper: the class weights are P(h | p) alone
    np.testing.assert_allclose(np.exp(mix.class_log_probs()), probs, atol=1e-12)
    joint = fitted.posterior(Y, T // 2, probs)
    assert np.abs(np.exp(joint.class_log_probs()) - probs).max() > 0.1
    # the online path's rule is the batch one
    prior = fitted.component_log_prior(probs, fitted.classes_)
    loglik = np.log(np.exp(joint.log_weights) + 1e-300) - prior
    np.testing.assert_allclose(
        np.exp(fitted.combine_log_weights(prior, loglik)), np.exp(joint.log_weights), atol=1e-9)


def test_prefix_evidence_informs_the_class(fitted, toy):
    test = toy.test
    index = {w: i for i, w in enumerate(fitted.classes_)}
    truth = np.array([index[w] for w in test.words])
    uniform = np.full((len(test), len(fitted.classes_)), 1.0 / len(fitted.classes_))
    late = fitted.posterior(test.trajectories, 3 * T // 4, uniform)
    assert (late.class_log_probs().argmax(axis=1) == truth).mean() > 0.85


def test_true_class_predicts_better_than_a_wrong_class(fitted, toy):
    test = toy.test
    probs = one_hot(fitted, test.words)
    wrong = np.roll(probs, 1, axis=1)
    t = T // 4
    ade_true = top_ade(fitted.posterior(test.trajectories, t, probs), test.trajectories)
    ade_wrong = top_ade(fitted.posterior(test.trajectories, t, wrong), test.trajectories)
    assert np.median(ade_true) < 0.7 * np.median(ade_wrong)


def test_posterior_shapes_samples_and_finiteness(fitted, toy):
    Y = toy.test.trajectories[:7]
    k, c = 3, len(fitted.classes_)
    for t in (0, 5, T):
        mix = fitted.posterior(Y, t)
        assert mix.log_weights.shape == (7, c * k)
        assert mix.means.shape == (7, c * k, T, 2)
        assert mix.covs.shape == (7, c * k, T, 2, 2)
        assert mix.component_class.tolist() == np.repeat(np.arange(c), k).tolist()
        assert mix.classes == fitted.classes_
        for a in (mix.log_weights, mix.means, mix.covs):
            assert np.isfinite(a).all(), t
        np.testing.assert_allclose(np.exp(mix.log_weights).sum(axis=1), 1.0, atol=1e-12)
        assert (np.linalg.eigvalsh(mix.covs) > 0).all(), t
    mix = fitted.posterior(Y, 5)
    assert mix.is_coherent and mix.future_scale_tril.shape == (1, c * k, 2 * (T - 5),
                                                                2 * (T - 5))
    samples = mix.sample(4, seed=0)
    assert samples.shape == (4, 7, T, 2) and np.isfinite(samples).all()
    np.testing.assert_array_equal(samples, mix.sample(4, seed=0))


def test_zero_probability_class_gets_exactly_zero_weight(fitted, toy):
    Y = toy.test.trajectories[:6]
    probs = np.full((6, len(fitted.classes_)), 1.0 / len(fitted.classes_))
    probs[:, 1] = 0.0
    for t in (0, 4, T):
        mix = fitted.posterior(Y, t, probs)
        w = np.exp(mix.log_weights)
        assert (w[:, mix.component_class == 1] == 0.0).all()
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
        assert not np.isnan(mix.log_weights).any()


def test_candidates_are_mapped_and_unmodelled_ones_lose_mass(fitted, toy):
    Y = toy.test.trajectories[:3]
    a, b = fitted.classes_[0], fitted.classes_[1]
    cands = [(*b, 1, -1), (2, 2, 2), a]  # an unreduced b, a class with no model, a
    probs = np.array([[0.2, 0.5, 0.3]] * 3)
    cls = np.exp(fitted.posterior(Y, 0, probs, candidates=cands).class_log_probs())
    np.testing.assert_allclose(cls[:, 0], 0.3 / 0.5, atol=1e-12)
    np.testing.assert_allclose(cls[:, 1], 0.2 / 0.5, atol=1e-12)
    assert (cls[:, 2:] == 0).all()
    before = fitted.n_fallbacks_
    probs = np.array([[1.0, 0.0]] * 3 + [[0.0, 1.0]])
    mix = fitted.posterior(toy.test.trajectories[:4], 0, probs, candidates=[(2, 2, 2), a])
    assert fitted.n_fallbacks_ - before == 3
    counts = np.array([fitted.class_counts_[w] for w in fitted.classes_], dtype=float)
    np.testing.assert_allclose(np.exp(mix.class_log_probs())[:3],
                               np.tile(counts / counts.sum(), (3, 1)), atol=1e-12)


def test_grids_match_posterior(fitted, toy):
    Y = toy.test.trajectories[:6]
    horizons = [T, 0, 7]
    probs = np.tile(one_hot(fitted, toy.test.words[:6])[:, None, :], (1, 3, 1))
    grid = fitted.posterior_grid(Y, horizons, probs)
    uniform = np.full((6, len(fitted.classes_)), 1.0 / len(fitted.classes_))
    log_w, full, per_horizon = fitted.iter_posterior_grid(Y, horizons, probs, None, uniform)
    np.testing.assert_allclose(full, fitted.posterior(Y, T, uniform).log_weights, atol=1e-12)
    seen = []
    for j, means, covs in per_horizon:
        one = fitted.posterior(Y, horizons[j], probs[:, j])
        np.testing.assert_allclose(log_w[:, j], one.log_weights, atol=1e-12)
        np.testing.assert_allclose(means, one.means, atol=1e-10)
        np.testing.assert_allclose(covs, one.covs[0], atol=1e-12)
        np.testing.assert_allclose(grid.mixture(j).means, one.means, atol=1e-10)
        seen.append(horizons[j])
    assert seen == sorted(horizons)


def test_posterior_ignores_points_after_the_horizon(fitted, toy):
    Y = toy.test.trajectories[:3].copy()
    a = fitted.posterior(Y, 5)
    Y[:, 5:] += 100.0
    b = fitted.posterior(Y[:, :5], 5)
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.log_weights, b.log_weights)


def test_the_online_predictor_streams_it_as_the_batch_posterior(fitted, toy):
    from topotorch.highlevel.vomp import VOMP
    from topotorch.lowlevel.base import ExpertTracker
    from topotorch.online import OnlinePredictor
    from topotorch.predictor import TopologyInformedPredictor

    model = TopologyInformedPredictor(VOMP(), fitted)
    # the fitted expert as the low level (fitting the predictor would refit it)
    model.highlevel.fit(toy.train.words, alphabet=toy.train.scene.alphabet)
    model.scene_, model.n_steps_ = toy.train.scene, T
    online = OnlinePredictor(model)
    # the MDN has no incremental form of its own: the online predictor tracks it through
    # the default, the posterior of the whole prefix at every point
    assert type(fitted.tracker()) is ExpertTracker
    Y = toy.test.trajectories[0]
    for t in range(1, T + 1):
        pred = online.update(Y[t - 1])
        batch = model.posterior(Y[None, :t], t)
        np.testing.assert_allclose(pred.mixture.log_weights, batch.log_weights, atol=1e-8)
        np.testing.assert_allclose(pred.mixture.means, batch.means, atol=1e-8)


# ----------------------------------------------------------------------------- files


def test_save_load_round_trip(fitted, toy, tmp_path):
    fitted.tau_scores_ = {0.5: -1.0, 1.0: -0.5}
    fitted.tau_source_ = "validation"
    fitted.tau_ = 0.5
    try:
        path = tmp_path / "mdn.pt"
        fitted.save(path)
        raw = torch.load(path, weights_only=True)  # plain data: no pickled code
        assert (raw["format"], raw["kind"]) == ("topotorch-model", "component")
        d = fitted.to_dict()
        assert d["version"] == FORMAT_VERSION == 2
        assert d["classes"] == [list(w) for w in fitted.classes_]
        loaded = ClassConditionedMDN.load(path)
        assert loaded.get_params() == fitted.get_params()
        assert loaded.classes_ == fitted.classes_
        assert (loaded.tau_, loaded.tau_source_, loaded.tau_scores_) == (
            0.5, "validation", {0.5: -1.0, 1.0: -0.5})
        Y = toy.test.trajectories[:6]
        probs = np.full((6, len(fitted.classes_)), 1.0 / len(fitted.classes_))
        for t in (0, 7, T):
            a, b = fitted.posterior(Y, t, probs), loaded.posterior(Y, t, probs)
            np.testing.assert_array_equal(a.log_weights, b.log_weights)
            np.testing.assert_array_equal(a.means, b.means)
            np.testing.assert_array_equal(a.covs, b.covs)
    finally:
        fitted.tau_ = 1.0
        del fitted.tau_scores_, fitted.tau_source_


def test_the_model_bundle_stores_it(fitted, tmp_path):
    from topotorch.io import load_file, save_file

    save_file(tmp_path / "m.pt", "test", {"lowlevel": fitted})
    back = load_file(tmp_path / "m.pt", "test")["lowlevel"]
    np.testing.assert_array_equal(back.engine_.means_, fitted.engine_.means_)


def test_corrupt_truncated_foreign_and_old_files(fitted, tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(os.urandom(256))
    with pytest.raises(ModelFileError, match="garbage.pt"):
        ClassConditionedMDN.load(garbage)
    good = tmp_path / "good.pt"
    fitted.save(good)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(good.read_bytes()[:300])
    with pytest.raises(ModelFileError, match="cut.pt"):
        ClassConditionedMDN.load(cut)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(ModelFileError, match="foreign.pt"):
        ClassConditionedMDN.load(foreign)
    for version in (1, 99):  # 1: the per-step MDN this one replaced
        with pytest.raises(ModelFileError, match=f"v.pt: .* version {version}"):
            ClassConditionedMDN.from_dict({**fitted.to_dict(), "version": version}, "v.pt")
    broken = fitted.to_dict()
    del broken["state_dict"]["head_diag.weight"]
    with pytest.raises(ModelFileError, match="malformed"):
        ClassConditionedMDN.from_dict(broken)
    with pytest.raises(ModelFileError, match="malformed"):
        ClassConditionedMDN.from_dict({**fitted.to_dict(),
                                       "params": {**fitted.get_params(), "rank": -1}})


def test_a_version_1_file_loads(fitted, toy, tmp_path):
    """Version 1 files may name the package as the module (before the split) and store
    ``lr``, ``seed``, ``accelerator`` and ``devices`` (before the renames and the
    trainer mapping)."""
    from topotorch.io import FORMAT, encode

    d = fitted.to_dict()
    renamed = {"learning_rate": "lr", "random_state": "seed"}
    params = {renamed.get(k, k): v for k, v in d["params"].items() if k != "trainer"}
    old = {**d, "params": {**params, "accelerator": "cpu", "devices": 1}}
    component = {"__object__": "topotorch.lowlevel.mdn:ClassConditionedMDN",
                 "data": encode(old)}
    torch.save({"format": FORMAT, "format_version": 1, "kind": "component",
                "payload": {"__dict__": {"component": component}}}, tmp_path / "old.pt")
    back = ClassConditionedMDN.load(tmp_path / "old.pt")
    assert back.get_params() == {**fitted.get_params(),
                                 "trainer": {"accelerator": "cpu", "devices": 1}}
    Y = toy.test.trajectories[:6]
    probs = np.full((6, len(fitted.classes_)), 1.0 / len(fitted.classes_))
    a, b = fitted.posterior(Y, 7, probs), back.posterior(Y, 7, probs)
    np.testing.assert_array_equal(a.log_weights, b.log_weights)
    np.testing.assert_array_equal(a.means, b.means)


# ----------------------------------------------------------------------------- conventions


def test_same_seed_same_parameters_and_no_files(toy, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    X, words = toy.train.trajectories[:80], toy.train.words[:80]
    tiny = dict(hidden_sizes=(8,), embedding_dim=4, rank=2, n_basis=4, max_epochs=3,
                batch_size=16, trainer={"accelerator": "cpu"})
    deterministic_before = torch.are_deterministic_algorithms_enabled()
    threads_before = torch.get_num_threads()
    a = ClassConditionedMDN(**tiny, random_state=5).fit(X, words)
    b = ClassConditionedMDN(**tiny, random_state=5).fit(X, words)
    c = ClassConditionedMDN(**tiny, random_state=6).fit(X, words)
    sa, sb, sc = (m.network_.state_dict() for m in (a, b, c))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    assert a.best_val_nll_ == b.best_val_nll_
    assert list(tmp_path.iterdir()) == []  # no lightning_logs or checkpoints
    assert torch.are_deterministic_algorithms_enabled() == deterministic_before
    assert torch.get_num_threads() == threads_before


def test_small_classes_are_skipped_with_a_warning(toy, caplog):
    X = toy.train.trajectories[:60]
    words = list(toy.train.words[:60])
    words[0] = (2, 2, 2)  # a class of one trajectory
    with caplog.at_level(logging.WARNING):
        model = ClassConditionedMDN(hidden_sizes=(8,), rank=2, n_basis=4, max_epochs=1,
                                    min_class_size=2, trainer={"accelerator": "cpu"}).fit(X, words)
    assert (2, 2, 2) not in model.classes_
    assert "(2, 2, 2)" in caplog.text
    assert np.isinf(model.nll(X[:1], words[:1])[0])


def test_a_class_smaller_than_k_starts_from_the_pooled_shape(toy):
    X = toy.train.trajectories[:60]
    words = list(toy.train.words[:60])
    words[0] = (2, 2, 2)  # a class of one trajectory: three components on one track
    model = ClassConditionedMDN(**{**TINY, "max_epochs": 2}, min_class_size=1).fit(X, words)
    c = model.classes_.index((2, 2, 2))
    _, means, covs = dense_components(model)
    ks = np.flatnonzero(model.component_class_ == c)
    np.testing.assert_allclose(means[ks], np.tile(X[0].reshape(-1), (3, 1)), atol=1e-3)
    # not a point mass: the spread of the other classes' components
    assert np.trace(covs[ks[0]]) > 0.1 * np.median(np.trace(covs, axis1=1, axis2=2))
    mix = model.posterior(toy.test.trajectories[:4], 5)
    assert np.isfinite(mix.means).all() and np.isfinite(mix.log_weights).all()


def test_the_conditional_objective_trains(toy):
    params = {**TINY, "max_epochs": 3, "objective": "conditional"}
    model = ClassConditionedMDN(**params).fit(
        toy.train.trajectories, toy.train.words, X_val=toy.val.trajectories,
        words_val=toy.val.words)
    assert np.isfinite(model.best_val_nll_) and model.n_epochs_ >= 1
    mix = model.posterior(toy.test.trajectories[:5], 7)
    assert np.isfinite(mix.means).all()


@pytest.mark.parametrize("bad", [
    {"n_components": 0}, {"rank": -1}, {"rank": 1.5}, {"basis": "wavelet"}, {"n_basis": 3},
    {"objective": "map"}, {"learn_location": 1}, {"monitor": "fde"},
    {"min_scale": 0.0}, {"obs_noise": 0.0}, {"obs_noise": float("nan")},
    {"class_weighting": "bayes"}, {"tau": -1.0}, {"tau": "best"}, {"hidden_sizes": (0,)},
    {"embedding_dim": 0}, {"val_fraction": 1.0}, {"max_epochs": -1}, {"patience": 0},
    {"learning_rate": 0.0}, {"weight_decay": -1.0}, {"batch_size": 0}, {"noise_in_fit": "yes"},
])
def test_bad_params_are_config_errors(bad, toy):
    with pytest.raises(ConfigError, match=next(iter(bad))):
        ClassConditionedMDN(**bad).fit(toy.train.trajectories[:20], toy.train.words[:20])


def test_set_params():
    model = ClassConditionedMDN().set_params(rank=3)
    assert model.get_params()["rank"] == 3
    with pytest.raises(ConfigError, match="ranks"):
        model.set_params(ranks=3)


def test_bad_input_errors(fitted, toy):
    Y = toy.test.trajectories[:2]
    with pytest.raises(DataError, match="horizons must lie in"):
        fitted.posterior(Y, T + 1)
    with pytest.raises(DataError, match="class_probs must have shape"):
        fitted.posterior(Y, 2, np.ones((2, 5)))
    with pytest.raises(DataError, match="finite and >= 0"):
        fitted.posterior(Y, 2, np.full((2, len(fitted.classes_)), -1.0))
    bad = Y.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(DataError, match=r"queries \[1\]"):
        fitted.posterior(bad, 2)
    with pytest.raises(DataError, match="shape"):
        ClassConditionedMDN().fit(np.zeros((4, 3)), [()] * 4)
    with pytest.raises(DataError, match="non-finite"):
        ClassConditionedMDN().fit(bad, [(), ()])
    with pytest.raises(ValueError, match="not fitted"):
        ClassConditionedMDN().posterior(Y, 0)
