"""Mixtures of one covariance structure: each fitted once per data and settings."""

import numpy as np

from topotorch.lowlevel.covariance import fit_structure, forget_fits


def features(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(0, 1, (40, 6)), rng.normal(4, 0.5, (40, 6))])


def test_a_fit_asked_for_again_is_the_one_made():
    X = features()
    first = fit_structure(X, 2, "full", random_state=3)
    assert fit_structure(X.copy(), 2, "full", random_state=3) is first  # same data, by value
    assert fit_structure(X, 2, "full", random_state=4) is not first
    assert fit_structure(X + 1e-9, 2, "full", random_state=3) is not first


def test_diag_shrunk_and_lowrank_share_one_diagonal_em_and_keep_their_own_means():
    X = features(1)
    diag, shrunk, lowrank = (fit_structure(X, 2, s, n_factors=2)
                             for s in ("diag", "shrunk", "lowrank"))
    assert diag.gmm is shrunk.gmm is lowrank.gmm  # one EM
    # the shrunk and low-rank means are rewritten, the EM's (and diag's) are not
    np.testing.assert_array_equal(diag.means, diag.gmm.means_)
    assert not np.array_equal(shrunk.means, diag.means)
    assert diag.means is not diag.gmm.means_


def test_forgotten_fits_are_made_again_with_the_same_result():
    X = features(2)
    first = fit_structure(X, 2, "full", random_state=3)
    forget_fits()
    again = fit_structure(X, 2, "full", random_state=3)
    assert again is not first  # its EM ran again
    np.testing.assert_array_equal(again.means, first.means)
    np.testing.assert_array_equal(again.covs, first.covs)
