"""What a finished run reports: metrics.json, metrics_by_horizon.csv, the figures,
provenance.json, the model file's record, and the summaries in the log."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from topotorch import plots
from topotorch.data.trajectories import DatasetSplits
from topotorch.errors import ConfigError
from topotorch.evaluation.driver import HEADLINE_METRICS, EvaluationResult, method_name
from topotorch.evaluation.signature_metrics import FLOOR_PROBABILITY
from topotorch.evaluation.stats import (
    MeanDifference,
    PairedComparison,
    format_comparison,
    format_mean_difference,
    format_number,
)
from topotorch.pipeline.outputs import write_csv, write_json
from topotorch.provenance import environment
from topotorch.topology.signature import partial_signatures

log = logging.getLogger("topotorch")

# the horizon figure and the per-horizon CIs of metrics_by_horizon.csv
FIGURE_METRICS = (*HEADLINE_METRICS, "obstacle_cut", "class_accuracy")


def report_run(out: Path, fitted, data: DatasetSplits, result: EvaluationResult,
               validation: EvaluationResult | None, cfg: DictConfig, extra: dict,
               test_label: str | None = "test", figures_data=None) -> float:
    """Write the results (:func:`write_results`), log the validation summary and, under
    ``test_label``, the scored one (None: the test split was not scored); returns the
    value of ``cfg.optimized_metric``."""
    summary = write_results(out, fitted, data, result, cfg.evaluation, validation,
                            seed=int(cfg.seed), extra=extra, figures_data=figures_data)
    if "validation" in summary:
        log_summary(summary["validation"], "validation")
    if test_label is not None:
        log_summary(summary, test_label)
    return metric_at(summary, cfg.optimized_metric)


def metric_at(summary: dict, dotted: str) -> float:
    """The value at a dotted path of metrics.json. A horizon label like ``50%`` that the
    grid does not hold exactly reads the summary horizon nearest that fraction of T."""
    node, walked, grid = summary, [], None
    for part in dotted.split("."):
        if isinstance(node, dict) and "horizons" in node and "n_steps" in node:
            grid = node  # the section whose horizons the labels below refer to
        if (isinstance(node, dict) and part not in node and part.endswith("%") and grid
                and any(k in grid["horizons"] for k in node)):
            want = float(part[:-1]) / 100.0
            labels = [k for k in node if k in grid["horizons"]]
            near = min(labels, key=lambda k: abs(grid["horizons"][k] / grid["n_steps"] - want))
            log.debug("optimized_metric: %s read at %s", part, near)
            part = near
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f"optimized_metric {dotted!r}: no {part!r} in metrics.json at "
                              f"{'.'.join(walked) or 'the top'} "
                              f"(have {sorted(node) if isinstance(node, dict) else node})")
        node = node[part]
        walked.append(part)
    if node is None:
        return float("nan")
    return float(node)

def log_summary(summary: dict, split: str) -> None:
    """Medians and, per baseline, the paired improvement with its CI, one line each."""
    methods = summary["methods"]
    for name in HEADLINE_METRICS:
        for label in summary["horizons"]:
            meds = ", ".join(f"{m} {format_number(methods[m][name][label])}"
                             for m in methods if methods[m].get(name, {}).get(label) is not None)
            log.info("[%s] %s %s medians: %s", split, name.upper(), label, meds)
            for b, per_metric in summary.get("paired", {}).items():
                c = per_metric.get(name, {}).get(label)
                if c is not None and c["n"] > 0:  # KLD of a one-component baseline: none
                    log.info("[%s] %s", split, format_comparison(name, label, _comparison(c), b))
            oracle = summary.get("oracle") or {}
            for b, per_metric in oracle.get("bound", {}).items():
                c = per_metric.get(name, {}).get(label)
                if c is not None and c["n"] > 0:
                    log.info("[%s] oracle bound (true class, same expert): %s", split,
                             format_comparison(name, label, _comparison(c), b))
            c = oracle.get("ours_vs_oracle", {}).get(name, {}).get(label)
            if c is not None and c["n"] > 0:
                log.info("[%s] given away by the high level: %s", split,
                         format_comparison(name, label, _comparison(c), "the oracle"))
    _log_coverage(summary, split)
    _log_class_loss(summary, split)
    if summary.get("protocol") == "future":
        _log_means(summary, split)

def _log_coverage(summary: dict, split: str) -> None:
    """Each method's share of future points inside the central 50% / 90% regions: a
    calibrated forecaster's is the level itself (no direction is better)."""
    levels = summary.get("coverage_levels") or {}
    methods = summary["methods"]
    for label in summary["horizons"]:
        for name, p in levels.items():
            got = {m: v[name][label] for m, v in methods.items()
                   if v.get(name, {}).get(label) is not None}
            if got:
                log.info("[%s] coverage of the central %.0f%% regions %s: %s", split, 100 * p,
                         label, ", ".join(f"{method_name(m)} {100 * c:.1f}%"
                                          for m, c in got.items()))


