"""Online prediction: class probabilities and the predicted future after every observation.

:class:`OnlinePredictor` wraps a fitted
:class:`~topotorch.predictor.TopologyInformedPredictor` and takes one position at a
time. After each it reports the reduced partial signature p, P(h | p, Y) over the
candidate words, the mixture over the whole trajectory given the points so far (the
same one ``model.posterior(Y, t)`` gives for the same prefix) and the most likely
class. It composes each level's own incremental form and re-implements none:

- the partial signature grows by the crossings of the newest segment only, found by
  :class:`~topotorch.topology.SignatureTracker` with the batch crossing kernel;
- the high level's :meth:`~topotorch.highlevel.base.HighLevelPredictor.tracker` keeps
  the reduced partial (VOMP: its suffix automaton, one table lookup per letter, with a
  stack of states so that a cancelling crossing pops back); P(h | p) rows are computed
  once per distinct partial;
- the low level's :meth:`~topotorch.lowlevel.base.LowLevelExpert.tracker` conditions
  on the growing prefix (ClassGMM / NaiveGMM: O(K T) per point with the Cholesky
  factors of fit time, :mod:`topotorch.lowlevel.gaussian_tracker`; other experts, the
  MDN: ``posterior`` on the whole prefix at every step).

Time bases. The model's T steps are either evenly spaced over each whole trajectory
(``time_base: normalized``, the paper; the step index of a point is then only known
once the trajectory has ended) or one every ``dt`` seconds from the first
observation (``time_base: fixed_rate``). With a fixed-rate model, give
``update(xy, t)`` the time of each observation: the points are interpolated onto
the grid t0 + k dt as they arrive, and one update may complete zero or several
steps. Without timestamps, each ``update(xy)`` is taken as the next model step.

A track that leaves the scene's region or has a point inside an obstacle is still
predicted (the models have never seen such points, so treat the output with care):
the Prediction's ``outside_region`` / ``in_obstacle`` flags are set from then on and
an :class:`OffSceneWarning` is issued once per track. After the T-th step the
prediction is final (``complete``); later points are checked but not used.
:meth:`OnlinePredictor.reset` starts the next track.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from topotorch.data.trajectories import SPAN_OVERFLOW, span_overflows
from topotorch.distributions import TrajectoryMixture
from topotorch.errors import ConfigError, DataError, OffSceneWarning
from topotorch.io import ModelBundle
from topotorch.topology import geometry
from topotorch.topology.signature import SignatureTracker
from topotorch.topology.words import Word, reduce

__all__ = ["OnlinePredictor", "Prediction"]

_CACHE_WORDS = 4096  # distinct partials whose rows are kept between tracks


@dataclass
class Prediction:
    """What :meth:`OnlinePredictor.update` returns after an observation.

    Attributes:
        step: model steps observed so far (t, 1..T).
        time: time (s) of the latest model step; None without timestamps.
        partial: the reduced partial signature of the observed steps.
        candidates: the high level's candidate words (the columns of the probabilities).
        prior_probs: (C,) P(h | p), from the partial signature alone.
        class_probs: (C,) P(h | p, Y), also weighing how well each class's experts
            explain the observed points (0 for candidates without an expert).
        mixture: the posterior over the whole trajectory (batch of 1, T steps).
        top_class: the most likely class under ``class_probs``.
        next_letter_probs: P(next crossing | p) over ``alphabet``, or None when the
            high level does not provide it.
        alphabet: the letters of ``next_letter_probs``.
        outside_region, in_obstacle: the track has had a point outside the region or
            inside an obstacle.
        complete: all T steps are observed; later points are not used.
    """

    step: int
    time: float | None
    partial: Word
    candidates: list[Word]
    prior_probs: np.ndarray
    class_probs: np.ndarray
    mixture: TrajectoryMixture
    top_class: Word
    next_letter_probs: np.ndarray | None = None
    alphabet: tuple[int, ...] = ()
    outside_region: bool = False
    in_obstacle: bool = False
    complete: bool = False

    @property
    def top_class_prob(self) -> float:
        return float(np.max(self.class_probs))

    @property
    def top_component(self) -> int:
        return int(self.mixture.top_component()[0])

    def future_mean(self) -> np.ndarray:
        """(T - step, 2) mean of the top component over the steps not yet observed."""
        return self.mixture.means[0, self.top_component, self.step :].copy()

    def top_classes(self, k: int = 3) -> list[tuple[Word, float]]:
        """The ``k`` most likely classes with P(h | p, Y), most likely first."""
        order = np.argsort(-self.class_probs, kind="stable")[: max(0, int(k))]
        return [(self.candidates[i], float(self.class_probs[i])) for i in order]


class OnlinePredictor:
    """Streaming predictions from a fitted TopologyInformedPredictor, one point at a time.

    Parameters
    ----------
    model : ModelBundle or TopologyInformedPredictor
        What :func:`topotorch.load` returns (its time base comes with it), or a fitted
        predictor (taken as ``time_base="normalized"`` unless ``dt`` is given).
    dt : float, optional
        Seconds between model steps, for ``update(xy, t)``; default: the bundle's ``dt``
        for a model trained with ``time_base: fixed_rate``.
    region_tolerance : float
        Metres (finite, >= 0) a point may lie outside the region before the track is
        flagged (points on the boundary count as inside).
    """

    def __init__(self, model, dt: float | None = None, region_tolerance: float = 1e-6):
        bundle = model if isinstance(model, ModelBundle) else None
        model = bundle.model if bundle is not None else model
        if not hasattr(model, "scene_") or not hasattr(model, "n_steps_"):
            raise ConfigError("OnlinePredictor needs a fitted TopologyInformedPredictor "
                              "(or the ModelBundle topotorch.load returns)")
        self.model = model
        self.time_base_ = bundle.time_base if bundle is not None else None
        self.dt = (bundle.dt if bundle is not None else None) if dt is None else dt
        if self.dt is not None:
            try:
                self.dt = float(self.dt)
            except (TypeError, ValueError):
                self.dt = float("nan")
            if not (np.isfinite(self.dt) and self.dt > 0):
                raise ConfigError(f"dt must be a positive number of seconds, got {dt!r}")
        try:
            self.region_tolerance = float(region_tolerance)
        except (TypeError, ValueError):
            self.region_tolerance = float("nan")
        # NaN compares false: no point would ever be flagged outside the region
        if not (np.isfinite(self.region_tolerance) and self.region_tolerance >= 0):
            raise ConfigError("region_tolerance must be a finite number of metres >= 0, "
                              f"got {region_tolerance!r}")
        self.scene_ = model.scene_
        self.n_steps_ = int(model.n_steps_)
        self.candidates_ = list(model.candidates_)
        # each level's own incremental form: the crossing kernel of the batch path, the
        # high level's tracker (VOMP: its automaton), the expert's tracker (GMMs: O(K T))
        self._signature = SignatureTracker(self.scene_)
        self._word_tracker = model.highlevel.tracker()
        self._expert_tracker = model.lowlevel.tracker()
        # bounding boxes as plain floats: a handful of comparisons beat numpy calls here
        self._obs_boxes = [
            (k, *map(float, o.polygon.min(0)), *map(float, o.polygon.max(0)))
            for k, o in enumerate(self.scene_.obstacles)
        ]
        self._alphabet = tuple(getattr(model.highlevel, "alphabet_", ()))
        self._cand_index = {w: j for j, w in enumerate(self.candidates_)}
        # (modelled classes, component classes) -> (K, C) 0/1 map onto the candidates
        self._class_map: tuple[list[Word], np.ndarray, np.ndarray] | None = None
        self._priors: dict[Word, np.ndarray] = {}
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the current track; the next update starts a new one."""
        self._t = 0
        self._t0: float | None = None  # the track's first time
        self._last_time: float | None = None
        self._last_point: np.ndarray | None = None
        self._timed: bool | None = None
        self._step_time: float | None = None
        self._signature.reset()
        self._outside = self._inside_obstacle = False
        self._last: Prediction | None = None
        self._word_tracker.reset()
        self._expert_tracker.reset()
        self.n_updates_ = 0

    @property
    def step(self) -> int:
        """Model steps observed in the current track."""
        return self._t

    @property
    def last_prediction(self) -> Prediction | None:
        """What the latest update returned (None before the first update of a track)."""
        return self._last

    @property
    def partial(self) -> Word:
        return self._word_tracker.word

    @property
    def automaton_state(self) -> int | None:
        """The high level's own state for the partial (VOMP: its automaton state; else None)."""
        return self._word_tracker.state

    # ------------------------------------------------------------------ updates
    def update(self, xy, t: float | None = None) -> Prediction:
        """Observe the position ``xy`` (metres), at time ``t`` (seconds) if given.

        With timestamps and a ``dt``, the observation is interpolated onto the model's
        time grid; otherwise it is the next model step. Raises DataError for a
        non-finite position, a non-increasing timestamp, or timestamps given for
        some points of a track and not others.
        """
        point = self._check_point(xy)
        timed = t is not None
        if self._timed is not None and timed != self._timed:
            raise DataError(
                f"update {self.n_updates_ + 1} of this track: "
                + ("a timestamp after untimed updates" if timed else "no timestamp after "
                   "timed updates")
                + "; give t for every point of a track or for none (reset() between tracks)"
            )
        if timed:
            t = self._check_time(t)
            if self._t0 is None:
                self._t0 = t
        self._timed = timed  # only once the update is accepted
        self._check_scene(point)
        if timed and self.dt is not None:
            new = self._grid_points(point, t)
        else:
            new = [(point, t)]
        self._last_point, self._last_time = point, t
        self.n_updates_ += 1
        n_new = 0
        for p, tp in new:
            if self._t >= self.n_steps_:
                break
            self._advance(p)
            self._step_time = tp
            n_new += 1
        if n_new or self._last is None:
            self._last = self._predict()
        elif (self._last.outside_region, self._last.in_obstacle) != (
            self._outside, self._inside_obstacle
        ):
            self._last = dataclasses.replace(
                self._last, outside_region=self._outside, in_obstacle=self._inside_obstacle
            )
        return self._last

    def _check_point(self, xy) -> np.ndarray:
        try:
            point = np.asarray(xy, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            point = None
        if point is None or point.shape != (2,) or not np.isfinite(point).all():
            raise DataError(
                f"update {self.n_updates_ + 1} of this track: xy must be two finite numbers "
                f"(x, y) in metres, got {xy!r}"
            )
        if np.abs(point).max() > geometry.MAX_COORDINATE:
            # the bound of scene vertices: squared residuals of such points overflow, and
            # the mixture's weights would all be NaN
            raise DataError(
                f"update {self.n_updates_ + 1} of this track: point {point.tolist()} lies "
                f"{np.abs(point).max():.3g} m from the origin, beyond "
                f"{geometry.MAX_COORDINATE:g} m (coordinates are metres)"
            )
        return point

    def _check_time(self, t) -> float:
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise DataError(
                f"update {self.n_updates_ + 1} of this track: t must be a number of "
                f"seconds, got {t!r}"
            ) from None
        if not np.isfinite(t):
            raise DataError(f"update {self.n_updates_ + 1} of this track: t = {t} is not finite")
        if self._last_time is not None and not t > self._last_time:
            what = "repeats" if t == self._last_time else "is before"
            raise DataError(
                f"update {self.n_updates_ + 1} of this track: time {t!r} s {what} the "
                f"previous time {self._last_time!r} s; timestamps must strictly increase "
                "(call reset() before a new track)"
            )
        if self._t0 is not None and span_overflows(self._t0, t):
            # the CSV reader's check: grid steps over an infinite span are all NaN or one point
            raise DataError(
                f"update {self.n_updates_ + 1} of this track: time {t!r} s after the track's "
                f"first time {self._t0!r} s is {SPAN_OVERFLOW}"
            )
        return t

    def _check_scene(self, point: np.ndarray) -> None:
        scene = self.scene_
        if not self._outside and not geometry.contains(self.scene_.boundary, point[None])[0]:
            if scene.distance_to_boundary(point[None])[0] > self.region_tolerance:
                self._outside = True
                warnings.warn(
                    f"update {self.n_updates_ + 1} of this track: point {point.tolist()} is "
                    "outside the scene's region; predictions from here on extrapolate",
                    OffSceneWarning,
                    stacklevel=3,
                )
        if not self._inside_obstacle and self._in_obstacle(point):
            self._inside_obstacle = True
            warnings.warn(
                f"update {self.n_updates_ + 1} of this track: point {point.tolist()} is "
                "inside an obstacle; its crossings may not mean what they say",
                OffSceneWarning,
                stacklevel=3,
            )

    def _in_obstacle(self, point: np.ndarray) -> bool:
        x, y = float(point[0]), float(point[1])
        return any(
            x0 <= x <= x1 and y0 <= y <= y1
            and geometry.contains(self.scene_.obstacles[k].polygon, point[None])[0]
            for k, x0, y0, x1, y1 in self._obs_boxes
        )

    def _grid_points(self, point: np.ndarray, t: float) -> list[tuple[np.ndarray, float]]:
        """The grid steps t0 + k dt reached by this observation, linearly interpolated."""
        if self._last_point is None:  # the track's first point: step 1, at t0
            return [(point, t)]
        out = []
        prev, t_prev = self._last_point, self._last_time
        # the same tolerance as resample_fixed_rate, so both reach the same last step
        reach = t + 1e-9 * max(1.0, abs(t))
        k = self._t
        while k < self.n_steps_:
            g = self._t0 + self.dt * k
            if g > reach:
                break
            frac = min(1.0, max(0.0, (g - t_prev) / (t - t_prev)))
            out.append((prev + frac * (point - prev), g))
            k += 1
        return out

    def _advance(self, point: np.ndarray) -> None:
        for letter in self._signature.update(point):
            self._word_tracker.push(letter)
        self._expert_tracker.add(point)
        self._t += 1

    # ------------------------------------------------------------------ prediction
    def _prior_for(self, word: Word) -> np.ndarray:
        """P(h | p) over the candidates for a partial, computed once per partial."""
        row = self._priors.get(word)
        if row is None:
            if len(self._priors) >= _CACHE_WORDS:
                self._priors.clear()
            row = self.model.class_probs([word])[0]  # (C,)
            self._priors[word] = row
        return row

    def _predict(self) -> Prediction:
        word = self._word_tracker.word
        prior = self._prior_for(word)
        t = self._t
        mixture = self._expert_tracker.posterior(prior, self.candidates_, key=word)
        class_probs = self._candidate_probs(mixture)
        nxt = self._word_tracker.next_letter_proba() if self._alphabet else None
        return Prediction(
            step=t,
            time=self._step_time,
            partial=word,
            candidates=self.candidates_,
            prior_probs=prior.copy(),
            class_probs=class_probs,
            mixture=mixture,
            top_class=self.candidates_[int(np.argmax(class_probs))],
            next_letter_probs=nxt,
            alphabet=self._alphabet,
            outside_region=self._outside,
            in_obstacle=self._inside_obstacle,
            complete=t >= self.n_steps_,
        )

    def _candidate_probs(self, mixture: TrajectoryMixture) -> np.ndarray:
        """P(h | p, Y) over the candidates: the mixture's component weights summed per class."""
        if not mixture.classes:
            return self._normalised(np.zeros(len(self.candidates_)))
        cached = self._class_map
        if (cached is None or cached[0] != mixture.classes
                or not np.array_equal(cached[1], mixture.component_class)):
            # (K, C) 0/1: which candidate each component's class is (none: a zero row)
            to_cand = np.zeros((len(mixture.component_class), len(self.candidates_)))
            for k, c in enumerate(mixture.component_class):
                j = self._cand_index.get(reduce(mixture.classes[c])) if c >= 0 else None
                if j is not None:
                    to_cand[k, j] = 1.0
            cached = self._class_map = (list(mixture.classes),
                                        np.array(mixture.component_class), to_cand)
        return self._normalised(np.exp(mixture.log_weights[0]) @ cached[2])

    def _normalised(self, out: np.ndarray) -> np.ndarray:
        total = out.sum()
        if not total > 0:
            # no class-aware expert (or no modelled candidate): the high level's belief
            return self._prior_for(self._word_tracker.word).copy()
        return out / total
