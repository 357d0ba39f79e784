"""Model selection: every choice the library makes, by how well the candidate predicts.

Each candidate is scored by one criterion, the log-likelihood of held-out tracks'
unobserved points given their observed ones (:mod:`~topotorch.selection.criterion`);
one rule picks among them, the best unless a simpler candidate is within one
standard error (:mod:`~topotorch.selection.rule`); one wrapper, in the spirit of
scikit-learn's ``GridSearchCV``, fits or sets each candidate, scores it, applies the
rule, logs the choice and keeps the winner (:mod:`~topotorch.selection.search`).
The expert family of ``lowlevel=auto`` is chosen so too
(:mod:`~topotorch.selection.family`), and the agent-centric frame
(:mod:`~topotorch.selection.frame`).

The estimators decide *what* is scored (each track under its own class, or under the
whole mixture); this package only fits, scores and picks, so that ours and the
baselines choose by one procedure.
"""

from topotorch.selection.criterion import (
    PREDICTION_FRACTIONS,
    mixture_prediction_scores,
    prediction_horizons,
    prediction_scores,
)
from topotorch.selection.family import ExpertChoice, choose_expert
from topotorch.selection.frame import choose_frame
from topotorch.selection.rule import (
    best_structure,
    holdout_split,
    one_standard_error_choice,
    structure_scores,
)
from topotorch.selection.search import PredictiveSearch, choose_by_prediction, choose_setting

__all__ = [
    "PREDICTION_FRACTIONS",
    "ExpertChoice",
    "PredictiveSearch",
    "best_structure",
    "choose_by_prediction",
    "choose_expert",
    "choose_frame",
    "choose_setting",
    "holdout_split",
    "mixture_prediction_scores",
    "one_standard_error_choice",
    "prediction_horizons",
    "prediction_scores",
    "structure_scores",
]
