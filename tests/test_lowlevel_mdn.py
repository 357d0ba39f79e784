"""ClassConditionedMDN: shapes, numerics, class handling, training, checkpoints, determinism."""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest
import torch

from topotorch.data.toy import make_toy_dataset
from topotorch.errors import ModelFileError
from topotorch.lowlevel.mdn import (
    ClassConditionedMDN,
    MDNNetwork,
    horizon_inputs,
    mixture_distribution,
    trajectory_log_prob,
)
from topotorch.lowlevel.mixture import TrajectoryMixture

T = 20
TINY = dict(
    hidden_sizes=(64, 64),
    embedding_dim=8,
    max_epochs=60,
    batch_size=64,
    patience=8,
    accelerator="cpu",
    seed=0,
)


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(400, seed=0, n_steps=T)


@pytest.fixture(scope="module")
def fitted(toy):
    return ClassConditionedMDN(**TINY).fit(toy.train.trajectories, toy.train.words)


@pytest.fixture(scope="module")
def untrained(toy):
    return ClassConditionedMDN(**{**TINY, "max_epochs": 0}).fit(
        toy.train.trajectories, toy.train.words
    )


def one_hot(model, words):
    index = {w: i for i, w in enumerate(model.classes_)}
    probs = np.zeros((len(words), len(model.classes_)))
    probs[np.arange(len(words)), [index[w] for w in words]] = 1.0
    return probs


def top_ade(mix: TrajectoryMixture, truth: np.ndarray) -> np.ndarray:
    best = mix.means[np.arange(mix.batch_size), mix.top_component()]
    return np.linalg.norm(best - truth, axis=-1).mean(axis=1)


def test_learned_attributes(fitted, toy):
    counts = toy.train.class_counts()
    assert set(fitted.classes_) == set(counts)
    assert fitted.class_counts_ == {w: counts[w] for w in fitted.classes_}
    assert fitted.n_steps_ == T
    assert fitted.n_components_ == 3 * len(counts)
    assert 1 <= fitted.n_epochs_ <= TINY["max_epochs"]
    assert np.isfinite(fitted.best_val_nll_)


def test_posterior_shapes_and_component_classes(fitted, toy):
    Y = toy.test.trajectories[:7]
    mix = fitted.posterior(Y, 5)
    k, c = 3, len(fitted.classes_)
    assert mix.log_weights.shape == (7, c * k)
    assert mix.means.shape == (7, c * k, T, 2)
    assert mix.covs.shape == (7, c * k, T, 2, 2)
    assert mix.component_class.tolist() == np.repeat(np.arange(c), k).tolist()
    assert mix.classes == fitted.classes_


def test_every_horizon_is_finite_normalised_and_floored(fitted, toy):
    Y = toy.test.trajectories[:10]
    floor = fitted.min_scale
    for t in range(T + 1):
        mix = fitted.posterior(Y, t)
        for a in (mix.log_weights, mix.means, mix.covs):
            assert np.isfinite(a).all(), t
        np.testing.assert_allclose(np.exp(mix.log_weights).sum(axis=1), 1.0, atol=1e-12)
        stds = np.sqrt(np.diagonal(mix.covs, axis1=-2, axis2=-1))
        # The floor is added in float32 inside the network.
        assert (stds >= floor * (1 - 1e-5)).all(), t
        assert (np.linalg.eigvalsh(mix.covs) > 0).all(), t


def test_floor_binds_when_large(toy):
    model = ClassConditionedMDN(**{**TINY, "max_epochs": 0, "min_scale": 2.0})
    model.fit(toy.train.trajectories, toy.train.words)
    mix = model.posterior(toy.test.trajectories[:4], 3)
    stds = np.sqrt(np.diagonal(mix.covs, axis1=-2, axis2=-1))
    assert (stds >= 2.0 * (1 - 1e-5)).all()
    # Correlation is bounded, so the blocks stay well conditioned.
    assert (np.linalg.eigvalsh(mix.covs)[..., 0] >= 0.05 * 4.0 * (1 - 1e-4)).all()


def test_zero_probability_class_gets_exactly_zero_weight(fitted, toy):
    Y = toy.test.trajectories[:6]
    probs = np.full((6, len(fitted.classes_)), 1.0 / len(fitted.classes_))
    probs[:, 1] = 0.0
    for t in (0, 4, T):
        mix = fitted.posterior(Y, t, probs)
        w = np.exp(mix.log_weights)
        assert (w[:, mix.component_class == 1] == 0.0).all()
        assert (w[:, mix.component_class != 1] > 0.0).all()
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
        assert not np.isnan(mix.log_weights).any()


