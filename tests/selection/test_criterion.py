"""The prediction criterion, and the choices on validation scored by it: the trajectory
basis and its size, the naive GMM's structure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from topotorch.data.toy import make_toy_dataset
from topotorch.errors import ConfigError
from topotorch.io import load_file, save_file
from topotorch.lowlevel.basis import N_BASIS_GRID, basis_candidates
from topotorch.lowlevel.covariance import AUTO_STRUCTURES
from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
from topotorch.pipeline import train
from topotorch.selection import (
    mixture_prediction_scores,
    prediction_horizons,
    prediction_scores,
)

# Counts and covariance structure pinned (fixed, full) where a test is about the basis or
# the naive GMM's structure: the defaults choose them on validation as well.
PINNED = {ClassGMM: {"allocation": "fixed", "covariance": "full"},
          NaiveGMM: {"covariance": "full"}}

@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(240, seed=1)


def test_basis_candidates_cover_the_grid_below_T():
    assert basis_candidates("auto", "auto", 50) == [
        ("none", None), *(("bspline", n) for n in N_BASIS_GRID)]
    assert basis_candidates("auto", 8, 50, ("none", "dct")) == [("none", None), ("dct", 8)]
    assert basis_candidates("dct", "auto", 12) == [("dct", 6), ("dct", 10)]
    # a grid that does not fit T: the largest size short of T for a fixed basis
    assert basis_candidates("bspline", "auto", 5) == [("bspline", 4)]
    # ... and only "none" for auto (a basis of T functions spans everything)
    assert basis_candidates("auto", "auto", 5) == [("none", None)]
    assert basis_candidates("none", "auto", 50) == [("none", None)]


@pytest.mark.parametrize("cls", [ClassGMM, NaiveGMM])
def test_auto_basis_keeps_the_validation_best_and_equals_that_fit(toy, cls):
    X, w = toy.train.trajectories, toy.train.words
    Xv, wv = toy.val.trajectories, toy.val.words
    model = cls(**PINNED[cls], basis="auto", n_basis="auto").fit(X, w, X_val=Xv, words_val=wv)
    labels = ["none", *(f"bspline-{n}" for n in N_BASIS_GRID)]
    assert list(model.basis_scores_) == labels and model.basis_source_ == "validation"
    best = max(labels, key=lambda k: model.basis_scores_[k])
    assert (model.basis_ if model.basis_ == "none" else f"{model.basis_}-{model.n_basis_}") == best
    # the settings stay as given (a clone chooses again); the fitted state is the winner's
    assert (model.basis, model.n_basis) == ("auto", "auto")
    fixed = {"basis": "none"} if best == "none" else {"basis": "bspline",
                                                       "n_basis": int(best.split("-")[1])}
    direct = cls(**PINNED[cls], **fixed).fit(X, w, X_val=Xv, words_val=wv)
    np.testing.assert_array_equal(model.means_, direct.means_)
    np.testing.assert_array_equal(model.covariances_, direct.covariances_)
    # the score it was chosen by is how well the kept model predicts the validation tracks
    got = prediction_scores(model, Xv, prediction_horizons(Xv.shape[1])).mean()
    assert got == pytest.approx(model.basis_scores_[best], rel=1e-12)
    Y = toy.test.trajectories[:5]
    np.testing.assert_array_equal(model.posterior_grid(Y, [3, 20]).means,
                                  direct.posterior_grid(Y, [3, 20]).means)


def test_auto_basis_without_validation_uses_the_first_candidate(toy, caplog):
    X, w = toy.train.trajectories, toy.train.words
    with caplog.at_level("INFO"):
        model = ClassGMM(**PINNED[ClassGMM], basis="auto", n_basis="auto").fit(X, w)
    assert (model.basis_, model.n_basis_, model.basis_source_) == ("none", None, "default")
    assert "no validation tracks to choose the trajectory basis on" in caplog.text
    fixed = ClassGMM(**PINNED[ClassGMM], basis="bspline", n_basis=6).fit(X, w)
    assert (fixed.basis_, fixed.n_basis_, fixed.basis_source_) == ("bspline", 6, "given")


def test_mixture_prediction_scores_are_the_conditional_density_of_the_future(toy):
    from scipy.stats import multivariate_normal

    X, Xv = toy.train.trajectories, toy.val.trajectories[:6]
    naive = NaiveGMM(n_components=3, covariance="full", basis="none", pooling="none").fit(X)
    hs = [5, 17, 30]
    w = np.exp(naive.component_log_weights_)
    got = mixture_prediction_scores(Xv, w, naive.means_, naive.covariances_,
                                    naive.obs_noise, hs)
    # the fitted expert's own criterion gives the same numbers
    np.testing.assert_allclose(got, prediction_scores(naive, Xv, hs), rtol=1e-9)
    # ... and so do plain densities: log p(x) - log p(x_{1..t}), per coordinate predicted
    t_all, flat = Xv.shape[1], Xv.reshape(len(Xv), -1)
    cov = naive.covariances_ + naive.obs_noise * np.eye(2 * t_all)

    def log_mix(x, d):
        dens = [np.log(w[k]) + multivariate_normal(naive.means_[k, :d], cov[k, :d, :d])
                .logpdf(x[:d]) for k in range(len(w))]
        return np.logaddexp.reduce(dens)

    for i in range(len(Xv)):
        want = np.mean([(log_mix(flat[i], 2 * t_all) - log_mix(flat[i], 2 * h))
                        / (2 * (t_all - h)) for h in hs])
        assert got[i] == pytest.approx(want, rel=1e-8)


def test_naive_auto_covariance_is_its_own_validation_choice(toy):
    X = toy.train.trajectories
    Xv = toy.val.trajectories
    naive = NaiveGMM(n_components=4, covariance="auto", basis="none").fit(X, X_val=Xv)
    assert naive.auto_source_ == "validation"
    assert set(naive.auto_scores_) == set(AUTO_STRUCTURES) == {"full", "diag", "tied", "shrunk",
                                                               "lowrank"}
    assert naive.covariance_ == max(naive.auto_scores_, key=naive.auto_scores_.get)
    direct = NaiveGMM(n_components=4, covariance=naive.covariance_, basis="none").fit(
        X, X_val=Xv)
    np.testing.assert_array_equal(naive.covariances_, direct.covariances_)
    # each structure's score is how well that fit predicts the validation tracks
    hs = prediction_horizons(X.shape[1])
    for structure, score in naive.auto_scores_.items():
        own = NaiveGMM(n_components=4, covariance=structure, basis="none",
                       pooling="none").fit(X)
        want = mixture_prediction_scores(Xv, np.exp(own.component_log_weights_), own.means_,
                                         own.covariances_, own.obs_noise, hs).mean()
        assert score == pytest.approx(want, rel=1e-9)
    # without validation: a seeded holdout of the training tracks
    held = NaiveGMM(n_components=4, covariance="auto", basis="none").fit(X)
    assert held.auto_source_ == "holdout" and held.covariance_ in held.auto_scores_
    with pytest.raises(ConfigError, match="auto_candidates must be a non-empty list"):
        NaiveGMM(covariance="auto", auto_candidates=("full", "bogus")).fit(X)


def test_matching_passes_the_auto_settings_on(toy):
    X, w = toy.train.trajectories, toy.train.words
    ours = ClassGMM(allocation="fixed", covariance="auto", basis="auto", n_basis="auto").fit(
        X, w, X_val=toy.val.trajectories, words_val=toy.val.words)
    naive = NaiveGMM.matching(ours)
    assert (naive.covariance, naive.basis, naive.n_basis) == ("auto", "auto", "auto")
    assert naive.n_components == ours.n_components_
    assert naive.get_params()["basis_candidates"] == ours.basis_candidates


@pytest.mark.parametrize("params, key", [
    ({"basis": "auto", "basis_candidates": ("none", "spline")}, "basis_candidates must be"),
    ({"basis": "auto", "basis_candidates": ()}, "basis_candidates must be"),
    ({"basis": "auto", "n_basis": 3}, "n_basis must be >= 4 for basis='bspline'"),
    ({"basis": "bspline", "n_basis": "many"}, "n_basis must be an integer >= 2 or 'auto'"),
])
def test_bad_auto_basis_settings_are_config_errors(toy, params, key):
    with pytest.raises(ConfigError, match=key):
        ClassGMM(**params).fit(toy.train.trajectories[:30], toy.train.words[:30])


def test_auto_models_round_trip_through_a_model_file(toy, tmp_path):
    X, w = toy.train.trajectories, toy.train.words
    ours = ClassGMM(**PINNED[ClassGMM], basis="auto", n_basis="auto").fit(
        X, w, X_val=toy.val.trajectories, words_val=toy.val.words)
    save_file(tmp_path / "m.pt", "test", {"ours": ours})
    back = load_file(tmp_path / "m.pt", kind="test")["ours"]
    assert (back.basis_, back.n_basis_, back.basis_scores_) == (
        ours.basis_, ours.n_basis_, ours.basis_scores_)
    Y = toy.test.trajectories[:4]
    np.testing.assert_array_equal(back.posterior_grid(Y, [0, 10]).means,
                                  ours.posterior_grid(Y, [0, 10]).means)


def test_the_per_class_run_chooses_on_validation_and_records_it(tmp_path):
    from tests.pipeline.test_run import compose_train, tiny

    cfg = compose_train(tiny("vomp", "per_class", "dataset.n=100", "evaluation.n_samples=0",
                             "evaluation.n_resamples=200"))
    assert (cfg.lowlevel.basis, cfg.lowlevel.n_basis, cfg.lowlevel.covariance,
            cfg.lowlevel.allocation) == ("auto", "auto", "auto", "validation")
    train(cfg, output_dir=tmp_path)
    chosen = json.loads((tmp_path / "metrics.json").read_text())["chosen"]
    for part in ("lowlevel", "baseline.naive"):
        assert chosen[part]["basis_source"] == "validation"
        assert set(chosen[part]["basis_scores"]) >= {"none", "bspline-6"}
        assert chosen[part]["pooling_source"] == "validation"
    assert chosen["lowlevel"]["allocation_source"]
    assert chosen["baseline.naive"]["covariance"] in AUTO_STRUCTURES
    assert chosen["lowlevel"]["n_components"] == chosen["baseline.naive"]["n_components"]


def test_the_baseline_chooses_at_the_protocol_horizons(toy):
    """NaivePredictor passes its validation horizons to the expert, as the topology-informed
    predictor does, so ours and the baseline choose by one criterion."""
    from topotorch.predictor import NaivePredictor

    def naive():
        return NaiveGMM(n_components=3, covariance="full", basis="none")

    at_8 = NaivePredictor(naive(), validation_horizons=[8]).fit(toy.train, toy.val).expert
    assert at_8.pooling_source_ == "validation"
    want = prediction_scores(at_8, toy.val.trajectories, [8]).mean()
    assert at_8.pooling_scores_[at_8.pooling_kappa_] == pytest.approx(want, rel=1e-10)
    default = NaivePredictor(naive()).fit(toy.train, toy.val).expert
    hs = prediction_horizons(toy.val.n_steps)
    want = prediction_scores(default, toy.val.trajectories, hs).mean()
    assert default.pooling_scores_[default.pooling_kappa_] == pytest.approx(want, rel=1e-10)
    assert at_8.pooling_scores_ != default.pooling_scores_
