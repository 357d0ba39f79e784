"""Resampling tracks and polylines to a fixed number of points.

:func:`resample_normalized` spaces ``n_steps`` points uniformly over a whole track (in
time, the paper's, or in sample index, the authors' code), :func:`resample_fixed_rate`
takes one every ``dt`` seconds with a validity mask, :func:`resample_tracks` stacks many
tracks into (N, T, 2) points and an (N, T) mask, and :func:`resample_by_arclength`
spaces points evenly along an untimed polyline.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from topotorch.data.trajectories import Track
from topotorch.errors import ConfigError, DataError

__all__ = [
    "resample_by_arclength",
    "resample_fixed_rate",
    "resample_normalized",
    "resample_tracks",
]

log = logging.getLogger(__name__)


def resample_by_arclength(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly spaced along the polyline (constant speed)."""
    points = np.asarray(points, dtype=np.float64)
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    if s[-1] == 0:
        return np.repeat(points[:1], n, axis=0)
    target = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(target, s, points[:, 0]), np.interp(target, s, points[:, 1])], 1)


def _check_track(track: Track) -> None:
    if len(track) < 2:
        raise DataError(f"track {track.id} ({track.source}): needs at least 2 points to resample")
    if np.any(np.diff(track.times) <= 0):
        raise DataError(f"track {track.id} ({track.source}): times must strictly increase")


def resample_normalized(track: Track, n_steps: int = 100, by: str = "time") -> np.ndarray:
    """(T, 2) points uniform over the whole track: in time (the paper) or in sample index
    (``by="index"``, the authors' code), linearly interpolated; ends kept exactly."""
    _check_track(track)
    if by == "time":
        t = track.times
    elif by == "index":
        t = np.arange(len(track), dtype=np.float64)
    else:
        raise ConfigError(f"by must be 'time' or 'index', got {by!r}")
    grid = np.linspace(t[0], t[-1], n_steps)
    return np.stack([np.interp(grid, t, track.points[:, k]) for k in (0, 1)], axis=-1)


def resample_fixed_rate(
    track: Track, n_steps: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """(T, 2) points every ``dt`` s from the first observation, and a (T,) validity mask.

    Times after the last observation are not observed: those points hold the last
    position and are marked False in the mask (for online prediction at a fixed rate).
    """
    _check_track(track)
    if not dt > 0:
        raise ConfigError(f"dt must be positive, got {dt}")
    grid = track.times[0] + dt * np.arange(n_steps)
    # a tolerance so a last observation at t0 + k*dt up to rounding counts as reached
    valid = grid <= track.times[-1] + 1e-9 * max(1.0, abs(track.times[-1]))
    pts = np.stack([np.interp(grid, track.times, track.points[:, k]) for k in (0, 1)], -1)
    return pts, valid


def resample_tracks(
    tracks: Sequence[Track], n_steps: int = 100, time_base: str = "normalized", dt: float = 0.8
) -> tuple[np.ndarray, np.ndarray]:
    """Resample many tracks: (N, T, 2) points and an (N, T) validity mask.

    ``time_base``: "normalized" (uniform in time over each track), "index" (uniform in
    sample index) or "fixed_rate" (every ``dt`` s; see :func:`resample_fixed_rate`).
    """
    if n_steps < 2:
        raise ConfigError(f"n_steps must be at least 2, got {n_steps}")
    short = sum(len(t) < n_steps for t in tracks)
    if short and time_base != "fixed_rate":
        log.info(
            "resample: %d of %d tracks have fewer than n_steps=%d points; upsampled by "
            "linear interpolation", short, len(tracks), n_steps,
        )
    X = np.empty((len(tracks), n_steps, 2))
    valid = np.ones((len(tracks), n_steps), dtype=bool)
    for i, t in enumerate(tracks):
        if time_base == "normalized":
            X[i] = resample_normalized(t, n_steps, by="time")
        elif time_base == "index":
            X[i] = resample_normalized(t, n_steps, by="index")
        elif time_base == "fixed_rate":
            X[i], valid[i] = resample_fixed_rate(t, n_steps, dt)
        else:
            raise ConfigError(
                f"time_base must be 'normalized', 'index' or 'fixed_rate', got {time_base!r}"
            )
    return X, valid
