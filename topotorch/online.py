"""Online prediction: class probabilities and the predicted future after every observation.

:class:`OnlinePredictor` wraps a fitted
:class:`~topotorch.predictor.TopologyInformedPredictor` and takes one position at a
time. After each it reports the reduced partial signature p, P(h | p, Y) over the
candidate words, the mixture over the whole trajectory given the points so far (the
same one ``model.posterior(Y, t)`` gives for the same prefix) and the most likely
class. Nothing is recomputed from scratch:

- the partial signature grows by the crossings of the newest segment only, found by
  :class:`~topotorch.topology._signature.SignatureTracker` with the batch kernel of
  :mod:`topotorch.topology._signature` (half-open test, per-obstacle ray directions,
  crossings of one segment ordered along it); a stack of letters reduces it;
- a VOMP high level follows the reduced partial through its suffix automaton, one
  table lookup per letter, with a stack of states so that a cancelling crossing pops
  back to the state before; P(h | p) rows are computed once per distinct partial;
- a ClassGMM or NaiveGMM low level extends the whitened residual z = L^{-1}(y - M) by
  one 2-vector per observation with the Cholesky factors computed at fit time
  (forward substitution against one block row of L: O(K T)), and keeps the running
  sum that gives the conditional means (O(K T) per observation); the per-step
  covariance blocks of every horizon are precomputed. Other experts (the MDN) are
  asked ``posterior`` on the whole prefix at every step.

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
import math
import warnings
from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as MplPath

from topotorch.errors import ConfigError, DataError
from topotorch.lowlevel.mixture import TrajectoryMixture
from topotorch.topology import geometry
from topotorch.topology._signature import SignatureTracker
from topotorch.topology.words import Word, push_reduced, reduce

__all__ = ["OffSceneWarning", "OnlinePredictor", "Prediction"]

_LOG_2PI = math.log(2.0 * math.pi)
_CACHE_WORDS = 4096  # distinct partials whose rows are kept between tracks


class OffSceneWarning(UserWarning):
    """A streamed track left the region or entered an obstacle."""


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


class _WordTracker:
    """The reduced partial as a stack of letters, with the automaton state after each."""

    def __init__(self, highlevel):
        self.highlevel = highlevel
        self.automaton = hasattr(highlevel, "advance") and hasattr(highlevel, "initial_state")
        self.reset()

    def reset(self) -> None:
        self.letters: list[int] = []
        self.states: list[int] = [self.highlevel.initial_state()] if self.automaton else []
        self.word: Word = ()

    def push(self, letter: int) -> None:
        cancelled = push_reduced(self.letters, letter)
        if self.automaton:
            if cancelled:
                self.states.pop()
            else:
                self.states.append(self.highlevel.advance(self.states[-1], letter))
        self.word = tuple(self.letters)

    @property
    def state(self) -> int | None:
        return self.states[-1] if self.automaton else None


class _GaussianStream:
    """Incremental conditioning of a ClassGMM/NaiveGMM on a growing prefix.

    Arrays are stored entry-major, (2T, K), so that the observed block is a leading,
    contiguous slice. ``pt[s, a]`` (2T, K) holds row 2s+a of L^{-1} up to the
    diagonal (the whitening of the new entry) and column 2s+a of L below it (its
    contribution to the conditional means of later steps): one table serves both.
    """

    def __init__(self, expert):
        tab = expert.conditioning_tables()
        k, t = tab["means"].shape[0], tab["means"].shape[1] // 2
        self.k, self.dim, self.n_steps = k, 2 * t, t
        self.m = np.ascontiguousarray(tab["means"].T)  # (2T, K)
        self.pt = np.ascontiguousarray(np.moveaxis(tab["pt"], 0, -1))  # (T, 2, 2T, K)
        self.diag = np.ascontiguousarray(np.diagonal(tab["chol"], axis1=1, axis2=2).T)
        self.logdet_cum, self.cov_table = tab["logdet_cum"], tab["cov_table"]
        self.noise = tab["obs_noise"]
        self.r = np.zeros((self.dim, k))
        self.z = np.zeros((self.dim, k))
        # r - diag(L) z on observed entries: the part of the running sum that is not
        # the observed-step posterior correction
        self.offset = np.zeros((self.dim, k))
        self.running = np.zeros((self.dim, k))
        self.y = np.zeros(self.dim)
        self._tmp = np.empty((self.dim, k))  # scratch: no large allocation per update
        self.reset()

    def reset(self) -> None:
        self.t = 0
        self.running[:] = 0.0
        self.zz = np.zeros(self.k)

    def add(self, point: np.ndarray) -> None:
        """Observe the next step: one 2-vector block of z = L^{-1}(y - M), O(K T)."""
        s, o = self.t, 2 * self.t
        pt = self.pt[s]
        r = self.r[o : o + 2]
        np.subtract(point[:, None], self.m[o : o + 2], out=r)
        z0 = np.einsum("ik,ik->k", pt[0, : o + 1], self.r[: o + 1])
        z1 = np.einsum("ik,ik->k", pt[1, : o + 2], self.r[: o + 2])
        zb = self.z[o : o + 2]
        zb[0], zb[1] = z0, z1
        np.subtract(r, self.diag[o : o + 2] * zb, out=self.offset[o : o + 2])
        self.zz = self.zz + (z0 * z0 + z1 * z1)
        tmp = self._tmp
        np.multiply(pt[0], z0, out=tmp)
        self.running += tmp
        np.multiply(pt[1], z1, out=tmp)
        self.running += tmp
        self.y[o : o + 2] = point
        self.t += 1

    def log_likelihood(self) -> np.ndarray:
        """(K,) log N(Y_o | M_o, Sigma_oo + sigma^2 I) of the prefix under each component."""
        t = self.t
        return -0.5 * self.zz - self.logdet_cum[:, t] - t * _LOG_2PI

    def means(self) -> np.ndarray:
        """(K, T, 2) conditional means; observed steps: the noise-free posterior."""
        o = 2 * self.t
        work = self._tmp
        np.add(self.running[o:], self.m[o:], out=work[o:])
        if o:
            obs = work[:o]
            np.subtract(self.running[:o], self.offset[:o], out=obs)
            obs *= -self.noise
            obs += self.y[:o, None]
        out = np.empty((self.k, self.dim))
        np.copyto(out, work.T)
        return out.reshape(self.k, self.n_steps, 2)

    def covs(self) -> np.ndarray:
        return self.cov_table[:, self.t]


def _model_time_base(model) -> tuple[str | None, float | None]:
    """The time base and dt a model was trained with, where its file records them."""
    cfg = (getattr(model, "meta", None) or {}).get("config") or {}
    ds = cfg.get("dataset") or {}
    base = ds.get("time_base")
    dt = ds.get("dt") if base == "fixed_rate" else None
    return base, (None if dt is None else float(dt))


class OnlinePredictor:
    """Streaming predictions from a fitted TopologyInformedPredictor, one point at a time.

    Args:
        model: a fitted :class:`~topotorch.predictor.TopologyInformedPredictor`.
        dt: seconds between model steps, for ``update(xy, t)``; default: the ``dt`` of
            a model trained with ``time_base: fixed_rate`` (recorded in its file).
        region_tolerance: metres a point may lie outside the region before the track
            is flagged (points on the boundary count as inside).
    """

    def __init__(self, model, dt: float | None = None, region_tolerance: float = 1e-6):
        if not hasattr(model, "scene_") or not hasattr(model, "n_steps_"):
            raise ConfigError("OnlinePredictor needs a fitted TopologyInformedPredictor")
        self.model = model
        self.time_base_, model_dt = _model_time_base(model)
        self.dt = model_dt if dt is None else dt
        if self.dt is not None:
            try:
                self.dt = float(self.dt)
            except (TypeError, ValueError):
                self.dt = float("nan")
            if not (np.isfinite(self.dt) and self.dt > 0):
                raise ConfigError(f"dt must be a positive number of seconds, got {dt!r}")
        self.region_tolerance = float(region_tolerance)
        self.scene_ = model.scene_
        self.n_steps_ = int(model.n_steps_)
        self.candidates_ = list(model.candidates_)
        high, low = model.highlevel, model.lowlevel
        self._signature = SignatureTracker(self.scene_)
        # bounding boxes as plain floats: a handful of comparisons beat numpy calls here
        self._obs_boxes = [
            (k, *map(float, o.polygon.min(0)), *map(float, o.polygon.max(0)))
            for k, o in enumerate(self.scene_.obstacles)
        ]
        self._region = MplPath(self.scene_.boundary)  # built once, asked at every update
        self._words = _WordTracker(high)
        self._stream = _GaussianStream(low) if hasattr(low, "conditioning_tables") else None
        self._alphabet = tuple(getattr(high, "alphabet_", ()))
        self._cand_index = {w: j for j, w in enumerate(self.candidates_)}
        self._class_map: tuple[list[Word], np.ndarray] = ([], np.zeros(0, dtype=int))
        self._comp_to_cand = None
        if self._stream is not None:
            # (K, C) 0/1: which candidate each component's class is
            self._comp_to_cand = np.zeros((len(low.component_class_), len(self.candidates_)))
            classes = list(getattr(low, "classes_", []))
            for k, c in enumerate(low.component_class_):
                j = self._cand_index.get(reduce(classes[c])) if c >= 0 else None
                if j is not None:
                    self._comp_to_cand[k, j] = 1.0
        self._rows: dict[Word, tuple] = {}
        self._Y = np.zeros((self.n_steps_, 2))
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the current track; the next update starts a new one."""
        self._t = 0
        self._t0: float | None = None
        self._last_time: float | None = None
        self._last_point: np.ndarray | None = None
        self._timed: bool | None = None
        self._step_time: float | None = None
        self._signature.reset()
        self._outside = self._inside_obstacle = False
        self._last: Prediction | None = None
        self._words.reset()
        if self._stream is not None:
            self._stream.reset()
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
        return self._words.word

    @property
    def automaton_state(self) -> int | None:
        """The VOMP automaton state of the current partial (None for other high levels)."""
        return self._words.state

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
        return t

    def _check_scene(self, point: np.ndarray) -> None:
        scene = self.scene_
        if not self._outside and not self._region.contains_point(point):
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
        if self._t0 is None:
            self._t0 = t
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
            self._words.push(letter)
        self._Y[self._t] = point
        if self._stream is not None:
            self._stream.add(point)
        self._t += 1

    # ------------------------------------------------------------------ prediction
    def _rows_for(self, word: Word) -> tuple:
        """P(h | p) and the low level's component log prior for a partial, cached."""
        row = self._rows.get(word)
        if row is None:
            if len(self._rows) >= _CACHE_WORDS:
                self._rows.clear()
            prior = self.model.class_probs([word])  # (1, C)
            comp = None
            if self._stream is not None:
                comp = self.model.lowlevel.component_log_prior(prior, self.candidates_)[0]
            nxt = None
            if not self._words.automaton and hasattr(self.model.highlevel, "next_letter_proba"):
                nxt = self.model.highlevel.next_letter_proba([word])[0]
            row = (prior[0], comp, nxt)
            self._rows[word] = row
        return row

    def _predict(self) -> Prediction:
        word = self._words.word
        prior, comp_prior, nxt = self._rows_for(word)
        t = self._t
        if self._stream is not None:
            low = self.model.lowlevel
            # the expert's own rule (its class_weighting), as in the batch posterior
            log_w = low.combine_log_weights(comp_prior, self._stream.log_likelihood())
            mixture = TrajectoryMixture(
                log_weights=log_w[None],
                means=self._stream.means()[None],
                covs=self._stream.covs()[None].copy(),
                component_class=low.component_class_.copy(),
                classes=list(low.classes_),
            )
        else:
            mixture = self.model.lowlevel.posterior(
                self._Y[None, :t], t, prior[None], candidates=self.candidates_
            )
        if self._comp_to_cand is not None:
            class_probs = self._normalised(np.exp(mixture.log_weights[0]) @ self._comp_to_cand)
        else:
            class_probs = self._candidate_probs(mixture)
        if self._words.automaton:
            nxt = self.model.highlevel.state_next_letter_proba(self._words.state)
        return Prediction(
            step=t,
            time=self._step_time,
            partial=word,
            candidates=self.candidates_,
            prior_probs=prior.copy(),
            class_probs=class_probs,
            mixture=mixture,
            top_class=self.candidates_[int(np.argmax(class_probs))],
            next_letter_probs=None if nxt is None else np.array(nxt),
            alphabet=self._alphabet,
            outside_region=self._outside,
            in_obstacle=self._inside_obstacle,
            complete=t >= self.n_steps_,
        )

    def _candidate_probs(self, mixture: TrajectoryMixture) -> np.ndarray:
        """P(h | p, Y) over the candidates from the mixture's per-class weights."""
        out = np.zeros(len(self.candidates_))
        if mixture.classes:
            if self._class_map[0] != mixture.classes:
                # each modelled class -> its column among the candidates (-1: none)
                cols = [self._cand_index.get(reduce(w), -1) for w in mixture.classes]
                self._class_map = (list(mixture.classes), np.array(cols, dtype=int))
            cols = self._class_map[1]
            probs = np.exp(mixture.class_log_probs()[0])
            keep = cols >= 0
            np.add.at(out, cols[keep], probs[keep])
        return self._normalised(out)

    def _normalised(self, out: np.ndarray) -> np.ndarray:
        total = out.sum()
        if not total > 0:
            # no class-aware expert (or no modelled candidate): the high level's belief
            return self._rows_for(self._words.word)[0].copy()
        return out / total
