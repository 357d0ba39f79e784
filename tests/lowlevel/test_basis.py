"""Trajectory bases (B-spline, DCT) and the GMM experts fitted in basis weight space."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from scipy.interpolate import BSpline
from scipy.stats import multivariate_normal

import topotorch
from topotorch.data.toy import make_toy_dataset
from topotorch.errors import ConfigError
from topotorch.io import load_file, save_file
from topotorch.lowlevel.basis import (
    basis_matrix,
    check_basis,
    expansion_matrix,
    project,
    projection_matrix,
    reconstruct,
)
from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
from topotorch.pipeline import train

# Fixed counts and full covariances where a test is about the basis (the defaults choose
# both on validation, and the basis too)
PINNED = {"allocation": "fixed", "covariance": "full"}

@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(200, seed=0)


# -- the basis matrices ---------------------------------------------------------------------


@pytest.mark.parametrize("n_steps, n_basis", [(50, 10), (20, 4), (10, 10), (7, 5), (2, 2)])
def test_dct_columns_are_orthonormal_cosines(n_steps, n_basis):
    phi = basis_matrix("dct", n_steps, n_basis)
    assert phi.shape == (n_steps, n_basis) and phi.dtype == np.float64
    np.testing.assert_allclose(phi.T @ phi, np.eye(n_basis), atol=1e-12)
    np.testing.assert_allclose(phi[:, 0], 1.0 / np.sqrt(n_steps))
    t = np.arange(n_steps)
    np.testing.assert_allclose(phi[:, 1], np.sqrt(2 / n_steps)
                               * np.cos(np.pi * (2 * t + 1) / (2 * n_steps)), atol=1e-14)


@pytest.mark.parametrize("n_steps, n_basis", [(50, 10), (20, 4), (10, 10), (7, 5), (100, 13)])
def test_bspline_is_a_clamped_cubic_partition_of_unity(n_steps, n_basis):
    phi = basis_matrix("bspline", n_steps, n_basis)
    assert phi.shape == (n_steps, n_basis) and phi.dtype == np.float64
    assert phi.min() >= 0.0
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, atol=1e-14)
    # endpoints interpolated: only the first (last) function is non-zero at the first (last) step
    np.testing.assert_array_equal(phi[0], np.eye(n_basis)[0])
    np.testing.assert_array_equal(phi[-1], np.eye(n_basis)[-1])
    # the same functions as scipy's B-spline design matrix on the clamped uniform knots
    knots = np.r_[np.zeros(3), np.linspace(0, 1, n_basis - 2), np.ones(3)]
    s = np.arange(n_steps) / (n_steps - 1)
    np.testing.assert_allclose(phi, BSpline.design_matrix(s, knots, 3).toarray(), atol=1e-14)
    assert np.linalg.matrix_rank(phi) == n_basis


@pytest.mark.parametrize("args, key", [
    (("bspline", 50, 3), "n_basis must be >= 4"),
    (("dct", 50, 1), "n_basis must be >= 2"),
    (("dct", 8, 9), "n_basis=9 exceeds the T=8"),
    (("bspline", 8, 9), "n_basis=9 exceeds the T=8"),
    (("bspline", 50, 5.0), "n_basis must be an integer"),
    (("dct", 50, True), "n_basis must be an integer"),
    (("dct", 1, 1), "n_steps must be an integer >= 2"),
    (("fourier", 50, 10), "basis must be one of"),
    (("none", 50, 10), "basis must be one of"),
])
def test_bad_basis_arguments_name_the_parameter(args, key):
    with pytest.raises(ConfigError, match=key):
        basis_matrix(*args)


@pytest.mark.parametrize("params, key", [
    ({"basis": "spline"}, "basis must be one of"),
    ({"basis": "bspline", "n_basis": 2}, "n_basis must be >= 4"),
    ({"basis": "dct", "n_basis": "10"}, "n_basis must be an integer"),
    ({"basis": "bspline", "time_stride": 2},
     "basis=.bspline. cannot be combined with time_stride=2"),
])
@pytest.mark.parametrize("cls", [ClassGMM, NaiveGMM])
def test_bad_gmm_basis_settings_are_config_errors(toy, cls, params, key):
    X, w = toy.train.trajectories[:40], toy.train.words[:40]
    with pytest.raises(ConfigError, match=f"{cls.__name__}: {key}"):
        cls(**params).fit(X, w)
    with pytest.raises(ConfigError, match="n_basis=60 exceeds the T=50"):
        cls(basis="dct", n_basis=60).fit(X, w)
    check_basis("none", "ignored without a basis", 5)  # basis none: n_basis is not used


def test_a_trajectory_in_the_span_is_reconstructed_exactly():
    rng = np.random.default_rng(0)
    for kind in ("bspline", "dct"):
        phi = basis_matrix(kind, 30, 8)
        W = rng.normal(size=(5, 16))
        X = reconstruct(W, phi)
        assert X.shape == (5, 30, 2)
        np.testing.assert_allclose(project(X, phi), W, atol=1e-10)
        np.testing.assert_allclose(reconstruct(project(X, phi), phi), X, atol=1e-10)
        # the time-major flattening: kron(Phi, I2) maps (wx0, wy0, wx1, ...) to (x0, y0, x1, ...)
        np.testing.assert_allclose(X.reshape(5, -1), W @ expansion_matrix(phi).T, atol=1e-12)
        np.testing.assert_allclose(X[..., 0], W[:, 0::2] @ phi.T, atol=1e-12)
        np.testing.assert_allclose(projection_matrix(phi) @ phi, np.eye(8), atol=1e-10)
    # off the span, the projection is the least-squares fit: the residual is orthogonal
    phi = basis_matrix("bspline", 30, 6)
    X = rng.normal(size=(3, 30, 2))
    resid = X - reconstruct(project(X, phi), phi)
    np.testing.assert_allclose(np.einsum("tk,ntd->nkd", phi, resid), 0.0, atol=1e-9)


# -- the GMMs in weight space ----------------------------------------------------------------


def test_tracks_in_the_span_are_modelled_without_residual():
    rng = np.random.default_rng(1)
    phi = basis_matrix("bspline", 25, 6)
    W = np.concatenate([rng.normal(size=(30, 12)), 5 + rng.normal(size=(30, 12))])
    X = reconstruct(W, phi)
    words = [(1,)] * 30 + [(2,)] * 30
    model = ClassGMM(**PINNED, basis="bspline", n_basis=6, n_components=1,
                     obs_noise=0.01).fit(X, words)
    for w in model.classes_:
        assert model.residual_variance_[w].max() < 1e-18
    # every component mean is a curve of the basis, and the covariance has the basis' rank
    flat_means = model.means_.reshape(len(model.means_), 25, 2)
    np.testing.assert_allclose(reconstruct(project(flat_means, phi), phi), flat_means, atol=1e-9)
    assert np.linalg.matrix_rank(model.covariances_[0], tol=1e-8) == 12
    np.testing.assert_array_equal(model.basis_matrix_, phi)


@pytest.mark.parametrize("basis", ["bspline", "dct"])
def test_observed_steps_approach_the_observations_as_the_noise_vanishes(toy, basis):
    X, w = toy.train.trajectories, toy.train.words
    Y, t = toy.test.trajectories[:6], 20
    errors = []
    for noise in (1e-4, 1e-6, 1e-8):
        model = ClassGMM(**PINNED, basis=basis, n_basis=10, obs_noise=noise).fit(X, w)
        mix = model.posterior(Y, t)
        top = mix.means[np.arange(len(Y)), mix.top_component()]
        errors.append(np.abs(top[:, :t] - Y[:, :t]).max())
        assert np.isfinite(mix.means).all() and np.isfinite(mix.covs).all()
    # the observed posterior mean tends to the observations linearly in sigma^2
    assert errors[0] > 10 * errors[1] > 100 * errors[2]
    assert errors[2] < 1e-4


def weight_space_posterior(m, C, phi2, resid, noise, y_obs):
    """The Gaussian over weights N(m, C) conditioned by hand, in information form, on
    y_o = Phi_o w + r_o + e (r ~ N(0, diag(resid)), e ~ N(0, sigma^2 I)); returns the
    future mean / covariance Phi_u w + r_u and log N(y_o | Phi_o m, Phi_o C Phi_o^T + R)."""
    o = len(y_obs)
    phi_o, phi_u = phi2[:o], phi2[o:]
    r_inv = 1.0 / (noise + resid[:o])
    c_inv = np.linalg.inv(C)
    post_cov = np.linalg.inv(c_inv + phi_o.T @ (r_inv[:, None] * phi_o))
    post_mean = post_cov @ (c_inv @ m + phi_o.T @ (r_inv * y_obs))
    mean_u = phi_u @ post_mean
    cov_u = phi_u @ post_cov @ phi_u.T + np.diag(resid[o:])
    if o == 0:
        return mean_u, cov_u, 0.0
    marginal = multivariate_normal(phi_o @ m, phi_o @ C @ phi_o.T + np.diag(1.0 / r_inv))
    return mean_u, cov_u, marginal.logpdf(y_obs)


@pytest.mark.parametrize("basis", ["bspline", "dct"])
def test_conditioning_in_2t_space_equals_conditioning_the_weights(toy, basis):
    """The 'exact' claim: the expert's all-horizon machinery gives the weight posterior."""
    X, words = toy.train.trajectories, toy.train.words
    noise, n_basis = 0.05, 8
    # the per-class EM fits as they are (no pooling), so the weight Gaussians are gmms_'s
    model = ClassGMM(**PINNED, basis=basis, n_basis=n_basis, n_components=2, obs_noise=noise,
                     pooling="none", min_class_size=5).fit(X, words)
    phi = basis_matrix(basis, X.shape[1], n_basis)
    np.testing.assert_allclose(model.basis_matrix_, phi)
    phi2 = expansion_matrix(phi)
    Y = toy.test.trajectories[:3]
    horizons = [0, 1, 7, 25, 49]
    for ci, w in enumerate(model.classes_):
        rows = [i for i, v in enumerate(words) if v == w]
        # the residual off the basis, straight from the class's tracks
        resid = (X[rows] - reconstruct(project(X[rows], phi), phi)).reshape(len(rows), -1)
        resid = (resid**2).mean(axis=0)
        np.testing.assert_allclose(model.residual_variance_[w], resid, rtol=1e-9, atol=1e-15)
        gmm = model.gmms_[w]  # the fitted weight-space mixture
        assert gmm.means_.shape[1] == 2 * n_basis
        comps = np.flatnonzero(model.component_class_ == ci)
        probs = np.eye(len(model.classes_))[ci][None].repeat(len(Y), 0)
        grid = model.posterior_grid(Y, horizons, probs[:, None].repeat(len(horizons), 1))
        for j, t in enumerate(horizons):
            o = 2 * t
            fac = model.future_scale_tril(t)
            for b in range(len(Y)):
                y_obs = Y[b].ravel()[:o]
                want_lw = []
                for g, k in enumerate(comps):
                    mean_u, cov_u, loglik = weight_space_posterior(
                        gmm.means_[g], gmm.covariances_[g], phi2, resid, noise, y_obs)
                    got = grid.means[b, j, k].ravel()[o:]
                    np.testing.assert_allclose(got, mean_u, rtol=1e-7, atol=1e-8)
                    np.testing.assert_allclose(fac[k] @ fac[k].T, cov_u, rtol=1e-6, atol=1e-9)
                    for s in range(t, X.shape[1]):
                        blk = cov_u[2 * (s - t):2 * (s - t) + 2, 2 * (s - t):2 * (s - t) + 2]
                        np.testing.assert_allclose(grid.covs[0, j, k, s], blk, rtol=1e-6,
                                                   atol=1e-9)
                    want_lw.append(np.log(gmm.weights_[g]) + loglik)
                want_lw = np.array(want_lw) - np.logaddexp.reduce(want_lw)
                np.testing.assert_allclose(grid.log_weights[b, j, comps], want_lw, atol=1e-7)
                others = np.setdiff1d(np.arange(model.n_components_), comps)
                assert np.isneginf(grid.log_weights[b, j, others]).all()


