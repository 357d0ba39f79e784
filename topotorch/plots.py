"""Figures: scenes, datasets, predictions. Matplotlib with the Agg backend, PNG out."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from topotorch._atomic import atomic_write  # noqa: E402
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
    try:
        with atomic_write(path, "wb") as fh:
            fig.savefig(fh, dpi=120, bbox_inches="tight", format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)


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


# --------------------------------------------------------------------------- results
METHOD_STYLE = {"ours": ("tab:green", "topology-informed"), "naive": ("tab:red", "naive GMM"),
                "constant_velocity": ("tab:purple", "constant velocity")}


def _style(method: str) -> tuple:
    return METHOD_STYLE.get(method, ("tab:blue", method))


def plot_horizon_metrics(result, path=None, metrics=("ade", "amd", "kld"), title: str = "",
                         curves=None):
    """Fig. 6 style, honest: per metric, the medians of every method (markers, 25-75% bars)
    beside the paired improvement of ours over each baseline with its 95% CI band.

    ``curves`` is :meth:`EvaluationResult.curves` ({baseline: {metric: [H comparisons]}});
    without it only the medians are drawn.
    """
    from topotorch.evaluation.driver import CONTINUOUS_METRICS

    cols = 2 if curves else 1
    fig, axes = plt.subplots(len(metrics), cols, figsize=(5.5 * cols, 2.4 * len(metrics)),
                             sharex=True, squeeze=False)
    x = result.fractions * 100
    methods = list(result.methods)
    spread = 1.2 / max(len(methods), 1)
    for r, name in enumerate(metrics):
        ax = axes[r, 0]
        for i, method in enumerate(methods):
            values = result.methods[method].get(name)
            if values is None:
                continue
            color, label = _style(method)
            q = np.full((3, values.shape[1]), np.nan)
            for j in range(values.shape[1]):
                v = values[:, j][np.isfinite(values[:, j])]
                if v.size:
                    q[:, j] = (np.quantile(v, [0.25, 0.5, 0.75]) if name in CONTINUOUS_METRICS
                               else v.mean())
            xm = x + (i - (len(methods) - 1) / 2) * spread
            ax.errorbar(xm, q[1], yerr=[q[1] - q[0], q[2] - q[1]], fmt="o", ms=3, capsize=2,
                        color=color, label=label)
        ax.set_ylabel(name.upper() if name in CONTINUOUS_METRICS else f"{name} (share)")
        if name in ("amd", "amd_sqrt"):
            ax.set_yscale("log")  # early horizons dwarf the rest (zeros are left off)
        ax.grid(alpha=0.3)
        if curves:
            ax = axes[r, 1]
            share = name not in CONTINUOUS_METRICS
            for b, per_metric in curves.items():
                comps = per_metric.get(name)
                if not comps:
                    continue
                color, label = _style(b)
                mid = np.array([100 * (c.difference if share else c.improvement)
                                for c in comps])
                lo = np.array([100 * c.ci[0] for c in comps])
                hi = np.array([100 * c.ci[1] for c in comps])
                ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)
                ax.plot(x, mid, "o-", ms=3, color=color, label=f"vs {label}")
            ax.axhline(0.0, color="black", lw=0.8)
            if share:
                ax.set_ylabel("ours - baseline (points)")
            else:
                ax.set_ylabel(f"{name.upper()} improvement (%)")
                lims = ax.get_ylim()
                ax.set_ylim(max(lims[0], -200), min(lims[1], 105))  # one bad horizon, readable
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_title("medians, 25-75% over tracks", fontsize=9)
    if curves:
        axes[0, 1].legend(fontsize=7)
        axes[0, 1].set_title("paired improvement of ours, 95% CI (band)", fontsize=9)
    label = ("observed points t" if getattr(result, "absolute", False)
             else "observed horizon (% of T)")
    for ax in axes[-1]:
        ax.set_xlabel(label)
    if title:
        fig.suptitle(f"{title} ({getattr(result, 'protocol', 'paper')} protocol)", fontsize=10)
    if path is not None:
        save(fig, path)
    return fig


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
            label = _style(method)[1]
            ax.set_title(f"{label}, t={t}", fontsize=8)
    if title:
        fig.suptitle(title)
    if path is not None:
        save(fig, path)
    return fig


def plot_class_probabilities(probs: np.ndarray, candidates, path=None, title: str = "",
                             truth=None, max_classes: int = 8, posterior=None):
    """Fig. 4 style: P(h | p_t) of each candidate over the observed horizon t and, with
    ``posterior`` (T, C), the class weights given the observed points as well."""
    panels = 2 if posterior is not None else 1
    fig, axes = plt.subplots(panels, 1, figsize=(6, 2.8 * panels), sharex=True, squeeze=False)
    t = np.arange(1, len(probs) + 1)
    score = probs.max(axis=0) if posterior is None else np.maximum(probs.max(0),
                                                                   posterior.max(0))
    top = np.argsort(-score)[:max_classes]
    colors = class_colors(list(candidates))
    for ax, values, ylabel in zip(axes[:, 0], [probs, posterior],
                                  ["P(h | p_t)", "P(h | p_t, Y_1:t)"], strict=False):
        for i in top:
            lw = 2.5 if truth is not None and candidates[i] == truth else 1.2
            ax.plot(t, values[:, i], lw=lw, color=colors[candidates[i]],
                    label=word_label(candidates[i]))
        ax.set_ylabel(ylabel)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=2)
    axes[-1, 0].set_xlabel("observed points t")
    axes[0, 0].set_title(title or (f"class probabilities (true class {word_label(truth)})"
                                   if truth is not None else "class probabilities"))
    if path is not None:
        save(fig, path)
    return fig
