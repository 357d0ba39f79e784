"""Cross-validation for small recordings: every track tested exactly once.

Each fold trains on the other folds (with its own validation carve-out, made
by :func:`topotorch.data.splits.fold_splits`) and is tested on its own
tracks; the per-track results of all folds are then one
:class:`~topotorch.evaluation.driver.EvaluationResult` over every track, so
medians, paired confidence intervals and figures cover the whole recording.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from topotorch.data.trajectories import DatasetSplits, TrajectorySet
from topotorch.evaluation.driver import EvaluationResult

__all__ = ["CrossValidation", "cross_validate"]

log = logging.getLogger(__name__)


@dataclass
class CrossValidation:
    """The folds' results: ``test`` covers every track once, ``validation`` pools the
    folds' validation carve-outs (tracks may recur there: each fold draws its own)."""

    test: EvaluationResult
    validation: EvaluationResult | None
    fitted: list = field(default_factory=list)  # whatever ``fit`` returned, per fold
    sizes: list[dict] = field(default_factory=list)  # train / val / test of each fold


def cross_validate(
    folds: Sequence[DatasetSplits],
    fit: Callable[[DatasetSplits, int], object],
    evaluate: Callable[[object, TrajectorySet], EvaluationResult],
    keep: Callable[[object, int], None] | None = None,
) -> CrossValidation:
    """Fit and evaluate every fold.

    ``fit(fold, i)`` returns the fitted models of fold ``i``; ``evaluate(fitted,
    tracks)`` scores them on a TrajectorySet; ``keep(fitted, i)`` (optional)
    stores a fold's models before the next fold starts, so that only one fold's
    models are in memory at a time.
    """
    if not folds:
        raise ValueError("cross_validate needs at least one fold")
    tests, vals, fitted_all, sizes = [], [], [], []
    for i, fold in enumerate(folds):
        log.info("fold %d of %d: %d train, %d validation, %d test", i + 1, len(folds),
                 len(fold.train), len(fold.val), len(fold.test))
        fitted = fit(fold, i)
        tests.append(evaluate(fitted, fold.test))
        if len(fold.val):
            vals.append(evaluate(fitted, fold.val))
        if keep is not None:
            keep(fitted, i)
        else:
            fitted_all.append(fitted)
        sizes.append(fold.sizes)
    ids = [t for r in tests for t in r.ids]
    if len(set(ids)) != len(ids):
        raise ValueError("cross-validation folds overlap: a track was tested twice")
    return CrossValidation(
        test=EvaluationResult.concat(tests),
        validation=EvaluationResult.concat(vals) if vals else None,
        fitted=fitted_all,
        sizes=sizes,
    )
