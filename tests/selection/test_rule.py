"""The one-SE rule and the structure helpers."""

from __future__ import annotations

import math

import numpy as np

from topotorch.selection import best_structure, holdout_split, one_standard_error_choice

NOISE = np.random.default_rng(0).normal(size=40)


def _se(diff: np.ndarray) -> float:
    return float(np.std(diff, ddof=1) / math.sqrt(len(diff)))


def test_a_simpler_value_within_one_standard_error_of_the_best_wins():
    base = np.linspace(-1.0, 1.0, 40)
    wobble = 0.1 * NOISE
    se = _se(wobble)
    simpler_close = {"simple": base, "complex": base + wobble + 0.5 * se}
    chosen, scores = one_standard_error_choice(simpler_close, lambda v: v == "simple")
    assert scores["complex"] > scores["simple"] and chosen == "simple"
    # the same margin beyond one standard error: the best wins
    simpler_far = {"simple": base, "complex": base + wobble + 2.0 * se}
    assert one_standard_error_choice(simpler_far, lambda v: v == "simple")[0] == "complex"
    # the simplicity order decides which value the rule leans to
    assert one_standard_error_choice(simpler_close, lambda v: v == "complex")[0] == "complex"


def test_the_rule_takes_the_simplest_value_within_reach_and_drops_non_finite_ones():
    base = np.zeros(40)
    wobble = 0.1 * NOISE
    se = _se(wobble)
    per_track = {0: base + wobble + 3 * se, 1: base + wobble + 2.5 * se, 2: base + 2.8 * se,
                 3: np.r_[base[:-1], -np.inf]}
    # 3, the simplest, has a track it gives no mass: it cannot be chosen
    chosen, scores = one_standard_error_choice(per_track, lambda v: v)
    assert scores[3] == -math.inf
    assert chosen == 2  # within one SE of 0, and simpler than 1
    # one score per value: no standard error, the best wins, ties to the preferred
    assert one_standard_error_choice({"a": 1.0, "b": 2.0, "c": 2.0}, lambda v: v == "c"
                                     ) == ("c", {"a": 1.0, "b": 2.0, "c": 2.0})
    assert one_standard_error_choice({"a": 1.0, "b": float("nan")}, lambda v: v == "b"
                                     ) == ("a", {"a": 1.0, "b": -math.inf})


def test_structure_ties_go_to_the_earlier_and_a_holdout_needs_tracks_on_both_sides():
    assert best_structure({"full": 1.0, "diag": 1.0}, ["diag", "full"]) == "diag"
    assert best_structure({"full": 2.0, "diag": 1.0}, ["diag", "full"]) == "full"
    assert holdout_split(2, 0.25, 0) is None
    train_idx, test_idx = holdout_split(20, 0.25, 0)
    assert len(test_idx) == 5 and sorted([*train_idx, *test_idx]) == list(range(20))
    again = holdout_split(20, 0.25, 0)
    np.testing.assert_array_equal(again[1], test_idx)
