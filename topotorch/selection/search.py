"""The selection wrapper: candidates scored by prediction, the one-SE rule, the winner kept.

:class:`PredictiveSearch` is scikit-learn's ``GridSearchCV`` / ``LassoCV`` in the
shape the library's choices need. Each candidate is scored per held-out track
by the one criterion (:mod:`topotorch.selection.criterion`); the caller names
the simplicity order, :func:`~topotorch.selection.rule.one_standard_error_choice`
picks, the choice is logged in one line, and the winner is left fitted (a model
per candidate, :meth:`PredictiveSearch.fit`) or in place (a fitted estimator
put in each candidate's state by a cheap ``apply``, :meth:`PredictiveSearch.search`).
Scores computed elsewhere at once for every candidate go to
:meth:`PredictiveSearch.choose`.

:func:`choose_by_prediction` (a fitted expert's setting, scored on validation
tracks and held-out folds) and :func:`choose_setting` (a whole fitting setting,
one model each) are its two common uses.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from topotorch.errors import ConfigError
from topotorch.selection.criterion import prediction_scores
from topotorch.selection.rule import one_standard_error_choice

__all__ = ["PredictiveSearch", "choose_by_prediction", "choose_setting"]

log = logging.getLogger(__name__)


class PredictiveSearch:
    """Choose one of ``candidates`` by how well each predicts held-out tracks.

    Parameters
    ----------
    owner : str
        Who chooses, for the log line (``"AdaptedGMM"``, ``"lowlevel=auto"``).
    what : str
        What is chosen, for the log line (``"relevance"``, ``"expert"``).
    candidates : sequence
        The candidate values (hashable), in the order they are tried and reported.
    prefer : callable, optional
        ``prefer(candidate)``: the larger, the simpler. A simpler candidate within one
        standard error of the best is chosen. Default: the earlier candidate.
    where : str
        The tracks scored, for the log line (``"80 validation tracks"``).
    horizons : sequence of int, optional
        The observed counts the criterion is taken at, for the log line.
    unit : str
        What a score is, for the log line.

    Attributes
    ----------
    chosen_ : object
        The candidate chosen.
    best_ : object
        The candidate with the best mean score (``chosen_`` unless a simpler one is
        within one standard error of it).
    scores_ : dict
        Candidate -> mean score (higher is better; -inf for a non-finite one).
    per_track_ : dict
        Candidate -> (M,) the per-track scores the rule weighed.
    best_model_ : object
        :meth:`fit`: the chosen candidate's fitted model; :meth:`search`: the estimator,
        left in the chosen candidate's state.
    """

    def __init__(self, owner: str, what: str, candidates: Sequence, *,
                 prefer: Callable[[object], object] | None = None,
                 where: str = "validation tracks", horizons: Sequence[int] | None = None,
                 unit: str = "nats per coordinate") -> None:
        self.owner = owner
        self.what = what
        self.candidates = list(candidates)
        self.prefer = prefer
        self.where = where
        self.horizons = horizons
        self.unit = unit
        if not self.candidates:
            raise ConfigError(f"{owner}: no candidate {what} to choose from")

    def fit(self, fit: Callable[[object], object],
            score: Callable[[object], np.ndarray | float]) -> PredictiveSearch:
        """Fit one model per candidate (``fit(candidate)``), score it (``score(model)``:
        per-track scores, or one number), choose, and keep the chosen one's model
        (fitted on the data every candidate was fitted on, so it is the refit)."""
        models, per_track = {}, {}
        for c in self.candidates:
            models[c] = fit(c)
            per_track[c] = score(models[c])
        self.choose(per_track)
        self.best_model_ = models[self.chosen_]
        return self

    def search(self, estimator, apply: Callable[[object], None],
               score: Callable[[], np.ndarray]) -> PredictiveSearch:
        """Put the fitted ``estimator`` in each candidate's state (``apply(candidate)``),
        score it there (``score()``: per-track scores), choose, and leave it in the
        chosen candidate's state."""
        per_track = {}
        for c in self.candidates:
            apply(c)
            per_track[c] = score()
        self.choose(per_track)
        if self.chosen_ != self.candidates[-1]:
            apply(self.chosen_)
        self.best_model_ = estimator
        return self

    def choose(self, per_track: Mapping[object, np.ndarray]) -> PredictiveSearch:
        """Choose from per-track scores already at hand (candidate -> (M,), higher is
        better), by the one-SE rule, and log the choice."""
        order = {c: i for i, c in enumerate(self.candidates)}
        prefer = self.prefer if self.prefer is not None else (lambda c: -order[c])
        per_track = {c: np.atleast_1d(np.asarray(per_track[c], dtype=np.float64))
                     for c in self.candidates}
        self.chosen_, self.scores_ = one_standard_error_choice(per_track, prefer)
        self.per_track_ = per_track
        self.best_ = max(self.scores_, key=self.scores_.get)
        one_se = any(len(s) > 1 for s in per_track.values())
        at = "" if self.horizons is None else f" at t = {list(map(int, self.horizons))}"
        log.info("%s: %s = %s chosen by prediction on %s%s (%s: %s; best %s, %+.4g over the "
                 "choice; %s)", self.owner, self.what, self.chosen_, self.where, at, self.unit,
                 ", ".join(f"{c}: {s:.4f}" for c, s in self.scores_.items()), self.best_,
                 self.scores_[self.best_] - self.scores_[self.chosen_],
                 "one-SE rule" if one_se else "one score each: the best")
        return self


