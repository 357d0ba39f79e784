"""The mixture experts' choices: structure, counts, kappa and basis, made apart from fit."""

import numpy as np
import pytest

from topotorch.errors import ConfigError
from topotorch.lowlevel import NaiveGMM
from topotorch.lowlevel.covariance import DEFAULT_KAPPA, POOLING_GRID
from topotorch.selection.mixture import (
    allocate_components,
    choose_basis,
    choose_kappa,
    choose_structure,
)

T = 10


def walks(seed: int, n: int) -> np.ndarray:
    """Straight walks with a little noise, (n, T, 2)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, T)
    ends = rng.normal([4.0, 0.0], [0.3, 2.0], (n, 2))
    return s[None, :, None] * ends[:, None] + rng.normal(0, 0.05, (n, T, 2))


def test_kappa_given_defaulted_or_the_best_with_ties_to_the_smaller():
    n_tracks = np.array([5.0, 50.0])
    assert choose_kappa("x", 7, n_tracks, None, 0) == (7.0, {}, "given")
    assert choose_kappa("x", "auto", n_tracks, None, 0) == (DEFAULT_KAPPA, {}, "default")
    kappa, scores, source = choose_kappa("x", "auto", n_tracks, lambda w: 1.0, 4)
    assert (kappa, source) == (0.0, "validation") and set(scores) == set(POOLING_GRID)
    # the score rises as the first component's weight falls toward kappa = 30
    kappa, _, _ = choose_kappa("x", None, n_tracks, lambda w: -abs(w[0] - 5 / 35), 4)
    assert kappa == 30.0


def test_structure_on_validation_ties_to_the_earlier_candidate_and_keeps_the_fits():
    cache = {}
    fits = []

    def fit(structure, rows):
        fits.append((structure, rows))
        return structure

    score = {"full": np.array([1.0, 2.0]), "diag": np.array([2.0, 1.0]),
             "tied": np.array([0.0, 0.0])}
    s, scores, source = choose_structure(["full", "diag", "tied"], fit,
                                         lambda p, rows: score[p], True, 40, 0.25, 0, cache)
    assert (s, source) == ("full", "validation")
    assert scores == {"full": 1.5, "diag": 1.5, "tied": 0.0}
    assert set(cache) == {"full", "diag", "tied"} and all(r is None for _, r in fits)


def test_structure_without_validation_is_chosen_on_a_holdout_or_is_diag():
    seen = []

    def fit(structure, rows):
        seen.append(rows)
        return structure

    s, _, source = choose_structure(["full", "diag"], fit,
                                    lambda p, rows: np.full(len(rows), p == "diag"),
                                    False, 40, 0.25, 0)
    assert (s, source) == ("diag", "holdout")
    assert len(seen[0]) == 30  # fitted on the 75% kept
    assert choose_structure(["full"], fit, None, False, 2, 0.25, 0) == ("diag", {}, "too_small")
    assert choose_structure(["full"], fit, None, False, 8, 0.25, 0, min_train=7)[2] == \
        "too_small"


def test_counts_go_one_by_one_to_the_class_whose_criterion_falls_most():
    # class 0 gains 10 then 1; class 1 gains 5 then 4: a budget of 3 extra goes 0, 1, 1
    crit = {0: [30.0, 20.0, 19.0, 18.5], 1: [30.0, 25.0, 21.0, 20.9]}

    def curves(ci, largest):
        return [(crit[ci][k - 1], (ci, k)) for k in range(1, largest + 1)]

    fits = allocate_components(curves, 2, 4, np.array([50, 50]), 5)
    assert fits == [(0, 2), (1, 3)]
    with pytest.raises(ConfigError, match="below the number of classes"):
        allocate_components(curves, 2, 4, np.array([50, 50]), 1)


def test_the_chosen_basis_leaves_the_expert_as_a_plain_fit_at_it():
    X, Xv = walks(0, 60), walks(1, 20)
    auto = NaiveGMM(n_components=2, covariance="diag", basis="auto", n_basis="auto",
                    pooling="none", basis_candidates=("none", "bspline"))
    auto.fit(X, X_val=Xv)
    assert auto.basis == "auto" and auto.basis_source_ == "validation"  # settings untouched
    assert set(auto.basis_scores_) == {"none", "bspline-6"}  # sizes below T = 10
    plain = NaiveGMM(n_components=2, covariance="diag", pooling="none", basis=auto.basis_,
                     n_basis=auto.n_basis_ or 10).fit(X, X_val=Xv)
    np.testing.assert_array_equal(auto.means_, plain.means_)
    np.testing.assert_array_equal(auto.covariances_, plain.covariances_)
    best = max(auto.basis_scores_, key=auto.basis_scores_.get)
    assert best == ("none" if auto.basis_ == "none" else f"bspline-{auto.n_basis_}")


def test_a_basis_without_validation_tracks_is_the_first_candidate_fitted_once():
    calls = []
    est = NaiveGMM(basis="auto", basis_candidates=("none", "bspline"))

    def fit_at(model, basis, n_basis):
        calls.append((model is est, basis))

    choose_basis(est, walks(0, 20), fit_at, None, 0)
    assert calls == [(True, "none")]
    assert (est.basis_, est.n_basis_, est.basis_source_) == ("none", None, "default")


@pytest.mark.parametrize("module", ["topotorch.selection.mixture", "topotorch.selection.relevance",
                                    "topotorch.selection", "topotorch.lowlevel.gmm",
                                    "topotorch.distributions.conditioning",
                                    "topotorch.lowlevel._gaussian_mixture"])
def test_each_module_imports_first_in_a_fresh_interpreter(module):
    """No import cycle between the experts and their choices, whichever is imported first."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr.splitlines()[-1:]
