"""The conditional MDN: p(future | observed prefix, h) and its naive twin."""

from __future__ import annotations

import csv
import logging

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

import topotorch
from topotorch.data import make_toy_dataset
from topotorch.errors import ConfigError, DataError, ModelFileError
from topotorch.highlevel import VOMP
from topotorch.lowlevel import TrajectoryMixture
from topotorch.lowlevel.basis import future_basis
from topotorch.lowlevel.mdn import ConditionalMDN, ConditionalMDNNetwork, NaiveMDN
from topotorch.lowlevel.mdn.features import agent_frame, to_frame, to_world
from topotorch.lowlevel.mdn.network import future_log_prob, future_projection
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor

SMALL = {"n_components": 2, "n_basis": 4, "hidden_sizes": (32,), "history": 4,
         "max_epochs": 8, "patience": 8, "batch_size": 128, "train_step": 0.1,
         "frame": "heading"}


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(240, seed=3, n_steps=20)


@pytest.fixture(scope="module")
def model(toy, tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("curves")
    low = ConditionalMDN(**SMALL, log_dir=str(log_dir))
    fitted = TopologyInformedPredictor(VOMP(epsilon=0.001, max_context=2), low).fit(
        toy.train, toy.val)
    return fitted, log_dir


@pytest.fixture(scope="module")
def naive(toy, model):
    return NaivePredictor(NaiveMDN.matching(model[0].lowlevel)).fit(toy.train, toy.val)


# ------------------------------------------------------------------ the density
@pytest.mark.parametrize("n_future", [12, 4, 3])
def test_the_future_density_is_the_dense_gaussian(n_future):
    """With a future shorter than the basis too (q < J): N(Phi mu, Phi S Phi^T + s2 I)."""
    rng = np.random.default_rng(0)
    net = ConditionalMDNNetwork(5, [0, 0, 0, 1, 1, 1], 4, 2).double()
    torch.manual_seed(0)
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.3)
    phi, q = future_projection(future_basis(n_future, 4))
    assert np.allclose(phi.T @ phi, n_future * np.diag([1.0] * q + [0.0] * (4 - q)))
    u = rng.normal(size=(3, n_future, 2))
    coef = np.einsum("ij,bia->bja", phi, u).reshape(3, -1) / n_future
    mask = np.zeros(8)
    mask[:2 * q] = 1.0
    perp2 = (u ** 2).sum((1, 2)) - n_future * (coef ** 2).sum(1)
    out = net(torch.randn(3, 5, dtype=torch.float64))
    lp = future_log_prob(out, torch.tensor(coef), torch.tensor(mask).expand(3, -1),
                         torch.full((3,), float(n_future), dtype=torch.float64),
                         torch.tensor(perp2)).detach().numpy()
    p2 = np.kron(phi, np.eye(2))
    cov = out.coef_cov().detach().numpy()
    mu = out.coef_mean.detach().numpy().reshape(3, 6, -1)
    s2 = out.noise_var.detach().numpy()
    for b, k in np.ndindex(3, 6):
        dense = multivariate_normal(p2 @ mu[b, k],
                                    p2 @ cov[b, k] @ p2.T + s2[b, k] * np.eye(2 * n_future))
        assert lp[b, k] == pytest.approx(dense.logpdf(u[b].ravel()), rel=1e-9, abs=1e-9)


def test_within_class_weights_sum_to_one_per_class():
    net = ConditionalMDNNetwork(5, [0, 0, 1, 2, 2, 2], 4, 2)
    out = net(torch.randn(4, 5))
    for members in ([0, 1], [2], [3, 4, 5]):
        assert torch.allclose(out.log_pi[:, members].exp().sum(-1), torch.ones(4))
    with pytest.raises(ValueError, match="every class"):
        ConditionalMDNNetwork(5, [0, 2], 4, 2)


