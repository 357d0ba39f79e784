"""The Gaussian mixture experts' choices on validation: trajectory basis and pooling kappa.

An expert's ``fit`` fits the setting it is given; where a setting is ``"auto"`` it hands
the choice over to this module, which fits (or rescores) each candidate, keeps the best
by the one predictive criterion of :mod:`topotorch.selection` and leaves the
expert fitted in the chosen state, recording the same ``*_scores_`` / ``*_source_`` as
the expert's own fit of a given setting records ``"given"``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np
from sklearn.base import clone

from topotorch.errors import ConfigError
from topotorch.selection import (
    PredictiveSearch,
    best_structure,
    choose_setting,
    holdout_split,
    structure_scores,
)

if TYPE_CHECKING:
    from topotorch.lowlevel.covariance import ComponentParams

# The low level's helpers are imported where they are used: the GMM experts import this
# module, and importing topotorch.lowlevel.* first would run the package's __init__,
# which imports those experts (a cycle when this module is imported first).

__all__ = ["allocate_components", "basis_label", "choose_basis", "choose_kappa",
           "choose_structure"]

log = logging.getLogger(__name__)


def choose_kappa(owner: str, setting, n_tracks: np.ndarray,
                 score: Callable[[np.ndarray], float] | None, n_val: int):
    """(kappa, {kappa: validation score}, source) of ``pooling="shrink"``.

    A given kappa is kept (``"given"``); otherwise each of ``POOLING_GRID`` is
    scored by ``score(shrinkage weights)`` (the validation tracks' mean prediction
    score) and the best kept, ties to the smaller kappa (``"validation"``);
    without validation tracks (``score`` None), ``DEFAULT_KAPPA`` (``"default"``).
    """
    from topotorch.lowlevel.covariance import DEFAULT_KAPPA, POOLING_GRID, shrinkage_weights

    if setting is not None and setting != "auto":
        return float(setting), {}, "given"
    if score is None:
        log.info("%s: no validation tracks to choose pooling_kappa on; using kappa=%g tracks",
                 owner, DEFAULT_KAPPA)
        return DEFAULT_KAPPA, {}, "default"
    grid = [float(kappa) for kappa in POOLING_GRID]
    found = PredictiveSearch(owner, "pooling_kappa (tracks)", grid, prefer=lambda k: -k,
                             where=f"{n_val} validation tracks",
                             unit="mean prediction score, nats per coordinate").choose(
        {kappa: score(shrinkage_weights(n_tracks, kappa)) for kappa in grid})
    return found.chosen_, found.scores_, "validation"


def choose_structure(candidates, fit: Callable[[str, np.ndarray | None], ComponentParams],
                     score: Callable[[ComponentParams, np.ndarray | None], np.ndarray],
                     has_val: bool, n: int, holdout: float, seed: int,
                     cache: dict | None = None, min_train: int = 1,
                     n_jobs: int | None = None):
    """(structure, {structure: mean prediction score}, source) of ``covariance="auto"``.

    With validation tracks (``has_val``), each of ``candidates`` is fitted on all the
    training rows (``fit(structure, None)``, kept in ``cache``) and scored on them
    (``score(params, None)``, per-track scores): ``"validation"``. Otherwise on a
    seeded holdout of the n training rows (``fit(structure, train rows)``,
    ``score(params, held-out rows)``): ``"holdout"``; too few rows to split (or fewer
    than ``min_train`` left to fit on): ``"diag"``, ``"too_small"``. Ties go to the
    earlier candidate. ``n_jobs`` fits the candidates in threads
    (:func:`~topotorch.selection.rule.structure_scores`).
    """
    if has_val:
        scores = structure_scores(lambda s: fit(s, None), lambda p: score(p, None),
                                  candidates, cache, n_jobs)
        return best_structure(scores, candidates), scores, "validation"
    split = holdout_split(n, holdout, seed)
    if split is None or len(split[0]) < min_train:
        return "diag", {}, "too_small"  # the most robust structure
    scores = structure_scores(lambda s: fit(s, split[0]), lambda p: score(p, split[1]),
                              candidates, n_jobs=n_jobs)
    return best_structure(scores, candidates), scores, "holdout"


def allocate_components(curves_of: Callable[[int, int], list], n_classes: int, cap: int,
                        sizes: np.ndarray, total: int) -> list[ComponentParams]:
    """Component counts per class, greedily under the budget ``total``, by each class's
    criterion (lower is better): ``curves_of(class index, largest k)`` gives the
    (criterion, params) of k = 1 .. largest components. Each step gives one more
    component to the class whose criterion falls most, while one falls."""
    if total < n_classes:
        raise ConfigError(
            f"total_components={total} is below the number of classes ({n_classes}): "
            "every class needs a component"
        )
    curves = [curves_of(ci, min(cap, int(sizes[ci]), total - n_classes + 1))
              for ci in range(n_classes)]
    chosen = [0] * n_classes
    budget = total - n_classes
    while budget > 0:
        gains = [
            curves[c][chosen[c]][0] - curves[c][chosen[c] + 1][0]
            if chosen[c] + 1 < len(curves[c])
            else -np.inf
            for c in range(n_classes)
        ]
        best = int(np.argmax(gains))
        if not gains[best] > 0:
            break
        chosen[best] += 1
        budget -= 1
    return [curves[c][chosen[c]][1] for c in range(n_classes)]


def bic_curve(Xc: np.ndarray, fits: Sequence[ComponentParams]) -> list[tuple]:
    """(BIC on the class's training features ``Xc``, params) of each fit."""
    from topotorch.lowlevel.covariance import mixture_log_likelihood, n_parameters

    return [(-2.0 * mixture_log_likelihood(Xc, p.weights, p.means, p.covs).sum()
             + n_parameters(p) * math.log(len(Xc)), p) for p in fits]


def basis_label(basis: str, n_basis) -> str:
    """How a basis candidate is named in ``basis_scores_`` and the log."""
    return "none" if basis == "none" else f"{basis}-{int(n_basis)}"


@contextmanager
def _quiet(logger: logging.Logger):
    """The winner's refit logs nothing: its own choices were logged as a candidate's."""
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def choose_basis(est, X: np.ndarray, fit_at: Callable[[object, str, object], object],
                 score: Callable[[object], float] | None, n_val: int) -> None:
    """``basis`` / ``n_basis`` ``"auto"``: the candidate of
    :func:`~topotorch.lowlevel.basis.basis_candidates` under which the fitted expert
    predicts the validation tracks best (``score``, a callable of a fitted copy; None:
    no validation tracks, the first candidate).

    ``fit_at(model, basis, n_basis)`` fits ``model`` on ``X`` at that basis (each
    choosing its structure, components and pooling as ``est`` would). Each candidate is
    fitted on a clone; ``est`` is then fitted at the winner, quietly (the same fit again,
    whose EM fits :func:`~topotorch.lowlevel.covariance.fit_structure` kept). Records
    ``basis_``, ``n_basis_`` (None for ``"none"``), ``basis_scores_`` (label -> score)
    and ``basis_source_``.
    """
    from topotorch.lowlevel.basis import basis_candidates

    spare = est.n_basis if est.n_basis != "auto" else 10  # unused by "none"
    settings = [(basis_label(b, nb), (b, spare if nb is None else nb))
                for b, nb in basis_candidates(est.basis, est.n_basis, X.shape[1],
                                              est.basis_candidates)]
    alone = len(settings) == 1 or score is None  # one fit, of est itself
    _, label, scores, source = choose_setting(
        type(est).__name__, "trajectory basis", settings,
        lambda setting: fit_at(est if alone else clone(est), *setting), score, n_val)
    basis, n_basis = dict(settings)[label]
    if not alone:
        with _quiet(logging.getLogger("topotorch")):
            fit_at(est, basis, n_basis)
    est.basis_ = basis
    est.n_basis_ = None if basis == "none" else int(n_basis)
    est.basis_scores_, est.basis_source_ = scores, source