@pytest.mark.parametrize("pooling", ["shrink", "none"])
def test_a_one_track_class_with_a_basis_gets_its_reconstruction_and_the_pooled_covariance(
        toy, pooling, caplog):
    X, words = toy.train.trajectories, list(toy.train.words)
    lone = next(i for i, w in enumerate(words) if words.count(w) >= 5)
    words[lone] = (9, 9)  # a class of one track
    with caplog.at_level(logging.INFO, logger="topotorch"):
        model = ClassGMM(**PINNED, basis="bspline", n_basis=8, min_class_size=1,
                         pooling=pooling, obs_noise=0.01).fit(X, words)
    assert "1 classes of one track" in caplog.text
    ci = model.classes_.index((9, 9))
    (k,) = np.flatnonzero(model.component_class_ == ci)
    phi = model.basis_matrix_
    recon = reconstruct(project(X[lone:lone + 1], phi), phi)
    np.testing.assert_allclose(model.means_[k], recon.ravel(), atol=1e-10)
    resid = ((X[lone] - recon[0]) ** 2).ravel()
    np.testing.assert_allclose(model.covariances_[k],
                               model.pooled_covariance_ + np.diag(resid), atol=1e-12)
    assert model.pooling_weights_[k] == 0.0 and model.pooling_basis_ == "components"
    np.linalg.cholesky(model.covariances_[k] + model.obs_noise * np.eye(X.shape[1] * 2))
    grid = model.posterior_grid(X[lone:lone + 1], [0, 10, 30])
    assert np.isfinite(grid.log_weights).all() and np.isfinite(grid.means).all()
    assert np.isfinite(model.score_samples(toy.test.trajectories, toy.test.words)[
        [w in model.classes_ for w in toy.test.words]]).all()


