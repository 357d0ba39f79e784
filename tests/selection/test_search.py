"""The selection wrapper on plain estimators whose scores the test controls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topotorch.errors import ConfigError
from topotorch.selection import PredictiveSearch, choose_by_prediction, choose_setting

M = 40
NOISE = np.random.default_rng(1).normal(size=M)
SE = float(np.std(0.1 * NOISE, ddof=1) / math.sqrt(M))


class Stub:
    """An estimator that predicts each track with a score its ``level`` sets:
    ``level`` + a per-track wobble, the simplest (level 0) without it."""

    def __init__(self, level: float = 0.0) -> None:
        self.level = level
        self.fitted = False

    def fit(self):
        self.fitted = True
        return self

    def scores(self) -> np.ndarray:
        return np.full(M, self.level) + (0.1 * NOISE if self.level else 0.0)

    # the expert side of the criterion: log p(future | past) per track and horizon
    def future_log_likelihood(self, X, horizons, class_probs=None, candidates=None):
        per_coordinate = self.scores()[: len(X), None]
        return per_coordinate * (2.0 * (X.shape[1] - np.asarray(horizons)))[None, :]


def test_fit_keeps_the_simpler_candidate_within_one_standard_error_and_its_model():
    fitted = []

    def fit(level):
        fitted.append(level)
        return Stub(level).fit()

    close = PredictiveSearch("Stub", "level", [0.0, 0.5 * SE], prefer=lambda v: -v).fit(
        fit, Stub.scores)
    assert fitted == [0.0, 0.5 * SE]  # one fit per candidate
    assert close.best_ == 0.5 * SE and close.chosen_ == 0.0
    assert close.best_model_.level == 0.0 and close.best_model_.fitted
    np.testing.assert_array_equal(close.per_track_[0.0], np.zeros(M))
    assert close.scores_ == {c: pytest.approx(float(np.mean(Stub(c).scores())))
                             for c in (0.0, 0.5 * SE)}
    far = PredictiveSearch("Stub", "level", [0.0, 2 * SE], prefer=lambda v: -v).fit(
        fit, Stub.scores)
    assert far.chosen_ == far.best_ == 2 * SE and far.best_model_.level == 2 * SE


def test_search_leaves_the_estimator_in_the_chosen_state_and_logs_the_choice(caplog):
    est, applied = Stub().fit(), []

    def apply(level):
        applied.append(level)
        est.level = level

    with caplog.at_level("INFO", logger="topotorch.selection.search"):
        found = PredictiveSearch("Stub", "level", [0.0, 3 * SE, 0.5 * SE], prefer=lambda v: -v,
                                 where=f"{M} validation tracks").search(est, apply, est.scores)
    assert found.chosen_ == 3 * SE and found.best_model_ is est and est.level == 3 * SE
    assert applied == [0.0, 3 * SE, 0.5 * SE, 3 * SE]  # put back in the chosen state
    assert list(found.scores_) == [0.0, 3 * SE, 0.5 * SE]
    [line] = [r.getMessage() for r in caplog.records]
    assert line.startswith(f"Stub: level = {3 * SE} chosen by prediction on {M} validation")
    assert line.endswith("one-SE rule)")


def test_choose_by_prediction_scores_validation_and_held_out_tracks_together():
    est, fold = Stub(), Stub()

    def apply(level):
        est.level = fold.level = level

    X = np.zeros((M, 10, 2))
    chosen, scores = choose_by_prediction("Stub", "level", [0.0, 0.5 * SE, 3 * SE], apply, est,
                                          X[:25], [3, 5], held_out=[(fold, X[25:], None)],
                                          prefer=lambda v: -v)
    assert chosen == 3 * SE and est.level == 3 * SE
    # the validation tracks' and the fold's per-track scores are weighed as one sample
    want = np.mean(np.r_[Stub(3 * SE).scores()[:25], Stub(3 * SE).scores()[:15]])
    assert scores[3 * SE] == pytest.approx(want, rel=1e-12)
    with pytest.raises(ConfigError, match="no tracks to choose level on"):
        choose_by_prediction("Stub", "level", [0.0], apply, est, X[:0], [3])


def test_choose_setting_keeps_the_best_and_breaks_ties_to_the_first():
    fits = []

    def fit(setting):
        fits.append(setting["v"])
        return setting["v"]

    model, label, scores, source = choose_setting(
        "X", "thing", [("a", {"v": 1.0}), ("b", {"v": 3.0}), ("c", {"v": 3.0}),
                       ("d", {"v": float("nan")})], fit, lambda m: m)
    assert (model, label, source) == (3.0, "b", "validation")
    assert scores == {"a": 1.0, "b": 3.0, "c": 3.0, "d": -np.inf}
    fits.clear()
    model, label, scores, source = choose_setting("X", "thing", [("a", {"v": 1.0}),
                                                                 ("b", {"v": 2.0})], fit, None)
    assert (model, label, scores, source, fits) == (1.0, "a", {}, "default", [1.0])
    assert choose_setting("X", "t", [("a", {"v": 5.0})], fit, lambda m: m)[3] == "given"


def test_a_search_without_candidates_is_a_config_error():
    with pytest.raises(ConfigError, match="no candidate level"):
        PredictiveSearch("Stub", "level", [])
