"""Predicted futures over the scene: the snapshots of an evaluation, an online track."""

from __future__ import annotations

import numpy as np

from topotorch.plots._canvas import plt, save, style, word_label
from topotorch.plots.scenes import plot_scene

__all__ = ["plot_online_track", "plot_snapshots"]


def _draw_mixture(ax, mixture, b: int, colors, min_weight: float = 0.01):
    w = mixture.weights[b]
    order = np.argsort(w)
    for c in order:
        if w[c] < min_weight:
            continue
        cls = mixture.component_class[c]
        color = colors.get(cls, "tab:blue") if cls >= 0 else plt.get_cmap("tab20")(c % 20)
        mean = mixture.means[b, c]
        std = np.sqrt(np.clip(np.trace(mixture.covs[b, c], axis1=-2, axis2=-1) / 2, 0, None))
        tangent = np.gradient(mean, axis=0)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        upper, lower = mean + normal * std[:, None], mean - normal * std[:, None]
        ring = np.vstack([upper, lower[::-1]])
        alpha = float(np.clip(w[c], 0.05, 1.0))
        ax.fill(ring[:, 0], ring[:, 1], color=color, alpha=0.25 * alpha, lw=0)
        ax.plot(mean[:, 0], mean[:, 1], color=color, alpha=alpha, lw=1.2)


def plot_snapshots(scene, truth, mixtures_by_method: dict, horizons, path=None,
                   classes=None, title: str = ""):
    """Fig. 5 style: one test trajectory at several horizons, one row per method.

    ``mixtures_by_method[method][i]`` is the (batch of one) mixture at ``horizons[i]``.
    """
    methods = list(mixtures_by_method)
    fig, axes = plt.subplots(len(methods), len(horizons),
                             figsize=(2.6 * len(horizons), 2.6 * len(methods)), squeeze=False)
    colors = {i: plt.get_cmap("tab10")(i % 10) for i in range(len(classes or []))}
    for r, method in enumerate(methods):
        for c, t in enumerate(horizons):
            ax = axes[r, c]
            plot_scene(scene, ax)
            _draw_mixture(ax, mixtures_by_method[method][c], 0, colors)
            ax.plot(truth[:, 0], truth[:, 1], "k--", lw=0.8)
            ax.plot(truth[:t, 0], truth[:t, 1], "k-", lw=1.6)
            ax.set_xticks([])
            ax.set_yticks([])
            label = style(method)[1]
            ax.set_title(f"{label}, t={t}", fontsize=8)
    if title:
        fig.suptitle(title)
    if path is not None:
        save(fig, path)
    return fig


def plot_online_track(scene, track, preds, path, candidates, max_classes: int = 6) -> None:
    """The track, the predicted futures at 1/4, 1/2, 3/4 of its steps, and P(h | p, Y)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5))
    plot_scene(scene, ax)
    ax.plot(track.points[:, 0], track.points[:, 1], color="0.6", lw=1, label="track")
    if preds:
        cmap = plt.get_cmap("viridis")
        picks = sorted({max(0, min(len(preds) - 1, int(f * len(preds)))) for f in (.25, .5, .75)})
        for n, i in enumerate(picks):
            p = preds[i]
            future = p.future_mean()
            color = cmap(n / max(1, len(picks) - 1) * 0.8)
            seen = p.mixture.means[0, p.top_component, : p.step]
            ax.plot(seen[-1:, 0], seen[-1:, 1], "o", color=color, ms=4)
            ax.plot(future[:, 0], future[:, 1], "--", color=color, lw=1.4,
                    label=f"step {p.step}: {word_label(p.top_class)}")
        probs = np.array([p.class_probs for p in preds])
        steps = [p.step for p in preds]
        for j in np.argsort(-probs.max(axis=0))[:max_classes]:
            bx.plot(steps, probs[:, j], label=word_label(candidates[j]))
    ax.legend(fontsize=7)
    ax.set_title(f"track {track.id}")
    bx.set_xlabel("observed steps")
    bx.set_ylabel("P(h | p, Y)")
    bx.set_ylim(-0.02, 1.02)
    bx.legend(fontsize=7)
    save(fig, path)
