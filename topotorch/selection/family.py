"""The expert family: ``lowlevel=auto``, candidate experts of which the run keeps one.

:class:`ExpertChoice` holds the candidates (the config names them); the run fits
one whole model per candidate, with the same high level, and
:func:`choose_expert` keeps the one that predicts the validation tracks best,
by the one criterion and the one-SE rule of every choice
(:class:`~topotorch.selection.search.PredictiveSearch`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import ClassVar

from sklearn.base import BaseEstimator
from sklearn.utils._param_validation import HasMethods

from topotorch._params import validate_params
from topotorch.errors import ConfigError
from topotorch.selection.search import PredictiveSearch

__all__ = ["ExpertChoice", "choose_expert"]

log = logging.getLogger(__name__)


class ExpertChoice(BaseEstimator):
    """``lowlevel=auto``: candidate experts, of which the run keeps the one whose whole
    model predicts the validation tracks best (:func:`choose_expert`: the prediction
    score with the fitted high level's P(h | p), the one-SE rule, the earlier
    candidate the simpler).

    Parameters
    ----------
    candidates : mapping of str to LowLevelExpert
        Unfitted experts by name, simplest first.
    """

    _parameter_constraints: ClassVar[dict] = {"candidates": [Mapping]}
    # what each candidate must be: an expert (LowLevelExpert's fit and posterior)
    _EXPERT = HasMethods(["fit", "posterior"])

    def __init__(self, candidates: Mapping) -> None:
        self.candidates = candidates

    def _validate_params(self) -> None:
        """``candidates``: a non-empty mapping of experts; a ConfigError naming the key."""
        validate_params(self, "ExpertChoice: ")
        if not self.candidates:
            raise ConfigError("ExpertChoice: candidates must name at least one expert")
        for name, expert in self.candidates.items():
            if not self._EXPERT.is_satisfied_by(expert):
                raise ConfigError(f"ExpertChoice: candidates.{name} must be {self._EXPERT}, "
                                  f"got {expert!r}")


def choose_expert(fitted: Mapping, validation):
    """The model of ``fitted`` (name -> fitted whole model, simplest first, each with
    ``prediction_scores(tracks)`` and a ``lowlevel`` expert) that predicts
    ``validation`` best, by the one-SE rule; the first without validation tracks.

    Its expert records the choice: ``candidate_`` (the name) and ``candidate_scores_``
    (name -> mean score on validation; empty without validation tracks).
    """
    names = list(fitted)
    if validation is None or len(validation) == 0:
        log.info("lowlevel=auto: no validation tracks to choose the expert on; keeping %s",
                 names[0])
        chosen, scores = names[0], {}
    else:
        found = PredictiveSearch("lowlevel=auto", "expert", names,
                                 where=f"{len(validation)} validation tracks").choose(
            {n: m.prediction_scores(validation) for n, m in fitted.items()})
        chosen, scores = found.chosen_, found.scores_
    model = fitted[chosen]
    model.lowlevel.candidate_ = chosen
    model.lowlevel.candidate_scores_ = scores
    return model
