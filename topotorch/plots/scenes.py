"""Scenes and datasets: the obstacles with their rays, the tracks by class, occupancy."""

from __future__ import annotations

import numpy as np

from topotorch.plots._canvas import class_colors, plt, save, word_label

__all__ = ["plot_dataset", "plot_occupancy", "plot_scene"]


def plot_scene(scene, ax=None, rays: bool = True):
    """Draw the region boundary, the obstacles and their rays."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    b = np.vstack([scene.boundary, scene.boundary[:1]])
    ax.plot(b[:, 0], b[:, 1], color="black", lw=1)
    for k, obs in enumerate(scene.obstacles, start=1):
        ax.fill(obs.polygon[:, 0], obs.polygon[:, 1], color="0.35", zorder=3)
        ax.annotate(str(k), obs.reference_point, color="white", ha="center", va="center",
                    zorder=4, fontsize=8)
    if rays:
        for seg in scene.rays():
            ax.plot(seg[:, 0], seg[:, 1], color="0.35", ls="--", lw=0.8, zorder=2)
    ax.set_aspect("equal")
    return ax


def plot_dataset(data, path=None, title: str = "", max_per_class: int = 200):
    """Trajectories coloured by class over the scene."""
    fig, ax = plt.subplots(figsize=(6, 6))
    plot_scene(data.scene, ax)
    counts = data.class_counts()
    colors = class_colors(list(counts))
    words = data.words
    for w, c in counts.items():
        idx = [i for i, v in enumerate(words) if v == w][:max_per_class]
        for j, i in enumerate(idx):
            t = data.trajectories[i]
            ax.plot(t[:, 0], t[:, 1], color=colors[w], lw=0.6, alpha=0.5,
                    label=f"{word_label(w)}: {c}" if j == 0 else None)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_title(title)
    if path is not None:
        save(fig, path)
    return fig


def plot_occupancy(grid, cell: float, scene, path=None):
    """The occupancy of the tracks (``grid.counts`` per ``cell`` metres, log scale) under
    the obstacles a scene was discovered with."""
    fig, ax = plt.subplots(figsize=(8, 8))
    ny, nx = grid.shape
    ext = [grid.origin[0], grid.origin[0] + nx * cell, grid.origin[1], grid.origin[1] + ny * cell]
    ax.imshow(np.log1p(grid.counts), origin="lower", extent=ext, cmap="Greys", alpha=0.8)
    plot_scene(scene, ax=ax)
    ax.set_title(f"{scene.name}: {scene.n_obstacles} obstacles (occupancy, log scale)")
    if path is not None:
        save(fig, path)
    return fig