def test_pooling_and_auto_choices_work_in_weight_space(toy):
    X, w = toy.train.trajectories, toy.train.words
    Xv, wv = toy.val.trajectories, toy.val.words
    model = ClassGMM(basis="dct", n_basis=8, covariance="auto", allocation="validation",
                     pooling="shrink").fit(X, w, X_val=Xv, words_val=wv)
    assert model.pooling_source_ == "validation" and model.pooling_kappa_ is not None
    assert set(model.auto_source_.values()) <= {"validation", "holdout"}
    for scores in model.auto_scores_.values():
        assert all(np.isfinite(v) for v in scores.values())
    # the weight-space pooled covariance, expanded: rank 2 * n_basis
    assert np.linalg.matrix_rank(model.pooled_covariance_, tol=1e-9) == 16
    assert np.isfinite(model.score_samples(Xv, wv)[[x in model.classes_ for x in wv]]).all()


def test_naive_matching_copies_the_basis_and_is_fitted_in_weight_space(toy):
    X, w = toy.train.trajectories, toy.train.words
    ours = ClassGMM(**PINNED, basis="dct", n_basis=7).fit(X, w)
    naive = NaiveGMM.matching(ours)
    assert (naive.basis, naive.n_basis) == ("dct", 7)
    naive.fit(X)
    assert naive.gmm_.means_.shape == (naive.n_components_, 14)
    np.testing.assert_array_equal(naive.basis_matrix_, ours.basis_matrix_)
    resid = (X - reconstruct(project(X, naive.basis_matrix_), naive.basis_matrix_))
    np.testing.assert_allclose(naive.residual_variance_, (resid**2).reshape(len(X), -1).mean(0),
                               rtol=1e-9, atol=1e-15)
    assert np.isfinite(naive.score_samples(toy.test.trajectories)).all()
    assert NaiveGMM.matching(ClassGMM(**PINNED, basis="none").fit(X, w)).basis == "none"


