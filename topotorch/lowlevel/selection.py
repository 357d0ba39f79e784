"""Model selection on the validation split, shared by the Gaussian mixture experts.

Every choice is made by how well the candidate predicts: the mean
log-likelihood of each validation track's unobserved points given its observed
ones, at 25, 50 and 75% of T (or the protocol's observed counts), per
coordinate predicted. :func:`prediction_scores` scores a fitted expert (the
whole model, with P(h | p)); :func:`mixture_prediction_scores` scores the same
quantity for one mixture's raw components (a class's own mixture on its own
validation tracks, a structure before the expert is assembled). Both give a
score per track, so a choice can weigh its margin against its noise.

- :func:`choose_by_prediction`: a value of a fitted expert's setting, by the
  one-SE rule (:func:`one_standard_error_choice`);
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
from typing import ClassVar

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils._param_validation import HasMethods

from topotorch._params import validate_params
from topotorch.errors import ConfigError
from topotorch.lowlevel.covariance import ComponentParams, prefix_log_densities

__all__ = [
    "PREDICTION_FRACTIONS",
    "ExpertChoice",
    "best_structure",
    "choose_by_prediction",
    "choose_setting",
    "holdout_split",
    "mixture_prediction_scores",
    "one_standard_error_choice",
    "prediction_horizons",
    "prediction_scores",
    "structure_scores",
]

# the shares of T a validation track is observed for when a choice is scored
PREDICTION_FRACTIONS = (0.25, 0.5, 0.75)

log = logging.getLogger(__name__)


def structure_scores(
    fit_one: Callable[[str], ComponentParams],
    score: Callable[[ComponentParams], np.ndarray],
    candidates: Sequence[str],
    cache: dict | None = None,
) -> dict[str, float]:
    """{structure: mean prediction score} of each candidate fitted by ``fit_one``.

    ``score`` maps a fitted mixture to its per-track prediction scores on the
    tracks it is judged on (:func:`mixture_prediction_scores`). Fits are kept
    in ``cache`` (structure -> params) when given, for reuse by the caller.
    """
    scores = {}
    for s in candidates:
        p = None if cache is None else cache.get(s)
        if p is None:
            p = fit_one(s)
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
    log.info("%s: %s %s chosen on %d validation tracks (mean prediction score, nats per "
             "coordinate: %s)", owner, what, label, n_val,
             ", ".join(f"{k}: {v:.4f}" for k, v in scores.items()))
    return model, label, scores, "validation"


def mixture_prediction_scores(X: np.ndarray, weights: np.ndarray, means: np.ndarray,
                              covs: np.ndarray, noise: float, horizons: Sequence[int]
                              ) -> np.ndarray:
    """(M,) the prediction score of :func:`prediction_scores` for one Gaussian mixture.

    ``X`` (M, T, 2) tracks; the mixture is over time-major flattened
    trajectories: ``weights`` (K,), ``means`` (K, 2T), ``covs`` (K, 2T, 2T), with
    ``noise`` (sigma^2) on every coordinate. Per track, the mean over ``horizons``
    of log p(x_{t+1..T} | x_{1..t}) = log p(x_{1..T}) - log p(x_{1..t}), divided by
    the 2 (T - t) coordinates predicted. Higher is better.
    """
    X = np.asarray(X, dtype=np.float64)
    m, t_all = X.shape[0], X.shape[1]
    hs = np.asarray(horizons, dtype=np.int64)
    with np.errstate(divide="ignore"):
        log_w = np.log(np.asarray(weights, dtype=np.float64))
    dens = prefix_log_densities(X.reshape(m, 2 * t_all), log_w, means, covs, noise,
                                np.r_[hs, t_all])  # (M, H + 1, K)
    top = dens.max(axis=-1, keepdims=True)
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        marg = np.log(np.exp(dens - safe).sum(axis=-1)) + safe[..., 0]  # (M, H + 1)
    future = marg[:, -1:] - marg[:, :-1]
    return np.mean(future / (2.0 * (t_all - hs))[None, :], axis=1)


def prediction_horizons(n_steps: int, fractions: Sequence[float] = PREDICTION_FRACTIONS
                        ) -> list[int]:
    """The observed counts of :func:`prediction_scores`: ``fractions`` of T, each in [1, T-1]."""
    return sorted({max(1, min(int(n_steps) - 1, int(round(f * n_steps)))) for f in fractions})


def prediction_scores(expert, X: np.ndarray, horizons: Sequence[int],
                      class_probs: np.ndarray | None = None,
                      candidates: Sequence | None = None) -> np.ndarray:
    """(M,) how well a fitted mixture expert predicts each track of ``X`` (M, T, 2).

    Per track, the mean over ``horizons`` of log p(x_{t+1..T} | y_{1..t}) divided by
    the 2 (T - t) coordinates predicted, so every horizon weighs alike
    (``expert.future_log_likelihood``; ``class_probs`` (M, H, C) over
    ``candidates``, None for the training class frequencies). Higher is better.
    """
    hs = np.asarray(horizons, dtype=np.int64)
    ll = expert.future_log_likelihood(X, hs, class_probs, candidates)  # (M, H)
    return np.mean(ll / (2.0 * (X.shape[1] - hs))[None, :], axis=1)


def one_standard_error_choice(per_track: Mapping, prefer: Callable[[object], object]):
    """(chosen, {value: mean score}) from per-track scores (higher is better).

    The best mean wins unless a more preferred value (larger ``prefer(value)``) is
    within one standard error of the paired per-track difference of it: a few
    validation tracks cannot then pull the choice away from the simpler model by
    noise. Non-finite per-track scores count as -inf.
    """
    per_track = {v: np.where(np.isfinite(sc), sc, -np.inf) for v, sc in per_track.items()}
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


def choose_by_prediction(owner: str, what: str, values: Sequence, apply: Callable[[object], None],
                         expert, X_val: np.ndarray, horizons: Sequence[int],
                         class_probs: np.ndarray | None = None,
                         candidates: Sequence | None = None,
                         prefer: Callable[[object], object] | None = None,
                         held_out: Sequence[tuple] = ()):
    """The value of ``values`` under which ``expert`` predicts ``X_val`` best, by
    :func:`one_standard_error_choice`.

    ``apply(value)`` puts the expert (and the experts of ``held_out``) in that
    state; each is scored per track by :func:`prediction_scores`. ``held_out``
    adds ``(fold_expert, X_fold, class_probs_fold)`` triples: experts fitted
    without the tracks ``X_fold`` they are scored on (cross-validation folds),
    whose per-track scores join the validation tracks' (``X_val`` may then be
    empty). ``prefer`` ranks the values by simplicity (default: the earlier
    value). Returns ``(chosen, {value: mean score})``, logged with every score
    and the margin.
    """
    judges = [(expert, X_val, class_probs)] if X_val is not None and len(X_val) else []
    judges += [tuple(j) for j in held_out]
    if not judges:
        raise ConfigError(f"{owner}: no tracks to choose {what} on")
    per_track: dict = {}
    for v in values:
        apply(v)
        per_track[v] = np.concatenate([prediction_scores(e, x, horizons, p, candidates)
                                       for e, x, p in judges])
    order = {v: i for i, v in enumerate(values)}
    chosen, scores = one_standard_error_choice(
        per_track, prefer if prefer is not None else (lambda v: -order[v]))
    best = max(scores, key=scores.get)
    n_val = 0 if X_val is None else len(X_val)
    where = f"{n_val} validation tracks"
    if held_out:
        where += (f" and {sum(len(j[1]) for j in held_out)} training tracks held out in "
                  f"{len(held_out)} folds")
    log.info("%s: %s = %s chosen by prediction on %s at t = %s "
             "(nats per coordinate: %s; best %s, %+.4g over the choice; one-SE rule)", owner,
             what, chosen, where, list(map(int, horizons)),
             ", ".join(f"{v}: {s:.4f}" for v, s in scores.items()), best,
             scores[best] - scores[chosen])
    return chosen, scores


class ExpertChoice(BaseEstimator):
    """``lowlevel=auto``: candidate experts, of which the run keeps the one whose whole
    model predicts the validation tracks best (:func:`prediction_scores`, with the
    fitted high level's P(h | p); :func:`one_standard_error_choice`, ties to the
    earlier candidate).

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
