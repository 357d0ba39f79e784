"""Model selection on the validation split, shared by the per-class GMM and the naive GMM.

Two choices live here, each made by the mean log-likelihood of held-out
tracks under the noisy model (the same criterion everywhere):

- :func:`structure_scores` / :func:`best_structure`: a mixture's covariance
  structure, fitted on some tracks and scored on others (a class's own
  validation tracks, or a seeded holdout of its training tracks from
  :func:`holdout_split`);
- :func:`choose_setting`: a whole fitting setting (for example the trajectory
  basis and its size), by fitting one copy of the estimator per candidate
  and keeping the best by a caller's validation score.

The estimators decide *what* is scored (each track under its own class, or
under the whole mixture); this module only fits, scores and picks, so ours and
the baseline choose by one procedure.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from topotorch.lowlevel.covariance import ComponentParams, mixture_log_likelihood

__all__ = [
    "best_structure",
    "choose_setting",
    "holdout_split",
    "structure_scores",
]

log = logging.getLogger(__name__)


def structure_scores(
    fit_one: Callable[[str], ComponentParams],
    X_score: np.ndarray,
    candidates: Sequence[str],
    noise,
    cache: dict | None = None,
) -> dict[str, float]:
    """{structure: mean log-likelihood of ``X_score``} of each candidate fitted by ``fit_one``.

    ``noise`` is the observation noise of the features (a variance, or a
    covariance matrix in basis-weight space). Fits are kept in ``cache``
    (structure -> params) when given, for reuse by the caller.
    """
    scores = {}
    for s in candidates:
        p = None if cache is None else cache.get(s)
        if p is None:
            p = fit_one(s)
            if cache is not None:
                cache[s] = p
        ll = mixture_log_likelihood(X_score, p.weights, p.means, p.covs, noise=noise)
        mean = float(np.mean(ll))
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


def choose_setting(
    owner: str,
    what: str,
    settings: Sequence[tuple[str, dict]],
    fit: Callable[[dict], object],
    score: Callable[[object], float] | None,
    n_val: int = 0,
):
    """Fit one model per ``(label, setting)`` and keep the best by ``score`` (higher is better).

    Returns ``(model, label, scores, source)``: ``scores`` maps each label to
    its validation score, ``source`` is ``"validation"``, ``"given"`` (one
    setting only: nothing to choose) or ``"default"`` (``score`` None, no
    validation tracks: the first setting is fitted, alone). Ties go to the
    earlier setting. Non-finite scores lose.
    """
    if len(settings) == 1 or score is None:
        label, setting = settings[0]
        if score is None and len(settings) > 1:
            log.info("%s: no validation tracks to choose the %s on; using %s", owner, what, label)
        return fit(setting), label, {}, "given" if len(settings) == 1 else "default"
    best = None
    scores: dict[str, float] = {}
    for label, setting in settings:
        model = fit(setting)
        s = float(score(model))
        scores[label] = s if math.isfinite(s) else -math.inf
        if best is None or scores[label] > scores[best[0]]:
            best = (label, model)
    label, model = best
    log.info("%s: %s %s chosen on %d validation tracks (mean log-likelihood %s)", owner, what,
             label, n_val, ", ".join(f"{k}: {v:.4g}" for k, v in scores.items()))
    return model, label, scores, "validation"
