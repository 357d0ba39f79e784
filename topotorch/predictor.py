"""Where the two levels meet: P(h | p) from a high-level predictor weights a low-level expert."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from numbers import Integral
from typing import TYPE_CHECKING

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted

from topotorch.data.trajectories import TrajectorySet
from topotorch.distributions import TrajectoryMixture
from topotorch.errors import ConfigError, DataError, ModelFileError, SceneError
from topotorch.io import TIME_BASES, ModelBundle, check_field, load_file, save_file
from topotorch.selection import (
    choose_by_prediction,
    prediction_horizons,
    prediction_scores,
)
from topotorch.topology.scene import Scene
from topotorch.topology.signature import partial_signatures
from topotorch.topology.words import Word

if TYPE_CHECKING:  # annotations only: the levels are given, never imported here
    from topotorch.highlevel.base import HighLevelPredictor
    from topotorch.lowlevel.base import LowLevelExpert

log = logging.getLogger(__name__)


def _check_queries(Y: np.ndarray, t_obs: int, n_steps: int) -> np.ndarray:
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 2:
        Y = Y[None]
    if Y.ndim != 3 or Y.shape[-1] != 2:
        raise DataError(f"queries must have shape (B, t, 2), got {Y.shape}")
    if len(Y) == 0:
        raise DataError("queries: an empty batch (B = 0); give at least one query")
    if Y.shape[1] > n_steps:
        raise DataError(
            f"queries have {Y.shape[1]} points, more than the model's T={n_steps} "
            "(resample them to T points)"
        )
    if not 0 <= t_obs <= n_steps:
        raise DataError(f"t_obs must be in [0, {n_steps}], got {t_obs}")
    if Y.shape[1] < t_obs:
        raise DataError(f"t_obs={t_obs} but the queries have only {Y.shape[1]} points")
    if not np.isfinite(Y[:, :t_obs]).all():
        raise DataError("observed points contain NaN or inf")
    return Y


def fit_expert(expert, data: TrajectorySet, validation: TrajectorySet | None = None,
               class_probs_val: np.ndarray | None = None,
               candidates: Sequence[Word] | None = None,
               horizons_val: Sequence[int] | None = None,
               class_probs_train: np.ndarray | None = None,
               horizons_train: Sequence[int] | None = None):
    """Fit a low-level expert on ``data``; choices it makes use ``validation``.

    Every expert's ``fit`` takes the same arguments
    (:meth:`~topotorch.lowlevel.base.LowLevelExpert.fit`), and each gets them all: the
    validation tracks' P(h | p) at ``horizons_val`` (``class_probs_val`` (M, H, C) over
    ``candidates``) when the caller has a high level to give them, and the training
    tracks' (``class_probs_train`` at ``horizons_train``) when the expert reads them.
    An expert ignores what it does not use.
    """
    has_val = validation is not None and len(validation) > 0
    return expert.fit(
        data.trajectories, data.words,
        valid=data.valid,
        X_val=validation.trajectories if has_val else None,
        words_val=list(validation.words) if has_val else None,
        class_probs_val=class_probs_val if has_val else None,
        candidates=candidates if (has_val and class_probs_val is not None)
        or class_probs_train is not None else None,
        horizons_val=horizons_val,
        class_probs_train=class_probs_train,
        horizons_train=horizons_train,
    )


# folds of the high level whose P(h | p) an expert that learns from it gets for its own
# training tracks (TopologyInformedPredictor.held_out_class_probs)
HELD_OUT_FOLDS = 5
# the exponents ``tempered`` class weighting chooses from (0: the paper's, 1: joint)
TAU_GRID = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0)


class TopologyInformedPredictor(BaseEstimator):
    """The paper's model: P(X | p, Y_obs) = sum_h P(h | p) P(X | h, Y_obs).

    ``highlevel`` is any :class:`~topotorch.highlevel.base.HighLevelPredictor`,
    ``lowlevel`` any :class:`~topotorch.lowlevel.base.LowLevelExpert`.
    """

    def __init__(self, highlevel: HighLevelPredictor, lowlevel: LowLevelExpert,
                 validation_horizons: Sequence[int] | None = None):
        self.highlevel = highlevel
        self.lowlevel = lowlevel
        self.validation_horizons = validation_horizons

    def fit(self, data: TrajectorySet,
            validation: TrajectorySet | None = None) -> TopologyInformedPredictor:
        """Fit both levels on ``data``; whatever they choose (structures, early stopping)
        is chosen on ``validation`` when it is given and not empty.

        The high level is fitted first; an expert that chooses by how well it predicts
        the validation tracks is given their P(h | p) at ``validation_horizons``
        (default 25, 50 and 75% of T), so its choices are scored as the whole model
        will predict.
        """
        self.scene_ = data.scene
        has_val = validation is not None and len(validation) > 0
        self.highlevel.fit(data.words, alphabet=data.scene.alphabet,
                           validation_words=list(validation.words) if has_val else None)
        scores_train = self.lowlevel.reads_training_class_probs
        hs = self._validation_horizons(data.n_steps) if has_val or scores_train else None
        probs = self.horizon_class_probs(validation, hs) if has_val else None
        # the training tracks' P(h | p) where the expert reads them (its prefixes' cuts);
        # an expert that trains on them gets each track's from a high level fitted
        # without it, as a test track's is
        hs_train = self.lowlevel.training_horizons(data.n_steps, hs) if scores_train else None
        held_out = self.lowlevel.wants_held_out_class_probs
        probs_train = None if not scores_train else (
            self.held_out_class_probs(data, hs_train) if held_out
            else self.horizon_class_probs(data, hs_train))
        fit_expert(self.lowlevel, data, validation, probs, self.candidates_, hs, probs_train,
                   hs_train)
        self.n_steps_ = data.n_steps
        if (getattr(self.lowlevel, "class_weighting", None) == "tempered"
                and getattr(self.lowlevel, "tau", None) == "auto"):
            self._choose_tau(validation if has_val else None)
        return self

    def _choose_tau(self, validation: TrajectorySet | None) -> None:
        """``tempered`` weighting: the exponent of P(Y | h) under which the model predicts
        the validation tracks' unobserved points from their observed ones best (P(h | p)
        from the fitted high level), by the one criterion and the one-SE rule of every
        choice (:func:`~topotorch.selection.choose_by_prediction`; within noise
        the larger tau, the nearer to the joint rule); 1 without validation."""
        low = self.lowlevel
        low.tau_scores_ = {}
        if validation is None:
            low.tau_, low.tau_source_ = 1.0, "default"
            log.info("tempered class weighting: no validation split; tau = 1 (joint)")
            return
        hs = self._validation_horizons(validation.n_steps)
        probs = self.horizon_class_probs(validation, hs)

        def apply(tau):
            low.tau_ = float(tau)

        chosen, scores = choose_by_prediction(
            "tempered class weighting", "tau", [float(t) for t in TAU_GRID], apply, low,
            validation.trajectories, hs, probs, self.candidates_, prefer=lambda t: t)
        low.tau_, low.tau_source_ = float(chosen), "validation"
        low.tau_scores_ = {float(t): float(v) for t, v in scores.items()}

    def _validation_horizons(self, n_steps: int) -> list[int]:
        if self.validation_horizons is None:
            return prediction_horizons(n_steps)
        hs = sorted({int(t) for t in self.validation_horizons})
        if not hs or hs[0] < 1 or hs[-1] >= n_steps:
            raise ConfigError(f"validation_horizons must lie in [1, T-1={n_steps - 1}], "
                              f"got {list(self.validation_horizons)}")
        return hs

    def prediction_scores(self, data: TrajectorySet) -> np.ndarray:
        """(N,) how well the fitted model predicts each track of ``data`` from its start
        (:func:`~topotorch.selection.prediction_scores` at the validation horizons,
        with this model's P(h | p)): the criterion every choice on validation uses."""
        self._check_fitted()
        hs = self._validation_horizons(data.n_steps)
        return prediction_scores(self.lowlevel, data.trajectories, hs,
                                 self.horizon_class_probs(data, hs), self.candidates_)

    def horizon_class_probs(self, data: TrajectorySet, horizons: Sequence[int]) -> np.ndarray:
        """(N, H, C) P(h | p) of each track's partial signature after each horizon."""
        partials = partial_signatures(data.trajectories, self.scene_)
        return np.stack([self.class_probs([p[t - 1] for p in partials]) for t in horizons],
                        axis=1)

    def held_out_class_probs(self, data: TrajectorySet, horizons: Sequence[int],
                             n_folds: int = HELD_OUT_FOLDS, seed: int = 0) -> np.ndarray:
        """(N, H, C) P(h | p) of each track of ``data`` (the training tracks) after each
        horizon, from a copy of the high level fitted on the other folds of a seeded
        ``n_folds``-fold split: probabilities as out of sample as a test track's, for an
        expert that learns from them (P(h | p) of a track whose word the high level has
        seen is sharper than any test track's). Over ``candidates_``; a candidate a fold
        cannot name has probability 0 there."""
        from sklearn.base import clone

        n = len(data)
        col = {w: j for j, w in enumerate(self.candidates_)}
        partials = partial_signatures(data.trajectories, self.scene_)
        out = np.zeros((n, len(horizons), len(col)))
        folds = np.array_split(np.random.default_rng(seed).permutation(n), min(n_folds, n))
        for fold in folds:
            rest = np.setdiff1d(np.arange(n), fold)
            if len(rest) == 0:
                out[fold] = self.horizon_class_probs(data.subset(fold), horizons)
                continue
            high = clone(self.highlevel).fit([data.words[i] for i in rest],
                                             alphabet=data.scene.alphabet)
            keep = [(k, col[w]) for k, w in enumerate(high.candidates_) if w in col]
            src, dst = (np.array([a for a, _ in keep], dtype=int),
                        np.array([b for _, b in keep], dtype=int))
            for j, t in enumerate(horizons):
                probs = high.predict_proba([partials[i][t - 1] for i in fold])
                out[fold[:, None], j, dst[None, :]] = probs[:, src]
        return out

    @property
    def candidates_(self) -> list[Word]:
        return self.highlevel.candidates_

    def check_scene(self, scene: Scene) -> None:
        diff = self.scene_.differences(scene)
        if diff:
            raise SceneError(
                f"the model was trained on scene {self.scene_.name or '(unnamed)'} but is used "
                f"with scene {scene.name or '(unnamed)'}, which differs: {'; '.join(diff[:4])}"
                " (the letters of the two scenes do not mean the same thing)"
            )

    def partial_words(self, Y: np.ndarray, t_obs: int) -> list[Word]:
        """The reduced partial signature of each query's first ``t_obs`` points."""
        if t_obs == 0:
            return [()] * len(Y)
        return [p[-1] for p in partial_signatures(list(Y[:, :t_obs]), self.scene_)]

    def class_probs(self, partials: Sequence[Word]) -> np.ndarray:
        """P(h | p): (B, len(candidates_))."""
        return self.highlevel.predict_proba(partials)

    def _check_fitted(self) -> None:
        check_is_fitted(self, "n_steps_", msg="%(name)s is not fitted: call fit(data) first")

    def posterior(self, Y: np.ndarray, t_obs: int) -> TrajectoryMixture:
        """The mixture over whole trajectories given the first ``t_obs`` points of each query."""
        self._check_fitted()
        Y = _check_queries(Y, t_obs, self.n_steps_)
        probs = self.class_probs(self.partial_words(Y, t_obs))
        return self.lowlevel.posterior(Y, t_obs, probs, candidates=self.candidates_)

    # --------------------------------------------------------------- storage
    def save(self, path: str | os.PathLike, baselines: Mapping[str, NaivePredictor] | None = None,
             meta: dict | None = None, time_base: str = "normalized",
             dt: float | None = None) -> None:
        """Write one model file: both levels, the scene, the baselines, the time base.

        Parameters
        ----------
        path : path-like
            The file to write (atomically).
        baselines : mapping of str to NaivePredictor, optional
            Baselines trained beside this model, stored by name.
        meta : dict, optional
            Anything the caller records (a run's configuration, its fold).
        time_base : {"normalized", "index", "fixed_rate"}
            How tracks were put on T steps; the online predictor reads it from the file.
        dt : float, optional
            Seconds per step, for ``time_base="fixed_rate"``.
        """
        self._check_fitted()
        if time_base not in TIME_BASES:
            raise ConfigError(f"time_base must be one of {', '.join(TIME_BASES)}, "
                              f"got {time_base!r}")
        if time_base == "fixed_rate" and not (dt is not None and float(dt) > 0):
            raise ConfigError(f"time_base='fixed_rate' needs dt > 0 seconds, got {dt!r}")
        baselines = dict(baselines or {})
        save_file(
            path,
            "TopologyInformedPredictor",
            {
                "scene": self.scene_.to_dict(),
                "n_steps": int(self.n_steps_),
                "highlevel": self.highlevel,
                "lowlevel": self.lowlevel,
                "baselines": {name: b.expert for name, b in baselines.items()},
                "time_base": time_base,
                "dt": None if time_base != "fixed_rate" else float(dt),
                "meta": meta or {},
            },
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> TopologyInformedPredictor:
        """The predictor of a model file (:func:`load_bundle` gives the baselines too)."""
        return load_bundle(path).model


class NaivePredictor(BaseEstimator):
    """A baseline without topology around one expert: the paper's naive GMM, or constant
    velocity."""

    def __init__(self, expert: LowLevelExpert, validation_horizons: Sequence[int] | None = None):
        self.expert = expert
        self.validation_horizons = validation_horizons

    def fit(self, data: TrajectorySet, validation: TrajectorySet | None = None) -> NaivePredictor:
        """Fit the expert on ``data``; what it chooses, it chooses by how well it predicts
        ``validation`` from the first t points, t in ``validation_horizons`` (default 25,
        50 and 75% of T), as :class:`TopologyInformedPredictor` does."""
        self.scene_ = data.scene
        self.n_steps_ = data.n_steps
        hs = None if self.validation_horizons is None else list(self.validation_horizons)
        fit_expert(self.expert, data, validation, horizons_val=hs)
        return self

    @classmethod
    def from_fitted(cls, expert: LowLevelExpert, data: TrajectorySet,
                    validation_horizons: Sequence[int] | None = None) -> NaivePredictor:
        """The baseline around an ``expert`` already fitted on ``data`` exactly as
        :meth:`fit` would fit it (an adapted expert's shared mixture is one), without
        fitting it again."""
        check_is_fitted(expert, msg="%(name)s is not fitted: call fit first, or use "
                        "NaivePredictor(expert).fit(data)")
        out = cls(expert, validation_horizons=validation_horizons)
        out.scene_ = data.scene
        out.n_steps_ = data.n_steps
        return out

    def posterior(self, Y: np.ndarray, t_obs: int) -> TrajectoryMixture:
        check_is_fitted(self, "n_steps_", msg="%(name)s is not fitted: call fit(data) first")
        Y = _check_queries(Y, t_obs, self.n_steps_)
        return self.expert.posterior(Y, t_obs)


def load_bundle(path: str | os.PathLike) -> ModelBundle:
    """Everything a model file written by :meth:`TopologyInformedPredictor.save` holds."""
    data = load_file(path, kind="TopologyInformedPredictor")
    if not isinstance(data, dict):
        raise ModelFileError(f"{path}: the payload is not a mapping")
    missing = [k for k in ("scene", "n_steps", "highlevel", "lowlevel") if k not in data]
    if missing:
        raise ModelFileError(f"{path}: missing {', '.join(map(repr, missing))}")
    # the levels the file restored (their modules are imported by now)
    from topotorch.highlevel.base import HighLevelPredictor
    from topotorch.lowlevel.base import LowLevelExpert

    baseline_experts = dict(data.get("baselines") or {})
    parts = {"highlevel": (data["highlevel"], HighLevelPredictor),
             "lowlevel": (data["lowlevel"], LowLevelExpert),
             **{f"baselines.{name}": (e, LowLevelExpert) for name, e in baseline_experts.items()}}
    for key, (part, base) in parts.items():
        if not isinstance(part, base):
            raise ModelFileError(f"{path}: {key} holds a {type(part).__name__}, not a "
                                 f"{base.__name__}")
    check_field(data["n_steps"], [Interval(Integral, 2, None, closed="left")],
                f"{path}: parameter n_steps")
    for key, (part, _) in parts.items():
        if key != "highlevel" and getattr(part, "n_steps_", data["n_steps"]) != data["n_steps"]:
            raise ModelFileError(f"{path}: parameter {key}.n_steps_ is {part.n_steps_}, "
                                 f"not the model's n_steps={data['n_steps']}")
    model = TopologyInformedPredictor(data["highlevel"], data["lowlevel"])
    try:
        model.scene_ = Scene.from_dict(data["scene"], source=str(path))
        model.n_steps_ = int(data["n_steps"])
    except (SceneError, TypeError, ValueError) as err:
        raise ModelFileError(f"{path}: bad scene or n_steps: {err}") from None
    meta = data.get("meta") or {}
    time_base, dt = data.get("time_base"), data.get("dt")
    if time_base not in TIME_BASES or (time_base == "fixed_rate" and not (
            isinstance(dt, (int, float)) and dt > 0)):
        raise ModelFileError(f"{path}: bad time base {time_base!r} (dt={dt!r})")
    baselines = {}
    for name, expert in baseline_experts.items():
        b = NaivePredictor(expert)
        b.scene_, b.n_steps_ = model.scene_, model.n_steps_
        baselines[name] = b
    return ModelBundle(model=model, baselines=baselines, time_base=time_base,
                       dt=None if dt is None else float(dt), meta=meta)


def load(path: str | os.PathLike) -> ModelBundle:
    """Restore a model file (no config needed): the predictor, its baselines, the time base."""
    return load_bundle(path)
