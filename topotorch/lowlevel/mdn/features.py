"""The observed prefix as the conditional MDN sees it: the agent's own frame.

The frame is :mod:`topotorch.data.frames`' agent-centric one (:func:`agent_frame`,
:func:`to_frame`, :func:`to_world`): the origin at the last observed point and, with
``rotate``, the x axis along the heading.

:func:`prefix_features` (B, F) reads the last ``history`` points of each prefix
(repeating the first where the prefix is shorter): their positions relative to the
origin and their steps, in the frame; ``history`` points spread evenly over the whole
prefix, relative to the origin (its shape); the share of T observed; and, with
``absolute``, the origin, the heading and the first observed point in world coordinates
(for data whose training and test tracks share one scene).
"""

from __future__ import annotations

import numpy as np

from topotorch.data.frames import agent_frame, to_frame, to_world

__all__ = ["agent_frame", "n_features", "prefix_features", "to_frame", "to_world",
           "velocity_extrapolation"]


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
