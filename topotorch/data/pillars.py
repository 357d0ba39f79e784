"""An ATC-like many-obstacle benchmark: seeded walkers crossing a hall with five pillars.

The scene is the paper's ATC region (``conf/scenes/atc.yaml``: -38 < x < 13,
-11 < y < 15 m, five small pillars, upward rays). Each synthetic pedestrian:

1. enters at a random point of one side of the region and leaves at a random point
   of another side, at least ``MIN_LENGTH`` m away (so every track crosses the hall);
2. passes each pillar whose reference point lies within ``NEAR`` m of its straight
   route on a side, left or right of the walking direction. The sides form a Markov
   chain in the order the pillars are met: the first is drawn 50/50, each later one
   keeps the previous side with probability ``persistence``. So the letters of a word
   carry information that the geometry of the prefix alone does not;
3. routes through one waypoint per pillar passed: the pillar's reference point moved
   perpendicular to the route, to the pillar's extent on that side plus a clearance
   (``clearance`` times a jitter in [0.8, 1.2]);
4. the polyline through the waypoints is smoothed and given a smooth lateral offset
   (low-pass filtered white noise of standard deviation ``lateral_noise`` m, tapered
   to zero at the entry and exit points) and a smooth speed (a per-track speed around
   1.3 m/s, varying slowly along the path).

A path that enters an obstacle or leaves the region gets its lateral noise redrawn
(at most ``NOISE_TRIES`` times, keeping its route and sides), then, if it still
collides, a whole new route (at most ``ROUTE_TRIES`` times); both counts are in
``info["redraws"]``. The paths are resampled to ``n_steps`` points uniform in time
over the whole track (the normalized time base), and their words computed with
:func:`topotorch.topology.signature.signatures`.
"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Mapping

import numpy as np
from scipy.ndimage import gaussian_filter1d

from topotorch.data._steps import class_table
from topotorch.data.atc import default_atc_scene_path
from topotorch.data.splits import SplitSpec, as_split
from topotorch.data.trajectories import DatasetSplits, TrajectorySet
from topotorch.errors import ConfigError, DataError
from topotorch.topology.scene import Scene
from topotorch.topology.signature import signatures

__all__ = ["make_pillars_dataset", "make_pillars_trajectories", "pillars_scene"]

log = logging.getLogger(__name__)

MIN_LENGTH = 10.0  # m: entry and exit at least this far apart (no corner-cutting stubs)
NEAR = 3.0  # m: a pillar whose reference point is this close to the route is passed on a side
DS = 0.1  # m: spacing of the dense path before resampling
INSET = 0.05  # m: entry and exit points lie this far inside the region's boundary
SMOOTH = 1.0  # m: Gaussian smoothing of the waypoint polyline (along the path)
NOISE_SCALE = 2.0  # m: correlation length of the lateral offset
NOISE_TAPER = 3.0  # m: the lateral offset ramps up from zero over the first/last metres
SPEED_MEAN, SPEED_SD, SPEED_MIN, SPEED_MAX = 1.3, 0.15, 0.7, 2.0  # m/s, per track
SPEED_VARIATION, SPEED_SCALE = 0.1, 5.0  # relative s.d. and length scale (m) of its variation
NOISE_TRIES = 10
ROUTE_TRIES = 50
TIME_BASES = ("normalized",)
# an independent random stream for the same user seed (the splits draw from their own)
_STREAM = 0x70696C6C  # "pill"


def pillars_scene() -> Scene:
    """The ATC region and its five pillars (``conf/scenes/atc.yaml``)."""
    return Scene.from_yaml(default_atc_scene_path())


# --- settings -------------------------------------------------------------------------


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _check_settings(n, seed, n_steps, persistence, clearance, lateral_noise, time_base) -> None:
    if not _is_int(n) or n < 10:
        raise ConfigError(f"n must be an integer >= 10, got {n!r}")
    if not _is_int(seed):
        raise ConfigError(f"seed must be an integer, got {seed!r}")
    if not _is_int(n_steps) or n_steps < 2:
        raise ConfigError(f"n_steps must be an integer >= 2, got {n_steps!r}")
    if not _is_real(persistence) or not 0 <= persistence <= 1:
        raise ConfigError(f"persistence must be a probability in [0, 1], got {persistence!r}")
    if not _is_real(clearance) or not 0 < clearance <= 4:
        raise ConfigError(f"clearance must be in (0, 4] m, got {clearance!r}")
    if not _is_real(lateral_noise) or not 0 <= lateral_noise <= 2:
        raise ConfigError(f"lateral_noise must be in [0, 2] m, got {lateral_noise!r}")
    if time_base not in TIME_BASES:
        raise ConfigError(
            f"time_base must be one of {TIME_BASES} (the pillars dataset has no timestamps "
            f"to keep), got {time_base!r}"
        )


# --- one walker -----------------------------------------------------------------------


def _smooth_noise(rng: np.random.Generator, m: int, scale: float) -> np.ndarray:
    """``m`` samples of a stationary smooth Gaussian process of unit s.d. (white noise
    low-pass filtered over ``scale`` m of path)."""
    sigma = scale / DS
    white = rng.standard_normal(m)
    smooth = gaussian_filter1d(white, sigma, mode="reflect")
    # the s.d. of unit white noise after a normalised Gaussian kernel of width sigma
    return smooth * math.sqrt(2.0 * math.sqrt(math.pi) * sigma)


def _boundary_point(rng: np.random.Generator, side: int, lo: np.ndarray, hi: np.ndarray):
    """A uniform point of region side 0 (west), 1 (east), 2 (south) or 3 (north), inset."""
    x = rng.uniform(lo[0] + 1.0, hi[0] - 1.0)
    y = rng.uniform(lo[1] + 1.0, hi[1] - 1.0)
    return np.array({0: (lo[0] + INSET, y), 1: (hi[0] - INSET, y),
                     2: (x, lo[1] + INSET), 3: (x, hi[1] - INSET)}[side])


def _route(rng, scene: Scene, persistence: float, clearance: float):
    """Entry, exit, the waypoints past the pillars near the straight route and their sides."""
    lo, hi = scene.boundary.min(0), scene.boundary.max(0)
    entry_side = int(rng.integers(4))
    exit_side = int((entry_side + rng.integers(1, 4)) % 4)
    a = _boundary_point(rng, entry_side, lo, hi)
    b = _boundary_point(rng, exit_side, lo, hi)
    while np.linalg.norm(b - a) < MIN_LENGTH:
        b = _boundary_point(rng, exit_side, lo, hi)
    d = b - a
    length = float(np.linalg.norm(d))
    u = d / length
    normal = np.array([-u[1], u[0]])  # to the walker's left
    refs = scene.reference_points
    along = (refs - a) @ u
    across = (refs - a) @ normal
    near = np.flatnonzero((np.abs(across) < NEAR) & (along > 0) & (along < length))
    near = near[np.argsort(along[near])]
    waypoints, sides = [], []
    side = 0
    for k, i in enumerate(near):
        if k == 0:
            side = 1 if rng.random() < 0.5 else -1
        elif rng.random() >= persistence:
            side = -side
        poly = scene.obstacles[i].polygon
        extent = float(np.max((poly - refs[i]) @ (side * normal)))
        offset = extent + clearance * rng.uniform(0.8, 1.2)
        waypoints.append(refs[i] + side * offset * normal)
        sides.append(side)
    return np.vstack([a, *waypoints, b]), sides


def _densify(polyline: np.ndarray) -> np.ndarray:
    step = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    m = max(int(np.ceil(s[-1] / DS)) + 1, 2)
    t = np.linspace(0.0, s[-1], m)
    return np.stack([np.interp(t, s, polyline[:, 0]), np.interp(t, s, polyline[:, 1])], 1)


def _smooth_path(dense: np.ndarray) -> np.ndarray:
    """Gaussian smoothing along the path, the end points kept where they were."""
    out = gaussian_filter1d(dense, SMOOTH / DS, axis=0, mode="nearest")
    ramp = np.linspace(0.0, 1.0, len(dense))[:, None]
    out += (1 - ramp) * (dense[0] - out[0]) + ramp * (dense[-1] - out[-1])
    return out


def _arclength(path: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def _with_noise(rng, base: np.ndarray, lateral_noise: float) -> np.ndarray:
    if lateral_noise == 0:
        return base
    s = _arclength(base)
    tangent = np.gradient(base, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
    taper = np.clip(np.minimum(s, s[-1] - s) / NOISE_TAPER, 0.0, 1.0)
    offset = lateral_noise * taper * _smooth_noise(rng, len(base), NOISE_SCALE)
    return base + offset[:, None] * normal


def _resample_in_time(rng, path: np.ndarray, n_steps: int) -> tuple[np.ndarray, float]:
    """``n_steps`` points uniform in time under a smooth speed profile; and the duration."""
    s = _arclength(path)
    v0 = float(np.clip(rng.normal(SPEED_MEAN, SPEED_SD), SPEED_MIN, SPEED_MAX))
    speed = v0 * (1.0 + SPEED_VARIATION * _smooth_noise(rng, len(path), SPEED_SCALE))
    speed = np.maximum(speed, 0.3)
    # time to walk each segment at the mean speed of its two ends
    t = np.concatenate([[0.0], np.cumsum(np.diff(s) / (0.5 * (speed[1:] + speed[:-1])))])
    target = np.linspace(0.0, t[-1], n_steps)
    out = np.stack([np.interp(target, t, path[:, 0]), np.interp(target, t, path[:, 1])], 1)
    return out, float(t[-1])


def _free(scene: Scene, points: np.ndarray) -> bool:
    """Inside the region (end points on its inset edge included) and in no obstacle."""
    inner = points[1:-1]
    return bool(scene.in_region(inner).all() and not scene.in_obstacle(points).any())


def _walker(rng, scene, n_steps, persistence, clearance, lateral_noise, counts):
    for _ in range(ROUTE_TRIES):
        polyline, sides = _route(rng, scene, persistence, clearance)
        base = _smooth_path(_densify(polyline))
        for _ in range(NOISE_TRIES):
            path = _with_noise(rng, base, lateral_noise)
            traj, duration = _resample_in_time(rng, path, n_steps)
            if _free(scene, path) and _free(scene, traj):
                return traj, duration, sides
            counts["noise"] += 1
        counts["route"] += 1
    raise DataError(
        f"pillars: no collision-free path in {ROUTE_TRIES} routes of {NOISE_TRIES} noise "
        f"draws each (lower lateral_noise={lateral_noise} or raise clearance={clearance})"
    )


# --- the dataset ----------------------------------------------------------------------


def _pillar_paths(n, seed, n_steps, persistence, clearance, lateral_noise, time_base):
    _check_settings(n, seed, n_steps, persistence, clearance, lateral_noise, time_base)
    scene = pillars_scene()
    rng = np.random.default_rng([_STREAM, seed])
    counts = {"noise": 0, "route": 0}
    trajs = np.empty((n, n_steps, 2))
    durations = np.empty(n)
    kept = changed = passes = 0
    for i in range(n):
        trajs[i], durations[i], sides = _walker(
            rng, scene, n_steps, persistence, clearance, lateral_noise, counts
        )
        passes += len(sides)
        same = sum(a == b for a, b in zip(sides[:-1], sides[1:], strict=True))
        kept += same
        changed += max(len(sides) - 1, 0) - same
    if counts["noise"] or counts["route"]:
        log.info("pillars: redrew the lateral noise %d times and %d whole routes "
                 "(paths that entered an obstacle)", counts["noise"], counts["route"])
    words = signatures(trajs, scene, on_collision="raise")
    ids = [f"pillars-{seed}-{i}" for i in range(n)]
    data = TrajectorySet(trajs, words, scene, ids=ids, durations=durations)
    stats = {"redraws": counts, "pillar_passes": passes,
             "side_kept": kept, "side_changed": changed}
    return data, stats


def make_pillars_trajectories(
    n: int,
    seed: int = 0,
    n_steps: int = 100,
    persistence: float = 0.8,
    clearance: float = 1.2,
    lateral_noise: float = 0.3,
) -> TrajectorySet:
    """``n`` seeded walker tracks of ``n_steps`` points across the ATC hall, with words."""
    return _pillar_paths(n, seed, n_steps, persistence, clearance, lateral_noise,
                         "normalized")[0]


def make_pillars_dataset(
    n: int = 1000,
    seed: int = 0,
    n_steps: int = 100,
    persistence: float = 0.8,
    clearance: float = 1.2,
    lateral_noise: float = 0.3,
    time_base: str = "normalized",
    data_seed: int | None = None,
    split: SplitSpec | str | Mapping = SplitSpec(),
) -> DatasetSplits:
    """A seeded train/validation/test split of :func:`make_pillars_trajectories`.

    ``persistence`` is the probability that a walker passes a pillar on the same side
    (left/right of its walking direction) as the previous one; ``clearance`` (m) is the
    gap it keeps from a pillar it passes (jittered by a factor in [0.8, 1.2]);
    ``lateral_noise`` (m) the s.d. of its smooth sideways wander. Only
    ``time_base="normalized"`` exists (``n_steps`` points uniform in time over each
    track). ``split`` (a :class:`~topotorch.data.splits.SplitSpec`) splits the walkers as
    every dataset is split (by default ``test_fraction`` = 0.2 of them test and the rest
    train, less the validation set carved out of it). ``data_seed`` (default ``seed``)
    seeds the walkers alone and the split's ``test_seed`` the test draw alone, so that
    runs of a learning curve share one hall and one test set while ``seed`` draws their
    training tracks and fits.
    ``info`` holds the class tables, the settings, the seed, the redraw counts and how
    often consecutive sides were kept or changed.
    """
    spec = as_split(split, SplitSpec())
    if (spec.method == "random" and spec.n_test is None and _is_int(n) and n >= 10
            and not 1 <= round(spec.test_fraction * n) <= n - 2):
        raise ConfigError(
            f"dataset.split.test_fraction={spec.test_fraction} of n={n} tracks leaves no test "
            "track or too few to train on"
        )
    if data_seed is not None and not _is_int(data_seed):
        raise ConfigError(f"data_seed must be an integer or None, got {data_seed!r}")
    walker_seed = seed if data_seed is None else int(data_seed)
    data, stats = _pillar_paths(n, walker_seed, n_steps, persistence, clearance,
                                lateral_noise, time_base)
    info: dict = {"dataset": "pillars", "n": n, "seed": seed, "data_seed": walker_seed,
                  "n_steps": n_steps,
                  "time_base": time_base, "persistence": persistence, "clearance": clearance,
                  "lateral_noise": lateral_noise, "test_fraction": spec.test_fraction,
                  **stats, "classes": class_table(data.words)}
    return spec.apply(data, seed, info)