def choose_by_prediction(owner: str, what: str, values: Sequence, apply: Callable[[object], None],
                         expert, X_val: np.ndarray, horizons: Sequence[int],
                         class_probs: np.ndarray | None = None,
                         candidates: Sequence | None = None,
                         prefer: Callable[[object], object] | None = None,
                         held_out: Sequence[tuple] = ()):
    """The value of ``values`` under which ``expert`` predicts ``X_val`` best, by
    :class:`PredictiveSearch` (the one-SE rule).

    ``apply(value)`` puts the expert (and the experts of ``held_out``) in that
    state; each is scored per track by
    :func:`~topotorch.selection.criterion.prediction_scores`. ``held_out``
    adds ``(fold_expert, X_fold, class_probs_fold)`` triples: experts fitted
    without the tracks ``X_fold`` they are scored on (cross-validation folds),
    whose per-track scores join the validation tracks' (``X_val`` may then be
    empty). ``prefer`` ranks the values by simplicity (default: the earlier
    value). Returns ``(chosen, {value: mean score})``; the expert is left in the
    chosen value's state.
    """
    judges = [(expert, X_val, class_probs)] if X_val is not None and len(X_val) else []
    judges += [tuple(j) for j in held_out]
    if not judges:
        raise ConfigError(f"{owner}: no tracks to choose {what} on")
    n_val = 0 if X_val is None else len(X_val)
    where = f"{n_val} validation tracks"
    if held_out:
        where += (f" and {sum(len(j[1]) for j in held_out)} training tracks held out in "
                  f"{len(held_out)} folds")

    def score():
        return np.concatenate([prediction_scores(e, x, horizons, p, candidates)
                               for e, x, p in judges])

    found = PredictiveSearch(owner, what, values, prefer=prefer, where=where,
                             horizons=horizons).search(expert, apply, score)
    return found.chosen_, found.scores_


def choose_setting(
    owner: str,
    what: str,
    settings: Sequence[tuple[str, dict]],
    fit: Callable[[dict], object],
    score: Callable[[object], float] | None,
    n_val: int = 0,
):
    """Fit one model per ``(label, setting)`` and keep the best by ``score`` (higher is
    better), through :class:`PredictiveSearch`.

    Returns ``(model, label, scores, source)``: ``scores`` maps each label to
    its validation score, ``source`` is ``"validation"``, ``"given"`` (one
    setting only: nothing to choose) or ``"default"`` (``score`` None, no
    validation tracks: the first setting is fitted, alone). ``score`` may give one
    number per model (the best wins, ties to the earlier setting) or per-track
    scores (the one-SE rule, the earlier setting the simpler). Non-finite scores lose.
    """
    if len(settings) == 1 or score is None:
        label, setting = settings[0]
        if score is None and len(settings) > 1:
            log.info("%s: no validation tracks to choose the %s on; using %s", owner, what, label)
        return fit(setting), label, {}, "given" if len(settings) == 1 else "default"
    by_label = dict(settings)
    found = PredictiveSearch(owner, what, list(by_label), where=f"{n_val} validation tracks",
                             unit="mean prediction score, nats per coordinate").fit(
        lambda label: fit(by_label[label]), score)
    return found.best_model_, found.chosen_, found.scores_, "validation"