def _log_class_loss(summary: dict, split: str) -> None:
    """The high level's own score: -log P(true class | p) at fractions of T, over every
    track and over the tracks whose class the high level can name."""
    loss, named = summary.get("class_log_loss"), summary.get("class_log_loss_named") or {}
    if not loss:
        return
    labels = list(loss)
    line = " / ".join(format_number(loss[k]) for k in labels)
    if named.get("n_unnamed"):
        kept = " / ".join("-" if named.get(k) is None else format_number(named[k])
                          for k in labels)
        line += (f"; {kept} over the {named['n_tracks']} tracks whose class it can name "
                 f"({named['n_unnamed']} of another class are floored at "
                 f"{-math.log(FLOOR_PROBABILITY):.0f} nats)")
    log.info("[%s] high level, log-loss of the true class (nats) at %s of T: %s", split,
             " / ".join(labels), line)

# the means the log gives beside the medians, with their names in the field's tables
_MEAN_NAMES = {"ade": "ADE", "fde": "FDE", "min_ade_n": "minADE_{n} (per agent)",
               "min_fde_n": "minFDE_{n} (per agent)",
               "energy_score": "energy score of {n} samples"}

def _log_means(summary: dict, split: str) -> None:
    """The field's table in the log: per metric, every method's mean over the scored
    tracks (pedestrian-windows), then ours against each baseline, paired (a difference
    of the means, its CI resampling the bootstrap's groups)."""
    means = summary.get("means") or {}
    n = (summary.get("best_of_n") or {}).get("n", "N")
    boot = summary.get("bootstrap") or {}
    unit = (f"{boot.get('n_groups')} groups of {boot.get('n_tracks')} tracks"
            if boot.get("resamples") == "groups" else "tracks")
    for name, title in _MEAN_NAMES.items():
        title = title.format(n=n)
        for label in summary["horizons"]:
            row = {m: v[name][label] for m, v in means.get("methods", {}).items()
                   if v.get(name, {}).get(label) is not None}
            if not row:
                continue
            log.info("[%s] mean %s %s: %s", split, title, label,
                     ", ".join(f"{method_name(m)} {format_number(v)}" for m, v in row.items()))
            if name not in ("ade", "fde"):
                continue
            for b, per_metric in means.get("paired", {}).items():
                c = per_metric.get(name, {}).get(label)
                if c is not None and c["n"] > 0:
                    log.info("[%s] %s (CI resampling %s)", split, format_mean_difference(
                        name, label, MeanDifference(**{**c, "ci": tuple(c["ci"])}),
                        method_name(b)), unit)

def _comparison(c: dict) -> PairedComparison:
    """A PairedComparison back from its metrics.json form."""
    return PairedComparison(**{**c, "ci": tuple(c["ci"]),
                               "median_diff_ci": tuple(c["median_diff_ci"])})