def test_candidates_are_mapped_reduced_and_unmodelled_lose_mass(fitted, toy):
    Y = toy.test.trajectories[:3]
    a, b = fitted.classes_[0], fitted.classes_[1]
    unknown = (2, 2, 2)
    # Unreduced spelling of b, a class with no model, and a.
    cands = [(*b, 1, -1), unknown, a]
    probs = np.array([[0.2, 0.5, 0.3]] * 3)
    mix = fitted.posterior(Y, 0, probs, candidates=cands)
    cls = np.exp(mix.class_log_probs())
    np.testing.assert_allclose(cls[:, 0], 0.3 / 0.5, atol=1e-12)
    np.testing.assert_allclose(cls[:, 1], 0.2 / 0.5, atol=1e-12)
    assert (cls[:, 2:] == 0).all()


def test_no_modelled_mass_falls_back_to_class_frequencies(fitted, toy):
    Y = toy.test.trajectories[:4]
    before = fitted.n_fallbacks_
    probs = np.array([[1.0, 0.0]] * 3 + [[0.0, 1.0]])
    mix = fitted.posterior(Y, 0, probs, candidates=[(2, 2, 2), fitted.classes_[0]])
    assert fitted.n_fallbacks_ - before == 3
    counts = np.array([fitted.class_counts_[w] for w in fitted.classes_], dtype=float)
    cls = np.exp(mix.class_log_probs())
    np.testing.assert_allclose(cls[:3], np.tile(counts / counts.sum(), (3, 1)), atol=1e-12)
    np.testing.assert_allclose(cls[3, 0], 1.0, atol=1e-12)


def test_default_class_probs_are_training_frequencies_at_t0(fitted, toy):
    mix = fitted.posterior(toy.test.trajectories[:2], 0)
    counts = np.array([fitted.class_counts_[w] for w in fitted.classes_], dtype=float)
    np.testing.assert_allclose(
        np.exp(mix.class_log_probs()), np.tile(counts / counts.sum(), (2, 1)), atol=1e-6
    )


