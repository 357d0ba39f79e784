"""Curves over the horizons and over the training size: the evaluation's metrics and
class probabilities, a sweep's paired improvements, a learning curve."""

from __future__ import annotations

import numpy as np

from topotorch.evaluation.stats import ABSOLUTE_METRICS
from topotorch.plots._canvas import class_colors, plt, save, style, word_label

__all__ = ["plot_class_probabilities", "plot_horizon_metrics", "plot_learning_curve",
           "plot_sweep", "plot_training_curves"]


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
            color, label = style(method)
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
                color, label = style(b)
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


def plot_sweep(cells, labels, metrics, path=None):
    """A sweep's results.png: per metric, the paired improvement of each combination over
    each baseline at the horizon ``labels`` (mean over seeds, the mean 95% CI as a band,
    the seeds as points). ``cells`` are the sweep summary's cells (combination, metric,
    label and per-baseline comparisons with mean, ci_low, ci_high and seeds)."""
    index = {(c.combination, c.metric, c.label): c for c in cells}
    combos = sorted({c.combination for c in cells})
    baselines: list[str] = []
    for c in cells:
        baselines += [b for b in c.comparisons if b not in baselines]
    colors = plt.get_cmap("tab10" if len(combos) <= 10 else "tab20")
    styles = ["-", "--", ":", "-."]
    x = np.arange(len(labels), dtype=float)
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6),
                             squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        shown = [0.0]  # the means and seed points set the y range; wide bands are clipped
        for i, combo in enumerate(combos):
            color = colors(i % colors.N)
            for j, b in enumerate(baselines):
                got = [index.get((combo, metric, lb)) for lb in labels]
                comps = [g.comparisons.get(b) if g is not None else None for g in got]
                if all(c is None for c in comps):
                    continue
                mean = np.array([c.mean if c else np.nan for c in comps]) * 100
                lo = np.array([c.ci_low if c else np.nan for c in comps]) * 100
                hi = np.array([c.ci_high if c else np.nan for c in comps]) * 100
                shift = (j - (len(baselines) - 1) / 2) * 0.06  # keep the seed points apart
                ax.plot(x + shift, mean, styles[j % len(styles)], color=color, marker="o", ms=3,
                        label=f"{combo} vs {b}")
                shown += list(mean[np.isfinite(mean)])
                ax.fill_between(x + shift, lo, hi, color=color, alpha=0.15, lw=0)
                for k, c in enumerate(comps):
                    if c is not None:
                        pts = 100 * np.array(c.seeds)
                        ax.scatter(np.full(len(pts), x[k] + shift), pts, color=color, s=9,
                                   alpha=0.8, zorder=3)
                        shown += list(pts[np.isfinite(pts)])
        lo_y, hi_y = min(shown), max(shown)
        pad = max(0.15 * (hi_y - lo_y), 2.0)
        ax.set_ylim(lo_y - pad, hi_y + pad)
        if lo_y < -200:
            # one very bad combination (thousands of per cent) would flatten the rest:
            # linear within +-10%, logarithmic beyond
            ax.set_yscale("symlog", linthresh=10.0)
        ax.axhline(0, color="black", lw=0.8)
        ax.set_xticks(x, labels)
        ax.set_title(f"{metric.upper()}: improvement over baseline")
        ax.set_xlabel("observed horizon")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("(baseline - ours) / baseline, %")
    handles, names = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, names, fontsize=7, loc="upper center",
                   bbox_to_anchor=(0.5, 0.0), ncol=min(3, len(handles)))
    fig.suptitle("Paired improvement, mean over seeds; band: mean 95% CI; points: seeds",
                 fontsize=9)
    fig.tight_layout()
    if path is not None:
        save(fig, path)
    return fig