# learned attributes that record a choice a fit made (and on which data), by component
_CHOICES = ("basis_", "n_basis_", "basis_source_", "basis_scores_",
            "covariance_", "auto_source_", "allocation_source_", "n_components_per_class_",
            "n_components_",
            "pooling_kappa_", "pooling_source_", "tau_", "tau_source_", "tau_scores_",
            "relevance_", "relevance_source_", "relevance_scores_", "covariance_relevance_",
            "covariance_relevance_source_", "covariance_relevance_scores_", "relevance_folds_",
            "shared_components_", "candidate_", "candidate_scores_",
            "word_concentration_", "word_concentration_source_", "word_concentration_scores_",
            "word_concentration_folds_",
            "validation_source_", "best_epoch_", "n_epochs_", "best_val_logloss_",
            "best_val_score_", "best_val_nll_", "initial_val_nll_", "frame_", "frame_scores_")

def _plain(value):
    """JSON-ready: words as labels like ``(1, 2)`` and ``()``, numpy scalars as numbers."""
    if isinstance(value, dict):
        return {(plots.word_label(k) if isinstance(k, tuple) else str(k)): _plain(v)
                for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)  # "inf" (a relevance factor), not JSON's non-standard Infinity
    return value

def chosen_settings(fitted) -> dict:
    """What each fitted component chose during fitting, for metrics.json and the log."""
    model, baselines = fitted
    parts = {"highlevel": model.highlevel, "lowlevel": model.lowlevel,
             **{f"baseline.{name}": b.expert for name, b in baselines.items()}}
    out = {}
    for name, part in parts.items():
        got = {a.rstrip("_"): _plain(getattr(part, a)) for a in _CHOICES if hasattr(part, a)}
        if got:
            out[name] = got
    return out

def write_provenance(out: Path, data: DatasetSplits) -> dict:
    """provenance.json: versions, git revision and host, the data funnel (what each filter
    removed, from where) and the class histogram of every split."""
    record = {
        **environment(),
        "data": _plain(dict(data.info)),
        "classes": {name: {plots.word_label(w): int(n) for w, n in split.class_counts().items()}
                    for name, split in (("train", data.train), ("val", data.val),
                                        ("test", data.test))},
    }
    write_json(out / "provenance.json", record)
    return record


def model_record(cfg: DictConfig, data: DatasetSplits | None = None, **extra) -> dict:
    """The model file's record of its run (the keywords of ``save`` after the baselines):
    the resolved config with ``extra`` as ``meta``, and how tracks were put on T steps."""
    return {"meta": {"config": OmegaConf.to_container(cfg, resolve=True), **extra},
            **_time_base(cfg, data)}


def _time_base(cfg: DictConfig, data: DatasetSplits | None = None) -> dict:
    """The model file's own record of how tracks were put on T steps: the dataset's own
    (``info["time_base"]``, ``info["dt"]``: ETH/UCY windows are every 1 / fps s), else
    the config's."""
    info = data.info if data is not None else {}
    base = str(info.get("time_base") or cfg.dataset.get("time_base", "normalized"))
    dt = (info.get("dt") or cfg.dataset.get("dt")) if base == "fixed_rate" else None
    return {"time_base": base, "dt": None if dt is None else float(dt)}