def test_basis_models_round_trip_through_a_model_file(toy, tmp_path):
    X, w = toy.train.trajectories, toy.train.words
    ours = ClassGMM(**PINNED, basis="bspline", n_basis=9).fit(X, w)
    naive = NaiveGMM.matching(ours).fit(X)
    save_file(tmp_path / "m.pt", "test", {"ours": ours, "naive": naive})
    back = load_file(tmp_path / "m.pt", kind="test")
    Y = toy.test.trajectories[:4]
    for a, b in ((ours, back["ours"]), (naive, back["naive"])):
        assert (b.basis, b.n_basis, b.obs_noise) == (a.basis, a.n_basis, a.obs_noise)
        np.testing.assert_array_equal(b.basis_matrix_, a.basis_matrix_)
        ga, gb = a.posterior_grid(Y, [0, 12, 40]), b.posterior_grid(Y, [0, 12, 40])
        np.testing.assert_array_equal(ga.means, gb.means)
        np.testing.assert_array_equal(ga.log_weights, gb.log_weights)
        np.testing.assert_array_equal(a.future_scale_tril(12), b.future_scale_tril(12))
    assert back["ours"].basis == "bspline" and back["naive"].n_basis == 9


def test_hydra_run_with_a_bspline_basis(tmp_path):
    from tests.pipeline.test_run import compose_train, quick

    # the counts and covariances pinned (quick): the basis is what is checked
    cfg = compose_train(quick("vomp", "per_class", "lowlevel.basis=bspline", "lowlevel.n_basis=6",
                              "evaluation.n_samples=0", "evaluation.n_resamples=200"))
    assert cfg.lowlevel.basis == "bspline" and cfg.lowlevel.n_basis == 6
    train(cfg, output_dir=tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert np.isfinite(metrics["methods"]["ours"]["ade"]["50%"])
    bundle = topotorch.load(tmp_path / "model.pt")
    model = bundle.model
    assert (model.lowlevel.basis, model.lowlevel.n_basis) == ("bspline", 6)
    naive = bundle.baselines["naive"].expert
    assert (naive.basis, naive.n_basis) == ("bspline", 6)
    assert model.lowlevel.basis_matrix_.shape == (20, 6)