def plot_learning_curve(points, labels, metrics, path=None, baseline: str = "naive",
                        title: str = ""):
    """A learning_curve.png: per metric and horizon label, the paired improvement of each
    recipe over ``baseline`` against the training size (log axis; mean over seeds, the
    mean 95% CI as a band, the seeds as points). ``points`` are the learning curve's
    points (recipe, n_train, metric, label and the comparison against the baseline)."""
    recipes = sorted({p.recipe for p in points})
    index = {(p.recipe, p.metric, p.n_train, p.label): p for p in points}
    colors = plt.get_cmap("tab10")
    fig, axes = plt.subplots(len(metrics), len(labels), squeeze=False,
                             figsize=(3.6 * len(labels), 2.9 * len(metrics)))
    for r, metric in enumerate(metrics):
        scale = 1.0 if metric in ABSOLUTE_METRICS else 100.0
        for c, label in enumerate(labels):
            ax = axes[r][c]
            for i, recipe in enumerate(recipes):
                sizes = sorted({p.n_train for p in points if p.recipe == recipe})
                comps = [getattr(index.get((recipe, metric, n, label)), "comparison", None)
                         for n in sizes]
                keep = [(n, cp) for n, cp in zip(sizes, comps, strict=True) if cp is not None]
                if not keep:
                    continue
                x = np.array([n for n, _ in keep], dtype=float)
                mean = scale * np.array([cp.mean for _, cp in keep])
                lo = scale * np.array([cp.ci_low for _, cp in keep])
                hi = scale * np.array([cp.ci_high for _, cp in keep])
                color = colors(i % colors.N)
                ax.plot(x, mean, "-o", color=color, ms=3, label=recipe)
                ax.fill_between(x, lo, hi, color=color, alpha=0.15, lw=0)
                for n, cp in keep:
                    pts = scale * np.asarray(cp.seeds, dtype=float)
                    ax.scatter(np.full(len(pts), n), pts, color=color, s=7, alpha=0.7,
                               zorder=3)
            ax.axhline(0, color="black", lw=0.8)
            ax.set_xscale("log")
            ax.grid(alpha=0.3)
            ax.set_title(f"{metric.upper()} at {label} of T", fontsize=9)
            if r == len(metrics) - 1:
                ax.set_xlabel("training tracks (n_train)")
            if c == 0:
                ax.set_ylabel("improvement, nats" if metric in ABSOLUTE_METRICS
                              else "improvement, %")
            low, high = ax.get_ylim()
            if low < -300:  # one recipe thousands of per cent worse would flatten the rest
                ax.set_yscale("symlog", linthresh=20.0)
    handles, names = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, names, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                   ncol=min(3, len(handles)))
    fig.suptitle(title or f"Ours against {baseline}: paired improvement, mean over seeds; "
                 "band: mean 95% CI; points: seeds", fontsize=9)
    fig.tight_layout()
    if path is not None:
        save(fig, path)
    return fig


def plot_training_curves(curves, path=None, title: str = ""):
    """A training_curves.png: each neural model's validation NLL (nats per coordinate)
    against the epoch, its value before training (at epoch 0, a hollow point) and
    its chosen epoch (a filled point): ``curves`` maps a name to ``(curve, start,
    chosen_epoch)``, ``start`` the value before training (or None)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    colors = plt.get_cmap("tab10")
    for i, (name, (curve, start, chosen)) in enumerate(curves.items()):
        color = colors(i % colors.N)
        epochs = sorted(curve)
        ax.plot([e + 1 for e in epochs], [curve[e] for e in epochs], "-", color=color,
                lw=1.2, label=name)
        if start is not None and np.isfinite(start):
            ax.plot([0], [start], "o", mfc="none", color=color, ms=5)
        if chosen in curve:
            ax.plot([chosen + 1], [curve[chosen]], "o", color=color, ms=5)
    ax.set_xlabel("epoch (0: before training)")
    ax.set_ylabel("validation NLL, nats per coordinate")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "Validation NLL per epoch; filled: the epoch kept", fontsize=9)
    fig.tight_layout()
    if path is not None:
        save(fig, path)
    return fig
