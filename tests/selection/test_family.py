"""lowlevel=auto: the expert family chosen by the one rule."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from topotorch.selection import choose_expert

NOISE = np.random.default_rng(2).normal(size=30)
SE = float(np.std(0.1 * NOISE, ddof=1) / math.sqrt(30))


class Fitted:
    """A fitted whole model whose validation scores the test sets."""

    def __init__(self, scores: np.ndarray) -> None:
        self.per_track = scores
        self.lowlevel = SimpleNamespace()

    def prediction_scores(self, tracks) -> np.ndarray:
        return self.per_track[: len(tracks)]


def test_the_earlier_expert_wins_within_one_standard_error_and_records_the_choice():
    val = list(range(30))
    simple, rich = Fitted(np.zeros(30)), Fitted(0.1 * NOISE + 0.5 * SE)
    model = choose_expert({"gmm": simple, "per_class": rich}, val)
    assert model is simple and model.lowlevel.candidate_ == "gmm"
    assert model.lowlevel.candidate_scores_ == {"gmm": 0.0,
                                                "per_class": float(np.mean(rich.per_track))}
    far = Fitted(0.1 * NOISE + 2 * SE)
    assert choose_expert({"gmm": Fitted(np.zeros(30)), "per_class": far}, val) is far


def test_without_validation_tracks_the_first_expert_is_kept():
    first = Fitted(np.zeros(3))
    model = choose_expert({"a": first, "b": Fitted(np.ones(3))}, [])
    assert model is first and (model.lowlevel.candidate_, model.lowlevel.candidate_scores_) == (
        "a", {})
