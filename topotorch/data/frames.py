"""The agent-centric frame of a track, and its inverse.

The frame of a prefix of t >= 1 points has its origin at the last observed point and,
with ``rotate``, its x axis along the heading: the last step's direction; where the
agent stands still, the direction of the whole prefix's displacement; where that is
zero too (or t = 1), the world's x axis. :func:`agent_frame` gives it, :func:`to_frame`
and :func:`to_world` map points both ways: one implementation for training tracks and
queries alike, the conditional MDN's and :class:`~topotorch.lowlevel.agent_centric.AgentCentric`'s.
A frame is a rigid motion, so distances, and log-densities of points, are the same in
either frame.
"""

from __future__ import annotations

import numpy as np

__all__ = ["agent_frame", "to_frame", "to_world"]

_STILL = 1e-9  # metres: a step shorter than this gives no heading


def agent_frame(Y: np.ndarray, t: int, rotate: bool) -> tuple[np.ndarray, np.ndarray]:
    """(origins (B, 2), rotations (B, 2, 2)) of prefixes ``Y[:, :t]``; a rotation's
    columns are the frame's axes in world coordinates (identity without ``rotate``)."""
    Y = np.asarray(Y, dtype=np.float64)
    origin = Y[:, t - 1].copy()
    b = len(Y)
    if not rotate:
        return origin, np.broadcast_to(np.eye(2), (b, 2, 2)).copy()
    step = origin - Y[:, max(t - 2, 0)]
    whole = origin - Y[:, 0]
    step_len = np.linalg.norm(step, axis=-1)
    direction = np.where((step_len > _STILL)[:, None], step, whole)
    length = np.linalg.norm(direction, axis=-1)
    ok = length > _STILL
    cos = np.where(ok, direction[:, 0] / np.where(ok, length, 1.0), 1.0)
    sin = np.where(ok, direction[:, 1] / np.where(ok, length, 1.0), 0.0)
    rot = np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2)
    return origin, rot


def to_frame(points: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(B, n, 2) world points in each prefix's frame: R^T (x - origin)."""
    return np.einsum("bji,bnj->bni", rot, points - origin[:, None])


def to_world(points: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(B, ..., n, 2) frame points back in the world: origin + R x (the inverse of
    :func:`to_frame`); extra axes after B (components) broadcast."""
    b = points.shape[0]
    r = rot.reshape(b, *([1] * (points.ndim - 3)), 2, 2)
    o = origin.reshape(b, *([1] * (points.ndim - 2)), 2)
    return np.einsum("...ij,...nj->...ni", r, points) + o