def write_results(out: Path, fitted, data: DatasetSplits, result: EvaluationResult,
                  cfg_eval, validation: EvaluationResult | None = None, seed: int = 0,
                  extra: dict | None = None, figures_data=None) -> dict:
    """metrics.json, metrics_by_horizon.csv and the figures; returns metrics.json's content.

    ``result`` is the test split's, or the validation split's when the test split is
    not scored (``evaluation.score_test=false``: ``scored_on`` says so).
    """
    model, baselines = fitted
    n_boot = int(cfg_eval.n_resamples)
    summary = {"scored_on": "test" if result is not validation else "validation"}
    summary.update(result.summary(n_resamples=n_boot, seed=seed))
    summary["n_components"] = {"ours": int(model.lowlevel.n_components_),
                               **{b: int(getattr(p.expert, "n_components_", 1))
                                  for b, p in baselines.items()}}
    summary["n_classes"] = len(model.candidates_)
    summary["chosen"] = chosen_settings(fitted)
    summary.update(extra or {})
    if validation is not None:
        summary["validation"] = {"scored_on": "validation",
                                 **validation.summary(n_resamples=n_boot, seed=seed)}
    curves = result.curves(FIGURE_METRICS, n_resamples=n_boot, seed=seed)
    write_json(out / "metrics.json", summary)
    write_csv(out / "metrics_by_horizon.csv", result.by_horizon(curves))
    if cfg_eval.figures:
        _write_figures(out, fitted, figures_data or data.test, result, curves, cfg_eval)
    return summary

def _write_figures(out, fitted, test, result, curves, cfg_eval) -> None:
    model, baselines = fitted
    name = test.scene.name or "scene"
    plots.plot_horizon_metrics(result, out / "horizon_metrics.png", curves=curves,
                               metrics=[m for m in FIGURE_METRICS if m in result.methods["ours"]],
                               title=f"{name}: topology-informed vs baselines")
    i = int(cfg_eval.snapshot_index) % len(test)
    truth = test.trajectories[i]
    T = test.n_steps
    ts = [max(1, min(T, int(round(f * T)))) for f in cfg_eval.snapshot_fractions]
    Y = truth[None]
    mixtures = {"ours": [model.posterior(Y, t) for t in ts]}
    mixtures.update({b: [p.posterior(Y, t) for t in ts] for b, p in baselines.items()})
    plots.plot_snapshots(test.scene, truth, mixtures, ts, out / "snapshots.png",
                         classes=model.candidates_, title=f"test trajectory {test.ids[i]}")
    trained = {name: (dict(e.val_nll_history_), getattr(e, "initial_val_nll_", None),
                      getattr(e, "best_epoch_", None))
               for name, e in [("ours", model.lowlevel),
                               *((b, p.expert) for b, p in baselines.items())]
               if getattr(e, "val_nll_history_", None)}
    if trained:  # the neural experts' validation NLL against the epoch
        plots.plot_training_curves(trained, out / "training_curves.png")
    j = class_figure_track(test, model)
    truth = test.trajectories[j]
    partials = partial_signatures(truth, test.scene)
    probs = model.class_probs(partials)
    weights = np.stack([_class_weights(model, truth, t) for t in range(1, T + 1)])
    plots.plot_class_probabilities(probs, model.candidates_, out / "class_probabilities.png",
                                   truth=test.words[j], posterior=weights,
                                   title=f"test trajectory {test.ids[j]}, true class "
                                         f"{plots.word_label(test.words[j])}")

def class_figure_track(test, model) -> int:
    """The track that the class-probability figure shows.

    The first track whose word crosses at least one ray and is a modelled class (as the
    paper's Fig. 4 does), else the first that crosses a ray, else the first track.

    Parameters
    ----------
    test : TrajectorySet
        The tracks to choose from (their ``words``).
    model : TopologyInformedPredictor
        A fitted predictor; its ``candidates_`` are the modelled classes.

    Returns
    -------
    int
        The index of the chosen track in ``test``.
    """
    known = set(model.candidates_)
    for i, w in enumerate(test.words):
        if len(w) and w in known:
            return i
    for i, w in enumerate(test.words):
        if len(w):
            return i
    return 0

def _class_weights(model, truth, t: int) -> np.ndarray:
    """Posterior class weights given the first t points, over ``model.candidates_``."""
    mix = model.posterior(truth[None], t)
    per_class = np.exp(mix.class_log_probs()[0])
    out = np.zeros(len(model.candidates_))
    index = {w: c for c, w in enumerate(model.candidates_)}
    for c, w in enumerate(mix.classes):
        if w in index:
            out[index[w]] = per_class[c]
    return out
