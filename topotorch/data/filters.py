"""Track filters: the paper's preprocessing as composable, logged steps over raw tracks.

Each step is a :class:`TrackStep`, a callable over ``list[Track]`` that returns the
tracks it keeps (possibly shortened) and logs ``"<step>: removed X of Y (<reason>)"``;
:class:`FilterChain` runs steps in order and records their counts,
:func:`apply_filters` adds those counts to a build's ``info``, and
:func:`filter_settings` and :func:`default_steps` turn a preset into steps. Nothing is
dropped without a count. Resampling lives in :mod:`topotorch.data.resampling`,
datasets built from tracks in :mod:`topotorch.data.from_tracks`, the splits in
:mod:`topotorch.data.splits`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from topotorch.data._steps import record
from topotorch.data.trajectories import Track
from topotorch.errors import ConfigError
from topotorch.topology.scene import Scene

__all__ = [
    "FILTER_PRESETS",
    "PAPER_FILTERS",
    "filter_settings",
    "AvoidObstacles",
    "BoundaryToBoundary",
    "CropToRegion",
    "FilterChain",
    "MaxGap",
    "MinDisplacement",
    "MinPathLength",
    "MinPoints",
    "MonotoneProgress",
    "TrackStep",
    "apply_filters",
    "default_steps",
]

log = logging.getLogger(__name__)


def _concat(tracks: Sequence[Track]) -> tuple[np.ndarray, np.ndarray]:
    """All points stacked (P, 2) and offsets (N+1,) so track i is points[o[i]:o[i+1]]."""
    lengths = np.array([len(t) for t in tracks], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    if not tracks:
        return np.zeros((0, 2)), offsets
    return np.concatenate([t.points for t in tracks]), offsets


# --- track-level steps --------------------------------------------------------------


class TrackStep:
    """Base of the steps over raw tracks: subclasses implement :meth:`apply`.

    ``apply`` returns one entry per input track: the (possibly shortened) track to keep,
    or None to drop it. Calling the step logs the count and stores it in ``last_``.
    """

    name = "step"
    reason = ""

    def apply(self, tracks: list[Track]) -> list[Track | None]:  # pragma: no cover
        raise NotImplementedError

    def __call__(self, tracks: Sequence[Track]) -> list[Track]:
        tracks = list(tracks)
        out = self.apply(tracks) if tracks else []
        kept = [t for t in out if t is not None]
        self.last_ = record(self.name, len(tracks) - len(kept), len(tracks), self.reason)
        return kept

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.endswith("_"))
        return f"{type(self).__name__}({params})"


class MinPoints(TrackStep):
    """Drop tracks with fewer than ``n`` points (a path needs two)."""

    name = "min_points"

    def __init__(self, n: int = 2):
        self.n = n

    @property
    def reason(self) -> str:
        return f"fewer than {self.n} points"

    def apply(self, tracks):
        return [t if len(t) >= self.n else None for t in tracks]


class CropToRegion(TrackStep):
    """Restrict tracks to the scene's region.

    ``mode="longest_run"`` keeps each track's longest run of consecutive points inside
    the region (tracks with fewer than ``min_points`` inside are dropped);
    ``mode="drop"`` drops every track with a point outside.
    """

    name = "crop"

    def __init__(self, scene: Scene, mode: str = "longest_run", min_points: int = 2):
        if mode not in ("longest_run", "drop"):
            raise ConfigError(f"crop mode must be 'longest_run' or 'drop', got {mode!r}")
        self.scene = scene
        self.mode = mode
        self.min_points = min_points

    @property
    def reason(self) -> str:
        if self.mode == "drop":
            return "a point outside the region"
        return f"fewer than {self.min_points} consecutive points inside the region"

    def __repr__(self) -> str:
        return f"CropToRegion(mode={self.mode!r}, min_points={self.min_points})"

    def apply(self, tracks):
        points, offsets = _concat(tracks)
        inside = self.scene.in_region(points)
        out: list[Track | None] = []
        self.n_shortened_ = 0
        for i, t in enumerate(tracks):
            m = inside[offsets[i] : offsets[i + 1]]
            if m.all():
                out.append(t)
                continue
            if self.mode == "drop" or not m.any():
                out.append(None)
                continue
            # runs of True: start/end indices from the edges of the padded mask
            edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
            starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
            j = int(np.argmax(ends - starts))
            a, b = int(starts[j]), int(ends[j])
            if b - a < self.min_points:
                out.append(None)
                continue
            out.append(Track(t.id, t.times[a:b], t.points[a:b], t.source))
            self.n_shortened_ += 1
        log.info("crop: shortened %d tracks to their longest run inside", self.n_shortened_)
        return out


class MaxGap(TrackStep):
    """Drop tracks with a gap between consecutive observations longer than ``seconds``."""

    name = "max_gap"

    def __init__(self, seconds: float):
        self.seconds = seconds

    @property
    def reason(self) -> str:
        return f"an observation gap over {self.seconds:g} s"

    def apply(self, tracks):
        return [
            t if len(t) < 2 or np.max(np.diff(t.times)) <= self.seconds else None for t in tracks
        ]


class BoundaryToBoundary(TrackStep):
    """Keep tracks that start and end within ``eps`` of the region boundary."""

    name = "boundary_to_boundary"

    def __init__(self, scene: Scene, eps: float):
        self.scene = scene
        self.eps = eps

    @property
    def reason(self) -> str:
        return f"start or end farther than {self.eps:g} from the region boundary"

    def __repr__(self) -> str:
        return f"BoundaryToBoundary(eps={self.eps!r})"

    def apply(self, tracks):
        ends = np.array([[t.points[0], t.points[-1]] for t in tracks])
        d = self.scene.distance_to_boundary(ends.reshape(-1, 2)).reshape(-1, 2)
        ok = (d <= self.eps).all(axis=1)
        return [t if k else None for t, k in zip(tracks, ok, strict=True)]


class MinDisplacement(TrackStep):
    """Keep tracks whose start-to-end distance is over ``distance``."""

    name = "min_displacement"

    def __init__(self, distance: float):
        self.distance = distance

    @property
    def reason(self) -> str:
        return f"start-to-end distance <= {self.distance:g}"

    def apply(self, tracks):
        return [
            t if np.hypot(*(t.points[-1] - t.points[0])) > self.distance else None for t in tracks
        ]


class MinPathLength(TrackStep):
    """Keep tracks whose path length is over ``length``."""

    name = "min_path_length"

    def __init__(self, length: float):
        self.length = length

    @property
    def reason(self) -> str:
        return f"path length <= {self.length:g}"

    def apply(self, tracks):
        return [
            t if np.hypot(*np.diff(t.points, axis=0).T).sum() > self.length else None
            for t in tracks
        ]


class MonotoneProgress(TrackStep):
    """Keep tracks with no step against the start-to-end direction (the authors' filter).

    A step counts as against it when its projection on the unit start-to-end direction
    is below ``-tolerance`` (metres); ``tolerance`` absorbs annotation jitter.
    """

    name = "monotone"

    def __init__(self, tolerance: float = 0.0):
        self.tolerance = tolerance

    @property
    def reason(self) -> str:
        return f"a step backwards by more than {self.tolerance:g} along start-to-end"

    def apply(self, tracks):
        out = []
        for t in tracks:
            d = t.points[-1] - t.points[0]
            n = np.hypot(*d)
            if n == 0:
                out.append(None)
                continue
            proj = np.diff(t.points, axis=0) @ (d / n)
            out.append(t if proj.size == 0 or proj.min() >= -self.tolerance else None)
        return out


class AvoidObstacles(TrackStep):
    """Drop tracks with an observed point inside an obstacle (annotation through it)."""

    name = "avoid_obstacles"
    reason = "a point inside an obstacle"

    def __init__(self, scene: Scene):
        self.scene = scene

    def __repr__(self) -> str:
        return "AvoidObstacles()"

    def apply(self, tracks):
        points, offsets = _concat(tracks)
        hit = self.scene.in_obstacle(points).astype(np.int64)
        cum = np.concatenate([[0], np.cumsum(hit)])
        n_hit = cum[offsets[1:]] - cum[offsets[:-1]]
        return [t if k == 0 else None for t, k in zip(tracks, n_hit, strict=True)]


class FilterChain:
    """Steps run in order; ``records_`` holds one ``{step, removed, kept, reason}`` each."""

    def __init__(self, steps: Sequence[TrackStep]):
        self.steps = list(steps)

    def __call__(self, tracks: Sequence[Track]) -> list[Track]:
        self.records_ = []
        for step in self.steps:
            tracks = step(tracks)
            self.records_.append(dict(step.last_))
        return list(tracks)


def apply_filters(
    tracks: Sequence[Track], steps: Sequence[TrackStep], info: dict | None = None
) -> list[Track]:
    """Run ``steps``; append their counts to ``info["steps"]`` when ``info`` is given."""
    pipe = FilterChain(steps)
    kept = pipe(tracks)
    if info is not None:
        info.setdefault("steps", []).extend(pipe.records_)
    return kept


FILTER_PRESETS = ("scene", "paper", "none")
# the scene preset's minimum lengths, as shares of the region's bounding-box diagonal
SCENE_MIN_DISPLACEMENT = 0.1
SCENE_MIN_PATH_LENGTH = 0.2
# the paper's ATC filters (both ends within 2 m of the region boundary, start-to-end
# displacement and path length over 10 m, no step against the start-to-end direction)
PAPER_FILTERS = {"boundary_eps": 2.0, "min_displacement": 10.0, "min_path_length": 10.0,
                 "monotone": True}


def filter_settings(
    scene: Scene,
    filters: str = "scene",
    *,
    boundary_eps: float | str | None = "auto",
    min_displacement: float | str | None = "auto",
    min_path_length: float | str | None = "auto",
    monotone: bool | float | str = "auto",
) -> dict:
    """The filter thresholds of a preset, with any given value (not ``"auto"``) kept.

    ``filters``: ``"scene"`` (the default for recordings: no assumption about where
    tracks start and end, so no boundary-to-boundary filter; minimum displacement and
    path length of 10% and 20% of the region's diagonal, which drops people standing
    or loitering at any scale), ``"paper"`` (the paper's ATC filters,
    :data:`PAPER_FILTERS`) or ``"none"`` (only crop and the two-point minimum).
    Returns ``{boundary_eps, min_displacement, min_path_length, monotone}`` (None or
    False: the step is off) and logs what the preset chose.
    """
    if filters not in FILTER_PRESETS:
        raise ConfigError(f"dataset.filters must be one of {FILTER_PRESETS}, got {filters!r}")
    lo, hi = scene.boundary.min(axis=0), scene.boundary.max(axis=0)
    diagonal = float(np.hypot(*(hi - lo)))
    preset = {
        "scene": {"boundary_eps": None,
                  "min_displacement": round(SCENE_MIN_DISPLACEMENT * diagonal, 3),
                  "min_path_length": round(SCENE_MIN_PATH_LENGTH * diagonal, 3),
                  "monotone": False},
        "paper": dict(PAPER_FILTERS),
        "none": {"boundary_eps": None, "min_displacement": None, "min_path_length": None,
                 "monotone": False},
    }[filters]
    given = {"boundary_eps": boundary_eps, "min_displacement": min_displacement,
             "min_path_length": min_path_length, "monotone": monotone}
    out = {k: preset[k] if v == "auto" else v for k, v in given.items()}
    for key in ("boundary_eps", "min_displacement", "min_path_length"):
        v = out[key]
        if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                  and v >= 0):
            raise ConfigError(f"dataset.{key} must be a distance in metres >= 0, null or "
                              f"'auto', got {v!r}")
    log.info("filters=%s (region diagonal %.3g m): %s", filters, diagonal,
             ", ".join(f"{k}={out[k]}" + ("" if given[k] == "auto" else " (given)")
                       for k in out))
    return out


def default_steps(
    scene: Scene,
    *,
    crop: str | None = "longest_run",
    max_gap: float | None = None,
    boundary_eps: float | None = 2.0,
    min_displacement: float | None = 10.0,
    min_path_length: float | None = 10.0,
    monotone: bool | float = False,
    avoid_obstacles: bool = False,
) -> list[TrackStep]:
    """The paper's filters in order; a None/False argument leaves its step out.

    ``monotone`` may be a tolerance in metres (True means 0).
    """
    steps: list[TrackStep] = [MinPoints(2)]
    if crop:
        steps.append(CropToRegion(scene, mode=crop))
    if max_gap is not None:
        steps.append(MaxGap(max_gap))
    if boundary_eps is not None:
        steps.append(BoundaryToBoundary(scene, boundary_eps))
    if min_displacement is not None:
        steps.append(MinDisplacement(min_displacement))
    if min_path_length is not None:
        steps.append(MinPathLength(min_path_length))
    if monotone is not False and monotone is not None:
        steps.append(MonotoneProgress(0.0 if monotone is True else float(monotone)))
    if avoid_obstacles:
        steps.append(AvoidObstacles(scene))
    return steps
