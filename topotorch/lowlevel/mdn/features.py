"""The observed prefix as the conditional MDN sees it: the agent's own frame.

The frame of a prefix of t >= 2 points has its origin at the last observed point and,
with ``rotate``, its x axis along the heading (the last step's direction; where the
agent stands still, the direction of the whole window's displacement; where that is
zero too, the world's x axis). :func:`agent_frame` gives it, :func:`to_frame` and
:func:`to_world` map points both ways, one implementation for training windows and
queries alike.

:func:`prefix_features` (B, F) reads the last ``history`` points of each prefix
(repeating the first where the prefix is shorter): their positions relative to the
origin and their steps, in the frame; ``history`` points spread evenly over the whole
prefix, relative to the origin (its shape); the share of T observed; and, with
``absolute``, the origin, the heading and the first observed point in world coordinates
(for data whose training and test tracks share one scene).
"""

from __future__ import annotations

import numpy as np

__all__ = ["agent_frame", "n_features", "prefix_features", "to_frame", "to_world",
           "velocity_extrapolation"]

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


def n_features(history: int, absolute: bool) -> int:
    """The length of :func:`prefix_features`' rows."""
    return 6 * (int(history) - 1) + 1 + (6 if absolute else 0)


def prefix_features(Y: np.ndarray, t: int, n_steps: int, history: int, rotate: bool,
                    absolute: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(features (B, F), origins (B, 2), rotations (B, 2, 2)) of prefixes ``Y[:, :t]``."""
    Y = np.asarray(Y, dtype=np.float64)
    origin, rot = agent_frame(Y, t, rotate)
    recent = np.clip(np.arange(t - int(history), t), 0, t - 1)
    local = to_frame(Y[:, recent], origin, rot)  # (B, L, 2)
    steps = np.diff(local, axis=1)
    # the whole prefix's shape: L points evenly spread from its first point to its last
    spread = np.round(np.linspace(0, t - 1, int(history))).astype(int)
    shape = to_frame(Y[:, spread], origin, rot)
    parts = [local[:, :-1].reshape(len(Y), -1), steps.reshape(len(Y), -1),
             shape[:, :-1].reshape(len(Y), -1), np.full((len(Y), 1), t / float(n_steps))]
    if absolute:
        parts += [origin, rot[:, :, 0], Y[:, 0]]
    return np.concatenate(parts, axis=1), origin, rot


def velocity_extrapolation(Y: np.ndarray, t: int, rot: np.ndarray | None,
                           n_future: int) -> np.ndarray:
    """(B, n_future, 2) constant-velocity displacements from the last observed point, in
    each prefix's frame (``rot``; None: the world's axes): the last observed step
    repeated (zero from a single point). The network predicts the future around them, so
    that an untrained network already says that a walker keeps going."""
    Y = np.asarray(Y, dtype=np.float64)
    step = Y[:, t - 1] - Y[:, max(t - 2, 0)]
    local = step if rot is None else np.einsum("bji,bj->bi", rot, step)
    return local[:, None, :] * np.arange(1, int(n_future) + 1, dtype=np.float64)[None, :, None]