def test_components_are_shared_out_in_proportion_to_the_classes():
    from topotorch.lowlevel.mdn.estimator import allocate_components

    assert allocate_components(np.array([800, 150, 50]), 3, "proportional").tolist() == [6, 2, 1]
    assert allocate_components(np.array([5, 5]), 3, "proportional").tolist() == [3, 3]
    assert allocate_components(np.array([1, 100]), 2, "fixed").tolist() == [2, 2]


def test_the_frame_and_its_inverse():
    rng = np.random.default_rng(1)
    Y = rng.normal(size=(5, 6, 2))
    origin, rot = agent_frame(Y, 4, rotate=True)
    assert np.allclose(origin, Y[:, 3])
    local = to_frame(Y, origin, rot)
    assert np.allclose(local[:, 3], 0.0)
    assert np.allclose(local[:, 2, 1], 0.0) and (local[:, 2, 0] < 0).all()  # heading = +x
    assert np.allclose(to_world(local, origin, rot), Y)
    still = np.repeat(Y[:, :1], 6, axis=1)  # no heading: the world's axes
    assert np.allclose(agent_frame(still, 4, rotate=True)[1], np.eye(2))


# ------------------------------------------------------------------ fitting
def test_it_learns_and_logs_its_validation_curve(model):
    low, log_dir = model[0].lowlevel, model[1]
    assert low.validation_source_ == "validation"
    assert low.best_val_nll_ < low.initial_val_nll_  # the chosen epoch beats the start
    assert low.best_epoch_ >= 1
    with open(log_dir / "ConditionalMDN-heading" / "version_0" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    curve = {int(r["epoch"]): float(r["val_nll"]) for r in rows if r.get("val_nll")}
    assert sorted(curve) == list(range(low.n_epochs_))
    assert low.best_epoch_ == min(curve, key=curve.get)
    assert curve[low.best_epoch_] == pytest.approx(low.best_val_nll_, abs=1e-4)
    assert low.val_nll_history_ == pytest.approx(curve, abs=1e-4)


def test_the_training_curve_figure(model, naive, tmp_path):
    from topotorch import plots

    curves = {name: (e.val_nll_history_, e.initial_val_nll_, e.best_epoch_)
              for name, e in (("ours", model[0].lowlevel), ("naive_mdn", naive.expert))}
    fig = plots.plot_training_curves(curves, tmp_path / "training_curves.png")
    assert (tmp_path / "training_curves.png").stat().st_size > 0
    lines = fig.axes[0].get_lines()
    assert len(lines) == 6  # per model: its curve, the start, the epoch kept
    assert list(lines[0].get_xdata()) == [e + 1 for e in sorted(curves["ours"][0])]


def test_the_naive_twin_has_one_class_and_the_same_budget(model, naive):
    low, twin = model[0].lowlevel, naive.expert
    assert twin.classes_ == [] and twin.n_components_ == low.n_components_
    assert twin.get_params()["hidden_sizes"] == low.get_params()["hidden_sizes"]
    mix = naive.posterior(np.zeros((1, 5, 2)) + np.arange(5)[None, :, None] * 0.3, 5)
    assert (mix.component_class == -1).all() and mix.n_components == low.n_components_


def test_its_training_tracks_class_probabilities_are_held_out(model, toy):
    """P(h | p) of a training track comes from a high level fitted without it: the fold's
    own refit gives exactly those rows, and they differ from the in-sample ones."""
    from sklearn.base import clone

    m = model[0]
    hs = [5, 10]
    held = m.held_out_class_probs(toy.train, hs)
    inside = m.horizon_class_probs(toy.train, hs)
    assert held.shape == inside.shape and np.all(held >= 0)
    assert np.all(held.sum(-1) <= 1 + 1e-9) and not np.allclose(held, inside)
    fold = np.array_split(np.random.default_rng(0).permutation(len(toy.train)), 5)[0]
    rest = np.setdiff1d(np.arange(len(toy.train)), fold)
    high = clone(m.highlevel).fit([toy.train.words[i] for i in rest],
                                  alphabet=toy.scene.alphabet)
    part = [m.partial_words(toy.train.trajectories[i][None], 10)[0] for i in fold]
    probs = high.predict_proba(part)
    cols = [m.candidates_.index(w) for w in high.candidates_]
    assert np.allclose(held[fold][:, 1][:, cols], probs)


def test_the_frame_is_chosen_on_validation(toy, caplog):
    caplog.set_level(logging.INFO)
    low = ConditionalMDN(**{**SMALL, "frame": "auto", "max_epochs": 2}).fit(
        toy.train.trajectories, toy.train.words, X_val=toy.val.trajectories,
        words_val=toy.val.words)
    assert low.frame_ in ("heading", "world") and set(low.frame_scores_) == {"heading", "world"}
    assert "frame " + low.frame_ in caplog.text


# ------------------------------------------------------------------ prediction
@pytest.mark.parametrize("t_obs", [1, 2, 3, 11, 19, 20])
def test_a_prefix_of_any_length(model, toy, t_obs):
    m = model[0]
    Y = toy.test.trajectories[:3]
    mix = m.posterior(Y[:, :t_obs], t_obs)
    assert isinstance(mix, TrajectoryMixture) and mix.t_obs == t_obs
    assert np.allclose(mix.weights.sum(1), 1.0, atol=1e-12)
    assert np.allclose(mix.means[:, :, :t_obs], Y[:, None, :t_obs])  # the observations
    assert np.isfinite(mix.means).all() and np.isfinite(mix.covs).all()
    samples = mix.sample(4, seed=0)
    assert samples.shape == (4, 3, 20, 2) and np.isfinite(samples).all()
    if t_obs < 20:
        # the future goes on from the last observed point by about one step
        gap = np.linalg.norm(mix.means[:, :, t_obs] - Y[:, None, t_obs - 1], axis=-1)
        step = np.median(np.linalg.norm(np.diff(Y, axis=1), axis=-1))
        assert np.median(gap) < 2.0 * step
        ll = mix.to_distribution().log_prob(mix.flatten_future(Y)).numpy()
        if t_obs >= 2:
            ref = m.lowlevel.future_log_likelihood(Y, [t_obs], m.horizon_class_probs(
                toy.test.subset(np.arange(3)), [t_obs])[:, 0][:, None], m.candidates_)[:, 0]
            assert ll == pytest.approx(ref, rel=1e-4, abs=1e-3)


def test_low_rank_samples_have_the_stated_covariance(model, toy):
    mix = model[0].posterior(toy.test.trajectories[:1], 10)
    one = TrajectoryMixture(mix.log_weights[:, :1] * 0, mix.means[:, :1], mix.covs[:, :1],
                            np.array([0]), mix.classes, 10,
                            future_cov_factor=mix.future_cov_factor[:, :1],
                            future_cov_diag=mix.future_cov_diag[:, :1])
    draws = one.sample(20000, seed=1)[:, 0, 10:].reshape(20000, -1)
    g, v = one.future_cov_factor[0, 0], one.future_cov_diag[0, 0]
    cov = g @ g.T + v * np.eye(len(g))
    assert np.allclose(np.cov(draws.T), cov, atol=0.05 * np.abs(cov).max())
    assert np.allclose(one.future_scale_tril[0, 0] @ one.future_scale_tril[0, 0].T, cov)
    steps = np.arange(10, 20)
    assert np.allclose(one.covs[0, 0, steps], [cov[2 * i:2 * i + 2, 2 * i:2 * i + 2]
                                               for i in range(10)])


def test_a_one_hot_class_probability_picks_that_class(model, toy):
    low = model[0].lowlevel
    Y = toy.test.trajectories[:4]
    for c in range(len(low.classes_)):
        probs = np.zeros((4, len(low.classes_)))
        probs[:, c] = 1.0
        mix = low.posterior(Y, 8, probs, low.classes_)
        mass = np.exp(mix.class_log_probs())
        assert np.allclose(mass[:, c], 1.0)
        assert (mix.weights[:, mix.component_class != c] == 0).all()


def test_the_class_score_moves_the_weights_off_the_prior(model, toy):
    """P(h | p, prefix) is P(h | p) exp(score), renormalised: equal P(h | p) does not give
    equal class weights."""
    low = model[0].lowlevel
    c = len(low.classes_)
    mix = low.posterior(toy.test.trajectories[:8], 10, np.full((8, c), 1.0 / c), low.classes_)
    assert not np.allclose(np.exp(mix.class_log_probs()), 1.0 / c, atol=1e-3)


def test_points_after_the_horizon_are_not_read(model, toy):
    Y = toy.test.trajectories[:2].copy()
    a = model[0].lowlevel.posterior(Y, 7)
    Y[:, 7:] += 100.0
    b = model[0].lowlevel.posterior(Y, 7)
    assert np.array_equal(a.means, b.means) and np.array_equal(a.log_weights, b.log_weights)


def test_online_agrees_with_offline(model, toy, tmp_path):
    m = model[0]
    path = tmp_path / "model.pt"
    m.save(path)
    online = topotorch.OnlinePredictor(topotorch.load(path))
    y = toy.test.trajectories[0]
    for t in range(1, 12):
        mix = online.update(y[t - 1]).mixture
        batch = m.posterior(y[None, :t], t)
        assert np.allclose(mix.log_weights, batch.log_weights, atol=1e-9)
        assert np.allclose(mix.means, batch.means, atol=1e-9)


def test_a_model_file_round_trip(model, toy, tmp_path):
    low = model[0].lowlevel
    low.save(tmp_path / "mdn.pt")
    back = ConditionalMDN.load(tmp_path / "mdn.pt")
    Y = toy.test.trajectories[:3]
    a, b = low.posterior(Y, 9), back.posterior(Y, 9)
    assert np.array_equal(a.log_weights, b.log_weights) and np.array_equal(a.means, b.means)
    assert back.get_params() == low.get_params() and back.frame_ == low.frame_
    with pytest.raises(ModelFileError, match="ConditionalMDN"):
        NaiveMDN.load(tmp_path / "mdn.pt")


def test_a_file_of_the_old_whole_trajectory_mdn_says_to_retrain(model, tmp_path):
    model[0].lowlevel.save(tmp_path / "mdn.pt")
    blob = torch.load(tmp_path / "mdn.pt", weights_only=True)
    text = repr(blob)
    assert "topotorch.lowlevel.mdn.estimator:ConditionalMDN" in text

    def rename(node):
        if isinstance(node, dict):
            return {k: ("topotorch.lowlevel.mdn.estimator:ClassConditionedMDN"
                        if v == "topotorch.lowlevel.mdn.estimator:ConditionalMDN" else rename(v))
                    for k, v in node.items()}
        return node

    torch.save(rename(blob), tmp_path / "old.pt")
    with pytest.raises(ModelFileError, match=r"whole-trajectory MDN .* retrain"):
        ConditionalMDN.load(tmp_path / "old.pt")


def test_same_seed_same_network(toy):
    kw = {**SMALL, "max_epochs": 1}
    a = ConditionalMDN(**kw).fit(toy.train.trajectories, toy.train.words)
    b = ConditionalMDN(**kw).fit(toy.train.trajectories, toy.train.words)
    for (ka, va), (kb, vb) in zip(a.network_.state_dict().items(),
                                  b.network_.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(va, vb)


def test_bad_inputs(model, toy):
    low = model[0].lowlevel
    with pytest.raises(DataError, match=r"t_obs must be in \[1, T=20\]"):
        low.posterior(toy.test.trajectories[:1], 0)
    with pytest.raises(DataError, match="non-finite observed points"):
        low.posterior(np.full((1, 5, 2), np.nan), 5)
    with pytest.raises(ConfigError, match="ConditionalMDN: history must be an integer >= 2"):
        ConditionalMDN(history=1).fit(toy.train.trajectories, toy.train.words)
    with pytest.raises(ConfigError, match="no training cut"):
        ConditionalMDN(**SMALL).fit(toy.train.trajectories[:, :2], toy.train.words)
