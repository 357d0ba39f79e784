"""Benchmark scenes and seeded synthetic trajectories."""

from __future__ import annotations

import numpy as np

from topotorch.topology.scene import Obstacle, Scene

# reference-notes.md: the ATC region and its five pillars (x-extents given;
# the y-extents, not given there, are taken as +-0.5 m around each reference point)
ATC_REFS = [(-30.40, 0.78), (-21.36, 0.57), (-13.68, 9.50), (-6.61, 0.14), (2.50, -0.02)]
ATC_X = [(-30.90, -29.65), (-22.30, -20.23), (-14.12, -12.88), (-7.29, -5.27), (2.13, 3.22)]


def atc_like_scene() -> Scene:
    obstacles = [
        Obstacle(
            [[x0, y - 0.5], [x1, y - 0.5], [x1, y + 0.5], [x0, y + 0.5]],
            reference_point=[x, y],
            name=f"pillar{k}",
        )
        for k, ((x, y), (x0, x1)) in enumerate(zip(ATC_REFS, ATC_X, strict=True), start=1)
    ]
    return Scene([[-38, -11], [13, -11], [13, 15], [-38, 15]], obstacles, name="atc-like")


def random_boundary_trajectories(scene: Scene, n: int, n_steps: int, seed: int) -> np.ndarray:
    """Smooth seeded paths from one boundary point to another (quadratic Bezier + wiggle)."""
    rng = np.random.default_rng(seed)
    b = scene.boundary
    edges = np.roll(b, -1, axis=0) - b
    lengths = np.linalg.norm(edges, axis=1)

    def boundary_points(m):
        s = rng.uniform(0, lengths.sum(), m)
        k = np.searchsorted(np.cumsum(lengths), s)
        t = (s - np.concatenate([[0], np.cumsum(lengths)])[k]) / lengths[k]
        return b[k] + t[:, None] * edges[k]

    start, end = boundary_points(n), boundary_points(n)
    lo, hi = b.min(0), b.max(0)
    ctrl = rng.uniform(lo, hi, (n, 2))
    t = np.linspace(0, 1, n_steps)[None, :, None]
    path = (1 - t) ** 2 * start[:, None] + 2 * t * (1 - t) * ctrl[:, None] + t**2 * end[:, None]
    wiggle = rng.normal(0, 0.3, (n, 1, 2)) * np.sin(np.pi * t * rng.integers(1, 4, (n, 1, 1)))
    return path + wiggle
