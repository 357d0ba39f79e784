"""The paper's synthetic dataset: grid shortest paths around two obstacles.

Agents start at random points on the left edge of a 10 m x 10 m square and
walk a shortest path (Dijkstra on a 16-connected grid over the free space) to
a random point on one of the other three edges. A long bar (obstacle 1) and a
block above its right end (obstacle 2) split these paths into exactly the
classes (), (1) and (1, 2) with upward rays, as in the paper's Fig. 4.

The paths have no timestamps. ``time_base="normalized"`` (the default, the paper's)
spaces the ``n_steps`` points evenly along each whole path. ``time_base="fixed_rate"``
gives the agent a constant walking ``speed`` (m/s), so the path has times, and takes
one point every ``dt`` seconds from the start, for ``n_steps`` points: a path that ends
sooner is held at its exit point for the remaining steps (see
:func:`topotorch.data.resampling.resample_fixed_rate`). The defaults (1.3 m/s, 0.25 s,
50 steps: 12.25 s, 15.9 m) cover the longest toy paths (about 11 s); a longer path
would be cut at the horizon, and its word is that of the part kept.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from topotorch.data._steps import class_table
from topotorch.data.resampling import resample_by_arclength, resample_fixed_rate
from topotorch.data.splits import SplitSpec, as_split
from topotorch.data.trajectories import DatasetSplits, Track, TrajectorySet
from topotorch.errors import ConfigError
from topotorch.topology.scene import Obstacle, Scene
from topotorch.topology.signature import signatures

log = logging.getLogger(__name__)

SIZE = 10.0


def _box(x0, x1, y0, y1) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def toy_scene() -> Scene:
    """The two-obstacle scene of the toy dataset."""
    return Scene(
        boundary=_box(0.0, SIZE, 0.0, SIZE),
        obstacles=[
            Obstacle(_box(2.0, 7.0, 3.5, 4.5), name="bar"),
            Obstacle(_box(6.0, 8.0, 6.0, 7.5), name="block"),
        ],
        ray_direction=(0.0, 1.0),
        name="toy",
    )


def _grid_graph(scene: Scene, cell: float, margin: float):
    n = int(round(SIZE / cell)) + 1
    xs = np.linspace(0.0, SIZE, n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    nodes = np.stack([gx.ravel(), gy.ravel()], axis=1)
    free = np.ones(len(nodes), dtype=bool)
    for obs in scene.obstacles:
        lo, hi = obs.polygon.min(0) - margin, obs.polygon.max(0) + margin
        free &= ~np.all((nodes >= lo) & (nodes <= hi), axis=1)
    ij = np.arange(n * n).reshape(n, n)
    gi, gj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    rows, cols, wts = [], [], []
    # 16-connected: knight moves make the paths less octilinear
    for di, dj in [(1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)]:
        ti, tj = gi + di, gj + dj
        inside = (ti < n) & (tj >= 0) & (tj < n)
        a, b = ij[gi[inside], gj[inside]], ij[ti[inside], tj[inside]]
        ok = free[a] & free[b]
        rows.append(a[ok])
        cols.append(b[ok])
        wts.append(np.full(ok.sum(), cell * np.hypot(di, dj)))
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(wts)
    graph = coo_matrix((np.r_[w, w], (np.r_[r, c], np.r_[c, r])), shape=(n * n, n * n)).tocsr()
    return nodes, free, graph, n


def _edge_point(rng: np.random.Generator, edge: int) -> np.ndarray:
    s = rng.uniform(0.05, 0.95) * SIZE
    return {0: (0.0, s), 1: (s, SIZE), 2: (SIZE, s), 3: (s, 0.0)}[edge]


TIME_BASES = ("normalized", "fixed_rate")


def _check_time_base(time_base: str, dt: float, speed: float) -> None:
    if time_base not in TIME_BASES:
        raise ConfigError(f"time_base must be one of {TIME_BASES}, got {time_base!r}")
    if time_base == "fixed_rate" and not (dt > 0 and speed > 0):
        raise ConfigError(f"fixed_rate needs dt > 0 s and speed > 0 m/s, got {dt}, {speed}")


def _toy_paths(n, seed, n_steps, cell, margin, time_base, dt, speed):
    """The trajectory set; under fixed_rate, ``valid`` marks the points reached before the exit."""
    if n < 1:
        raise ConfigError(f"n must be >= 1, got {n}")
    _check_time_base(time_base, dt, speed)
    scene = toy_scene()
    rng = np.random.default_rng(seed)
    nodes, free, graph, side = _grid_graph(scene, cell, margin)
    free_idx = np.nonzero(free)[0]

    def nearest(p):
        return free_idx[np.argmin(((nodes[free_idx] - p) ** 2).sum(1))]

    starts = [np.array(_edge_point(rng, 0)) for _ in range(n)]
    ends = [np.array(_edge_point(rng, int(rng.integers(1, 4)))) for _ in range(n)]
    start_nodes = np.array([nearest(p) for p in starts])
    unique_starts, inverse = np.unique(start_nodes, return_inverse=True)
    _, pred = dijkstra(graph, directed=False, indices=unique_starts, return_predecessors=True)
    trajs = np.empty((n, n_steps, 2))
    valid = np.ones((n, n_steps), dtype=bool)
    durations = np.empty(n)
    for i in range(n):
        row, node = pred[inverse[i]], nearest(ends[i])
        path = [node]
        while path[-1] != start_nodes[i]:
            path.append(row[path[-1]])
        pts = nodes[path[::-1]].copy()
        pts[0], pts[-1] = starts[i], ends[i]
        step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        durations[i] = step.sum() / speed
        if time_base == "normalized":
            trajs[i] = resample_by_arclength(pts, n_steps)
        else:
            # the start and end points replace grid nodes and may coincide with a neighbour
            moved = np.r_[True, step > 0]
            times = np.concatenate([[0.0], np.cumsum(step[step > 0])]) / speed
            track = Track(f"toy-{seed}-{i}", times, pts[moved], source="toy")
            trajs[i], valid[i] = resample_fixed_rate(track, n_steps, dt)
    words = signatures(trajs, scene)
    ids = [f"toy-{seed}-{i}" for i in range(n)]
    data = TrajectorySet(trajs, words, scene, ids=ids, durations=durations,
                         valid=valid if time_base == "fixed_rate" else None)
    return data


def make_toy_trajectories(
    n: int,
    seed: int = 0,
    n_steps: int = 50,
    cell: float = 0.2,
    margin: float = 0.2,
    time_base: str = "normalized",
    dt: float = 0.25,
    speed: float = 1.3,
) -> TrajectorySet:
    """``n`` shortest-path trajectories of ``n_steps`` points, with their words.

    ``durations`` holds each path's walking time at ``speed``; with
    ``time_base="fixed_rate"`` the points are ``dt`` s apart (held at the exit point
    once the path has ended, those steps False in ``valid``).
    """
    return _toy_paths(n, seed, n_steps, cell, margin, time_base, dt, speed)


def make_toy_dataset(
    n: int = 1000,
    seed: int = 0,
    n_steps: int = 50,
    time_base: str = "normalized",
    dt: float = 0.25,
    speed: float = 1.3,
    split: SplitSpec | str | Mapping = SplitSpec(),
) -> DatasetSplits:
    """A seeded train/validation/test split of :func:`make_toy_trajectories`.

    ``split`` (a :class:`~topotorch.data.splits.SplitSpec`) splits the paths as every
    dataset is split: by default ``test_fraction`` = 0.2 of them test, then the
    validation set is carved out of the rest, so the test split does not depend on it.
    The toy data draws its random split's test set first, by ``seed + 1``, where the
    split's ``test_seed`` is null (as it always has: its published numbers reproduce).
    ``time_base`` is "normalized" (the paper) or "fixed_rate" (every ``dt`` s at
    ``speed`` m/s; each set's ``valid`` mask then marks the steps walked before the
    exit).
    """
    spec = as_split(split, SplitSpec())
    if spec.method == "random" and spec.test_seed is None:
        spec = dataclasses.replace(spec, test_seed=seed + 1)
    data = _toy_paths(n, seed, n_steps, 0.2, 0.2, time_base, dt, speed)
    info = {"dataset": "toy", "n": n, "seed": seed, "classes": class_table(data.words),
            "time_base": time_base}
    if time_base == "fixed_rate":
        info["dt"], info["speed"] = dt, speed
    return spec.apply(data, seed, info)
