"""The rule every choice applies to its candidates' scores, and the structure helpers.

- :func:`one_standard_error_choice`: the best mean score, unless a simpler
  candidate is within one standard error of it;
- :func:`structure_scores` / :func:`best_structure`: a mixture's covariance
  structure, fitted on some tracks and scored on others (a class's own
  validation tracks, or a seeded holdout of its training tracks from
  :func:`holdout_split`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from joblib import Parallel, delayed
from threadpoolctl import threadpool_limits

if TYPE_CHECKING:
    from topotorch.lowlevel.covariance import ComponentParams

__all__ = [
    "best_structure",
    "holdout_split",
    "one_standard_error_choice",
    "structure_scores",
]


def one_standard_error_choice(per_track: Mapping, prefer: Callable[[object], object]):
    """(chosen, {value: mean score}) from per-track scores (higher is better).

    The best mean wins unless a more preferred value (larger ``prefer(value)``) is
    within one standard error of the paired per-track difference of it: a few
    validation tracks cannot then pull the choice away from the simpler model by
    noise. Non-finite per-track scores count as -inf. With one score per value
    there is no standard error: the best wins, ties to the more preferred.
    """
    per_track = {v: np.where(np.isfinite(sc), sc, -np.inf)
                 for v, sc in ((v, np.atleast_1d(np.asarray(sc, dtype=np.float64)))
                               for v, sc in per_track.items())}
    scores = {v: float(np.mean(sc)) for v, sc in per_track.items()}
    best = max(scores, key=lambda v: (scores[v], prefer(v)))
    for v in sorted(scores, key=prefer, reverse=True):
        if v == best:
            break
        diff = per_track[best] - per_track[v]
        m = len(diff)
        if m < 2 or not np.isfinite(diff).all():
            continue
        if scores[best] - scores[v] <= float(np.std(diff, ddof=1) / math.sqrt(m)):
            return v, scores
    return best, scores


def structure_scores(
    fit_one: Callable[[str], ComponentParams],
    score: Callable[[ComponentParams], np.ndarray],
    candidates: Sequence[str],
    cache: dict | None = None,
    n_jobs: int | None = None,
) -> dict[str, float]:
    """{structure: mean prediction score} of each candidate fitted by ``fit_one``.

    ``score`` maps a fitted mixture to its per-track prediction scores on the
    tracks it is judged on
    (:func:`~topotorch.selection.criterion.mixture_prediction_scores`). Fits are
    kept in ``cache`` (structure -> params) when given, for reuse by the caller.
    ``n_jobs`` (joblib's count; None: one) fits the candidates in threads, every
    BLAS call on one thread meanwhile, so the fits are the ones a single thread makes.
    """
    fitted = {} if cache is None else {s: cache[s] for s in candidates if s in cache}
    todo = [s for s in candidates if fitted.get(s) is None]
    if todo and n_jobs not in (None, 1):
        with threadpool_limits(limits=1, user_api="blas"):
            made = Parallel(n_jobs=n_jobs, prefer="threads")(delayed(fit_one)(s) for s in todo)
        fitted.update(zip(todo, made, strict=True))
    scores = {}
    for s in candidates:
        p = fitted.get(s)
        if p is None:
            p = fitted[s] = fit_one(s)
        if cache is not None:
            cache[s] = p
        mean = float(np.mean(score(p)))
        scores[s] = mean if math.isfinite(mean) else -math.inf
    return scores


def best_structure(scores: Mapping[str, float], order: Sequence[str]) -> str:
    """The best-scoring structure; ties go to the earlier one in ``order``."""
    order = list(order)
    return max(scores, key=lambda s: (scores[s], -order.index(s)))


def holdout_split(n: int, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(train, test) indices of a seeded holdout of ``fraction`` of n tracks, or None
    when there are too few to split (a test track and two training tracks at least)."""
    n_test = int(round(float(fraction) * n))
    if n_test < 1 or n - n_test < 2:
        return None
    perm = np.random.default_rng(seed).permutation(n)
    return perm[n_test:], perm[:n_test]
