"""Figures: scenes, datasets, predictions. Matplotlib with the Agg backend, PNG out."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from topotorch.topology.words import Word, format_word  # noqa: E402


def class_colors(classes: list[Word]) -> dict[Word, tuple]:
    cmap = plt.get_cmap("tab10" if len(classes) <= 10 else "tab20")
    return {w: cmap(i % cmap.N) for i, w in enumerate(classes)}


def word_label(word: Word) -> str:
    return f"({format_word(word).replace(' ', ', ')})"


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


def save(fig, path) -> None:
    """Write a figure atomically (temporary name, then rename) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=120, bbox_inches="tight", format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    tmp.replace(path)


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
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    if path is not None:
        save(fig, path)
    return fig