def test_prefix_evidence_informs_the_class(fitted, toy):
    test = toy.test
    index = {w: i for i, w in enumerate(fitted.classes_)}
    truth = np.array([index[w] for w in test.words])
    uniform = np.full((len(test), len(fitted.classes_)), 1.0 / len(fitted.classes_))
    late = fitted.posterior(test.trajectories, 3 * T // 4, uniform)
    assert (late.class_log_probs().argmax(axis=1) == truth).mean() > 0.85
    rows = np.arange(len(test))
    mean_log_p = {}
    for mode in ("sequential", "unconditioned", "none"):
        model = ClassConditionedMDN.from_dict(
            {**fitted.to_dict(), "params": {**fitted.get_params(), "prefix_evidence": mode}}
        )
        lp = model.posterior(test.trajectories, T // 2, uniform).class_log_probs()
        mean_log_p[mode] = lp[rows, truth].mean()
    np.testing.assert_allclose(mean_log_p["none"], np.log(1 / 3), atol=1e-6)
    # The chain-rule evidence makes the true class more probable on average.
    assert mean_log_p["sequential"] > mean_log_p["none"] + 0.2


def test_training_reduces_held_out_nll(fitted, untrained, toy):
    test = toy.test
    for t in (0, T // 2):
        trained = fitted.nll(test.trajectories, test.words, t).mean()
        before = untrained.nll(test.trajectories, test.words, t).mean()
        assert trained < before - 1.0, (t, trained, before)


def test_nll_matches_the_posterior_mixture_in_metres(fitted, toy):
    test = toy.test
    X, words = test.trajectories[:8], test.words[:8]
    probs = one_hot(fitted, words)
    for t in (0, 6):
        mix = fitted.posterior(X, t, probs)
        direct = -mix.to_distribution().log_prob(torch.as_tensor(X)).numpy() / T
        np.testing.assert_allclose(fitted.nll(X, words, t), direct, rtol=1e-6, atol=1e-6)


def test_true_class_predicts_better_than_a_wrong_class(fitted, toy):
    test = toy.test
    probs = one_hot(fitted, test.words)
    wrong = np.roll(probs, 1, axis=1)
    for t in (T // 4, T // 2):
        ade_true = top_ade(fitted.posterior(test.trajectories, t, probs), test.trajectories)
        ade_wrong = top_ade(fitted.posterior(test.trajectories, t, wrong), test.trajectories)
        assert np.median(ade_true) < 0.5 * np.median(ade_wrong), t


def test_grid_matches_posterior(fitted, toy):
    Y = toy.test.trajectories[:5]
    horizons = [0, 3, T]
    probs = np.tile(one_hot(fitted, toy.test.words[:5])[:, None, :], (1, 3, 1))
    grid = fitted.posterior_grid(Y, horizons, probs)
    for i, t in enumerate(horizons):
        one = fitted.posterior(Y, t, probs[:, i])
        np.testing.assert_array_equal(grid[i].log_weights, one.log_weights)
        np.testing.assert_array_equal(grid[i].means, one.means)


def test_stream_grid_matches_posterior(fitted, toy):
    Y = toy.test.trajectories[:6]
    horizons = [T, 0, 7]
    probs = np.tile(one_hot(fitted, toy.test.words[:6])[:, None, :], (1, 3, 1))
    uniform = np.full((6, len(fitted.classes_)), 1.0 / len(fitted.classes_))
    log_w, full, per_horizon = fitted.stream_grid(Y, horizons, probs, None, uniform)
    np.testing.assert_array_equal(full, fitted.posterior(Y, T, uniform).log_weights)
    seen = []
    for j, means, covs in per_horizon:
        one = fitted.posterior(Y, horizons[j], probs[:, j])
        np.testing.assert_array_equal(log_w[:, j], one.log_weights)
        np.testing.assert_array_equal(means, one.means)
        np.testing.assert_array_equal(covs, one.covs)
        seen.append(horizons[j])
    assert seen == sorted(horizons)


def test_posterior_ignores_points_after_the_horizon(fitted, toy):
    Y = toy.test.trajectories[:3].copy()
    a = fitted.posterior(Y, 5)
    Y[:, 5:] += 100.0
    b = fitted.posterior(Y[:, :5], 5)
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.log_weights, b.log_weights)


def test_factorised_density_equals_torch_mixture():
    torch.manual_seed(3)
    net = MDNNetwork(n_classes=2, n_steps=6, n_components=3, hidden_sizes=(8,)).double()
    x = torch.randn(4, 6, 2, dtype=torch.float64)
    out = net(*horizon_inputs(x, torch.tensor([0, 2, 5, 6])), torch.tensor([0, 1, 1, 0]))
    direct = mixture_distribution(*out, full=True).log_prob(x)
    torch.testing.assert_close(trajectory_log_prob(*out, x), direct, rtol=1e-12, atol=1e-10)


def test_diag_covariance(toy):
    model = ClassConditionedMDN(**{**TINY, "max_epochs": 3, "covariance": "diag", "lr_patience": 1})
    model.fit(toy.train.trajectories, toy.train.words)
    mix = model.posterior(toy.test.trajectories[:3], 4)
    assert (mix.covs[..., 0, 1] == 0).all() and (mix.covs[..., 1, 0] == 0).all()
    assert np.isfinite(mix.log_weights).all()


def test_save_load_round_trip(fitted, toy, tmp_path):
    path = tmp_path / "mdn.pt"
    fitted.save(path)
    raw = torch.load(path, weights_only=True)
    assert raw["classes"] == [list(w) for w in fitted.classes_]
    loaded = ClassConditionedMDN.load(path)
    assert loaded.get_params() == fitted.get_params()
    assert loaded.classes_ == fitted.classes_
    Y = toy.test.trajectories[:6]
    probs = np.full((6, len(fitted.classes_)), 1.0 / len(fitted.classes_))
    for t in (0, 7, T):
        a, b = fitted.posterior(Y, t, probs), loaded.posterior(Y, t, probs)
        np.testing.assert_array_equal(a.log_weights, b.log_weights)
        np.testing.assert_array_equal(a.means, b.means)
        np.testing.assert_array_equal(a.covs, b.covs)
    again = ClassConditionedMDN.from_dict(fitted.to_dict())
    np.testing.assert_array_equal(again.posterior(Y, 7).means, fitted.posterior(Y, 7).means)


def test_corrupt_truncated_and_foreign_files(fitted, tmp_path):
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
    wrong_version = tmp_path / "v99.pt"
    torch.save({**fitted.to_dict(), "version": 99}, wrong_version)
    with pytest.raises(ModelFileError, match="version 99"):
        ClassConditionedMDN.load(wrong_version)
    broken = fitted.to_dict()
    del broken["state_dict"]["trunk.0.weight"]
    with pytest.raises(ModelFileError, match="malformed"):
        ClassConditionedMDN.from_dict(broken)


def test_same_seed_same_parameters_and_no_files(toy, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    X, words = toy.train.trajectories[:80], toy.train.words[:80]
    tiny = dict(hidden_sizes=(16,), embedding_dim=4, max_epochs=3, batch_size=16)
    deterministic_before = torch.are_deterministic_algorithms_enabled()
    threads_before = torch.get_num_threads()
    a = ClassConditionedMDN(**tiny, seed=5, accelerator="cpu").fit(X, words)
    b = ClassConditionedMDN(**tiny, seed=5, accelerator="cpu").fit(X, words)
    c = ClassConditionedMDN(**tiny, seed=6, accelerator="cpu").fit(X, words)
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
    with caplog.at_level(logging.WARNING, logger="topotorch.lowlevel.mdn"):
        model = ClassConditionedMDN(
            hidden_sizes=(8,), max_epochs=1, min_class_size=2, accelerator="cpu"
        ).fit(X, words)
    assert (2, 2, 2) not in model.classes_
    assert "(2, 2, 2)" in caplog.text
    assert np.isinf(model.nll(X[:1], words[:1])[0])


def test_bad_input_errors(fitted, toy):
    Y = toy.test.trajectories[:2]
    with pytest.raises(ValueError, match="t_obs must be in"):
        fitted.posterior(Y, T + 1)
    with pytest.raises(ValueError, match="class_probs must have shape"):
        fitted.posterior(Y, 2, np.ones((2, 5)))
    with pytest.raises(ValueError, match="finite and >= 0"):
        fitted.posterior(Y, 2, np.full((2, len(fitted.classes_)), -1.0))
    bad = Y.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"queries \[1\]"):
        fitted.posterior(bad, 2)
    with pytest.raises(ValueError, match="shape"):
        ClassConditionedMDN().fit(np.zeros((4, 3)), [()] * 4)
    with pytest.raises(ValueError, match="covariance"):
        ClassConditionedMDN(covariance="full").fit(Y, [(), ()])
    with pytest.raises(ValueError, match="not fitted"):
        ClassConditionedMDN().posterior(Y, 0)


def test_validation_tracks_choose_the_epoch(toy, caplog):
    from topotorch.lowlevel._mdn_data import VAL_HORIZONS, MDNDataModule
    from topotorch.lowlevel.mdn import MDNSystem

    train, val = toy.train, toy.test  # any split not trained on serves as validation here
    params = {**TINY, "max_epochs": 6, "patience": 2}
    model = ClassConditionedMDN(**params).fit(
        train.trajectories, train.words, X_val=val.trajectories[:50], words_val=val.words[:50]
    )
    assert model.validation_source_ == "validation"
    # every training track trains; the validation NLL that kept the epoch is X_val's
    index = {w: i for i, w in enumerate(model.classes_)}
    norm = lambda x: ((x - model.center_) / model.scale_).astype(np.float32)  # noqa: E731
    data = MDNDataModule(
        norm(train.trajectories), np.array([index[w] for w in train.words]),
        X_val=norm(val.trajectories[:50]), labels_val=np.array([index[w] for w in val.words[:50]]),
        seed=params["seed"],
    )
    assert len(data.train_set) == len(train) and len(data.val_set) == 50 * VAL_HORIZONS
    system = MDNSystem(model.network_).eval()
    with torch.no_grad():
        nll = torch.cat([system.nll(*batch) for batch in data.val_dataloader()]).mean()
    assert float(nll) == pytest.approx(model.best_val_nll_, rel=1e-5)
    assert ClassConditionedMDN.from_dict(model.to_dict()).validation_source_ == "validation"
    # without X_val (or with no usable track) the internal holdout validates
    plain = ClassConditionedMDN(**{**params, "max_epochs": 1}).fit(train.trajectories, train.words)
    assert plain.validation_source_ == "holdout"
    with caplog.at_level(logging.INFO, logger="topotorch.lowlevel.mdn"):
        other = ClassConditionedMDN(**{**params, "max_epochs": 1}).fit(
            train.trajectories, train.words, X_val=val.trajectories[:3], words_val=[(9, 9)] * 3
        )
    assert other.validation_source_ == "holdout"
    assert "no usable validation tracks" in caplog.text
