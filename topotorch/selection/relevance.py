"""The adapted expert's relevance factors, chosen by how well the expert predicts.

:class:`~topotorch.lowlevel.adapted.AdaptedGMM` fits the relevances it is given; with
``"auto"`` ones it hands over to :func:`choose_relevances`, which puts the expert (and
its held-out fold experts) in the adapted state of each candidate, scores it by the
one-standard-error rule of :func:`~topotorch.selection.choose_by_prediction`
and returns the chosen pair. Adapting at a relevance needs no refit of the shared
mixture: every candidate is scored from the one shared fit's statistics.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence

import numpy as np

from topotorch.selection import choose_by_prediction

__all__ = ["DEFAULT_RELEVANCES", "choose_relevances"]

log = logging.getLogger(__name__)

# what an "auto" relevance is without tracks to choose it on
DEFAULT_RELEVANCES = {"relevance": 10.0, "covariance_relevance": math.inf}


def choose_relevances(expert, autos: Sequence[str], adapt: Callable[[float, float], None],
                      folds: Sequence[tuple], X_val: np.ndarray | None,
                      horizons: Sequence[int], class_probs_val: np.ndarray | None,
                      candidates: Sequence | None) -> tuple[float, float]:
    """(r, r_cov): each of ``autos`` (``"relevance"``, ``"covariance_relevance"``) chosen
    from ``expert.relevance_grid`` by how well the expert predicts the validation tracks
    ``X_val`` and the held-out tracks of ``folds`` (``(fold expert, tracks, class
    probabilities, adapt)``), the others given (or :data:`DEFAULT_RELEVANCES` without
    tracks to choose on). ``adapt(r, r_cov)`` puts the expert in that state. Records
    ``*_scores_`` and ``*_source_`` on ``expert``.

    Coordinate ascent: the means and weights (shared covariances), the covariances given
    them, then the means again given the covariances, which change what the adapted
    means are worth. Ties go to the larger r, the nearer to the shared fit.
    """
    owner = type(expert).__name__
    has_val = X_val is not None and len(X_val) > 0
    can_choose = has_val or bool(folds)
    value = {}
    for key, default in DEFAULT_RELEVANCES.items():
        if key not in autos:
            value[key], source = float(getattr(expert, key)), "given"
        elif not can_choose:
            log.info("%s: no validation tracks to choose %s on; %s = %g tracks",
                     owner, key, key, default)
            value[key], source = default, "default"
        else:  # a start for the search below: the shared covariances
            value[key], source = math.inf, "validation" if has_val else "folds"
        setattr(expert, f"{key}_scores_", {})
        setattr(expert, f"{key}_source_", source)
    stages = [] if not can_choose else (
        ["relevance", "covariance_relevance", "relevance"] if len(autos) == 2 else autos)
    for step, key in enumerate(stages):
        if step == 2 and math.isinf(value["covariance_relevance"]):
            break  # the covariances stayed shared: the first choice of r stands

        def apply(r, key=key):
            pair = {**value, key: float(r)}
            for expert_adapt in [adapt] + [f[3] for f in folds]:
                expert_adapt(pair["relevance"], pair["covariance_relevance"])

        value[key], scores = choose_by_prediction(
            owner, key, [float(r) for r in expert.relevance_grid], apply,
            expert, X_val, horizons, class_probs_val, candidates,
            prefer=lambda r: r, held_out=[f[:3] for f in folds],
        )
        setattr(expert, f"{key}_scores_", scores)
    return value["relevance"], value["covariance_relevance"]
