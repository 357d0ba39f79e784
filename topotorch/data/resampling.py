"""Resampling polylines to a fixed number of points."""

from __future__ import annotations

import numpy as np


def resample_by_arclength(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly spaced along the polyline (constant speed)."""
    points = np.asarray(points, dtype=np.float64)
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    if s[-1] == 0:
        return np.repeat(points[:1], n, axis=0)
    target = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(target, s, points[:, 0]), np.interp(target, s, points[:, 1])], 1)
