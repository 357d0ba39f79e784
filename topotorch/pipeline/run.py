"""``train(cfg)`` and ``evaluate(cfg)``: the only code that reads configuration."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import yaml
from hydra.errors import InstantiationException
from hydra.utils import get_object, instantiate
from omegaconf import DictConfig, OmegaConf

from topotorch import plots
from topotorch.data.splits import config_arguments
from topotorch.data.trajectories import DatasetSplits
from topotorch.errors import ConfigError, ModelFileError, TopotorchError
from topotorch.evaluation.driver import (
    HEADLINE_METRICS,
    PROTOCOLS,
    EvaluationResult,
    check_n_samples,
    horizon_grid,
    method_name,
)
from topotorch.evaluation.driver import evaluate as evaluate_models
from topotorch.evaluation.signature_metrics import FLOOR_PROBABILITY
from topotorch.evaluation.stats import (
    MeanDifference,
    PairedComparison,
    format_comparison,
    format_mean_difference,
    format_number,
)
from topotorch.lowlevel.selection import ExpertChoice, one_standard_error_choice
from topotorch.pipeline.outputs import (
    STATUS_FILE,
    RunStatus,
    claim_run_folder,
    config_differences,
    is_completed,
    read_status,
    remove_partial_files,
    run_folder_lock,
    write_csv,
    write_json,
    write_text,
)
from topotorch.pipeline.schema import recorded_dataset
from topotorch.pipeline.verdict import announce, read_metrics, verdict_line
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor, load_bundle
from topotorch.provenance import environment
from topotorch.topology.signature import partial_signatures

log = logging.getLogger("topotorch")

MODEL_FILE = "model.pt"
# what a run writes at the top of its folder (and Hydra's record, its <job>.log aside):
# an input there would be replaced before, or while, the run reads it
RUN_OUTPUTS = ("config.yaml", STATUS_FILE, ".lock", "metrics.json", "metrics_by_horizon.csv",
               "provenance.json", MODEL_FILE, "horizon_metrics.png", "snapshots.png",
               "class_probabilities.png", ".hydra", "lightning", "folds", "evaluations")
# the config keys that name the files a run reads
DATASET_INPUTS = ("path", "paths", "scene", "root", "test_scene")
# the horizon figure and the per-horizon CIs of metrics_by_horizon.csv
FIGURE_METRICS = (*HEADLINE_METRICS, "obstacle_cut", "class_accuracy")


def _output_dir(output_dir) -> Path:
    if output_dir is not None:
        return Path(output_dir)
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def _is_multirun() -> bool:
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except ValueError:  # no Hydra app running (compose API)
        return False


def _seed_everything(seed: int) -> None:
    import lightning

    lightning.seed_everything(seed, workers=True, verbose=False)


def build_data(node) -> DatasetSplits:
    """The dataset of a ``dataset`` config node; a topotorch error raised while building
    it arrives as itself (one line), not wrapped in Hydra's "Error in call to target".
    The node's flat split keys (``split``, ``n_train``, ...) reach the factory as its one
    SplitSpec (:func:`topotorch.data.splits.config_arguments`)."""
    try:
        make = instantiate(node, _convert_="all", _partial_=True)
    except InstantiationException as err:
        if isinstance(err.__cause__, TopotorchError):
            raise err.__cause__ from None
        raise
    data = make.func(*make.args, **config_arguments(make.func, make.keywords))
    return _splits(data, node.get("_target_"))


def _splits(data, target) -> DatasetSplits:
    if not isinstance(data, DatasetSplits):
        raise ConfigError(f"dataset target {getattr(target, '__name__', target)} returned "
                          f"{type(data).__name__}, expected DatasetSplits")
    return data


def _build_component(node, progress: bool, log_dir: Path | None = None, **kwargs):
    """Instantiate a component; neural ones show Lightning's progress bar unless quiet and
    log their training curves under ``log_dir`` (the run's ``lightning/``) unless told
    otherwise."""
    extra = {"enable_progress_bar": progress} if "enable_progress_bar" in node else {}
    extra.update(kwargs)
    if "log_dir" in node and node.get("log_dir") is None and log_dir is not None:
        extra["log_dir"] = str(log_dir)
    return instantiate(node, _convert_="all", **extra)


def _baseline_nodes(cfg: DictConfig) -> dict:
    """name -> config node of every baseline (``baseline`` is a mapping of them)."""
    node = cfg.get("baseline")
    if node is None:
        return {}
    if "_target_" in node:  # a single baseline node (configs written before the list)
        return {"naive": node}
    return {str(name): sub for name, sub in node.items() if sub is not None}


def _fit_baselines(cfg: DictConfig, lowlevel, train_set, val_set,
                   log_dir: Path | None = None) -> dict[str, NaivePredictor]:
    """Every baseline, fitted on ``train_set`` and choosing on ``val_set``. A baseline of
    the class of the expert's naive twin (``naive_twin``: a GMM expert's naive GMM) is that
    twin, fitted already where the expert holds that very fit; another naive mixture gets
    as many components as the fitted expert."""
    horizons = _validation_horizons(cfg)
    out = {}
    for name, node in _baseline_nodes(cfg).items():
        target = str(node.get("_target_", ""))
        twin = (lowlevel.naive_twin(random_state=cfg.seed) if hasattr(lowlevel, "naive_twin")
                else None)
        if twin is not None and type(twin) is get_object(target):
            if hasattr(twin, "n_steps_"):  # fitted: the expert's own fit of it
                out[name] = NaivePredictor.from_fitted(twin, train_set,
                                                       validation_horizons=horizons)
                continue
            expert = twin
        elif target.endswith("NaiveMDN"):  # ours' total budget, in one class
            from topotorch.lowlevel.mdn import ConditionalMDN, NaiveMDN

            expert = NaiveMDN.matching(lowlevel, log_dir=None if log_dir is None else
                                       str(log_dir)) \
                if isinstance(lowlevel, ConditionalMDN) else _build_component(
                    node, False, log_dir, n_components=int(lowlevel.n_components_))
        else:
            expert = instantiate(node, _convert_="all")
            if "n_components" in expert.get_params():  # a naive mixture: ours' budget
                expert.set_params(n_components=int(lowlevel.n_components_))
        out[name] = NaivePredictor(expert, validation_horizons=horizons).fit(train_set, val_set)
    return out


def _select(summary: dict, dotted: str) -> float:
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


def _log_summary(summary: dict, split: str) -> None:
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
    _log_class_loss(summary, split)
    if summary.get("protocol") == "future":
        _log_means(summary, split)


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
               "min_fde_n": "minFDE_{n} (per agent)"}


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


def _fit_all(cfg: DictConfig, train_set, val_set, progress: bool, out: Path | None = None):
    """Ours and every baseline, fitted on ``train_set``, choosing on ``val_set``; the neural
    models' training curves go to ``<out>/lightning/``."""
    log_dir = None if out is None else out / "lightning"
    horizons = _validation_horizons(cfg)
    low = _build_component(cfg.lowlevel, progress, log_dir)
    if isinstance(low, ExpertChoice):
        low._validate_params()
    experts = dict(low.candidates) if isinstance(low, ExpertChoice) else {None: low}
    fitted = {}
    for name, expert in experts.items():
        fitted[name] = TopologyInformedPredictor(
            _build_component(cfg.highlevel, progress, log_dir), expert,
            validation_horizons=horizons).fit(train_set, val_set)
    model = _choose_expert(fitted, val_set)
    return model, _fit_baselines(cfg, model.lowlevel, train_set, val_set, log_dir)


def _validation_horizons(cfg: DictConfig) -> list[int] | None:
    """The observed counts every choice on validation is scored at, for ours and the
    baselines alike: the protocol's ``evaluation.t_obs`` under the future protocol, else
    None (25, 50 and 75% of T)."""
    t_obs = cfg.evaluation.get("t_obs")
    future = cfg.evaluation.get("protocol") == "future" and t_obs is not None
    return [int(t) for t in t_obs] if future else None


def _choose_expert(fitted: dict, val_set) -> TopologyInformedPredictor:
    """``lowlevel=auto``: the fitted model that predicts the validation tracks best (one-SE
    rule, ties to the earlier candidate); its expert records the choice in ``candidate_``
    and ``candidate_scores_``. A single expert is returned as it is."""
    if list(fitted) == [None]:
        return fitted[None]
    names = list(fitted)
    if val_set is None or len(val_set) == 0:
        log.info("lowlevel=auto: no validation tracks to choose the expert on; keeping %s",
                 names[0])
        chosen, scores = names[0], {}
    else:
        per_track = {n: m.prediction_scores(val_set) for n, m in fitted.items()}
        chosen, scores = one_standard_error_choice(per_track, lambda n: -names.index(n))
        best = max(scores, key=scores.get)
        log.info("lowlevel=auto: expert %s chosen by prediction on %d validation tracks "
                 "(nats per coordinate: %s; best %s, %+.4g over the choice; one-SE rule)",
                 chosen, len(val_set), ", ".join(f"{n}: {v:.4f}" for n, v in scores.items()),
                 best, scores[best] - scores[chosen])
    model = fitted[chosen]
    model.lowlevel.candidate_ = chosen
    model.lowlevel.candidate_scores_ = scores
    return model


def _evaluate_split(cfg: DictConfig, fitted, tracks, progress: bool) -> EvaluationResult:
    model, baselines = fitted
    ev = cfg.evaluation
    t_obs = ev.get("t_obs")
    horizons = horizon_grid(tracks.n_steps, ev.step_fraction,
                            None if t_obs is None else list(t_obs))
    return evaluate_models(model, baselines, tracks, horizons, progress=progress, k=ev.k,
                           protocol=ev.protocol, n_samples=int(ev.n_samples),
                           seed=int(cfg.seed), absolute=t_obs is not None,
                           topology=bool(ev.topology_metrics))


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


def _model_meta(cfg: DictConfig, **extra) -> dict:
    return {"config": OmegaConf.to_container(cfg, resolve=True), **extra}


def _time_base(cfg: DictConfig, data: DatasetSplits | None = None) -> dict:
    """The model file's own record of how tracks were put on T steps: the dataset's own
    (``info["time_base"]``, ``info["dt"]``: ETH/UCY windows are every 1 / fps s), else
    the config's."""
    info = data.info if data is not None else {}
    base = str(info.get("time_base") or cfg.dataset.get("time_base", "normalized"))
    dt = (info.get("dt") or cfg.dataset.get("dt")) if base == "fixed_rate" else None
    return {"time_base": base, "dt": None if dt is None else float(dt)}


def note_data(cfg: DictConfig, data: DatasetSplits) -> None:
    """What a run on ``data`` should know before fitting, logged: a scene without
    obstacles (topology inert), a dataset whose observed length the evaluation's
    ``t_obs`` does not score at, windows that cross-validation folds would split."""
    if data.scene.n_obstacles == 0:
        log.warning("the scene %r has no obstacles: every track has the empty signature (), "
                    "one class, so topology is inert here (ours is one GMM of the naive GMM's "
                    "kind; give dataset.scene a scene YAML with obstacles to use it)",
                    data.scene.name)
    t_data = data.info.get("t_obs")
    t_obs = cfg.evaluation.get("t_obs")
    if t_data is not None and (t_obs is None or int(t_data) not in [int(t) for t in t_obs]):
        log.warning("the dataset's windows observe %d points (dataset.obs_len) but the "
                    "evaluation scores at %s: set evaluation.t_obs=[%d] (experiment="
                    "eth_ucy_8_12 does)", int(t_data),
                    "the paper's fractions of T" if t_obs is None else f"t_obs={list(t_obs)}",
                    int(t_data))
    if cfg.evaluation.get("cv_folds") and data.train.groups is not None:
        log.warning("evaluation.cv_folds deals tracks into folds by class, not by group: the "
                    "overlapping windows of one pedestrian land in several folds (train on "
                    "one, test on another); use the dataset's own split instead")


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


def _evaluate_and_report(out: Path, fitted, data: DatasetSplits, cfg: DictConfig,
                         progress: bool, extra: dict | None = None) -> float:
    """Score validation (what sweeps choose on), then test once; write; return the metric."""
    validation = None
    if len(data.val):
        validation = _evaluate_split(cfg, fitted, data.val, progress)
    # false with no validation split was refused before the fit (check_validation_split)
    score_test = bool(cfg.evaluation.get("score_test", True))
    # a search's trials choose on validation and leave the test split unscored
    result = _evaluate_split(cfg, fitted, data.test, progress) if score_test else validation
    info = {"splits": data.sizes, "cv_folds": None, **(extra or {})}
    summary = write_results(out, fitted, data, result, cfg.evaluation, validation,
                            seed=int(cfg.seed), extra=info,
                            figures_data=None if score_test else data.val)
    if "validation" in summary:
        _log_summary(summary["validation"], "validation")
    if score_test:
        _log_summary(summary, "test")
    return _select(summary, cfg.optimized_metric)


def cv_fold_splits(cfg: DictConfig, data) -> list[DatasetSplits]:
    """The ``evaluation.cv_folds`` folds a run splits ``data`` (a DatasetSplits, whose
    pooled tracks are split, or those pooled tracks) into; fold ``i``'s model is
    ``folds/<i>/model.pt`` of the run folder."""
    from topotorch.data.splits import fold_splits

    ds = cfg.dataset
    return fold_splits(data, int(cfg.evaluation.cv_folds),
                       val_fraction=float(ds.get("val_fraction", 0.1)),
                       n_val=ds.get("n_val"), seed=int(cfg.seed))


def _cross_validate(out: Path, cfg: DictConfig, data: DatasetSplits, progress: bool) -> float:
    """``evaluation.cv_folds=K``: K stratified folds; every track tested exactly once.

    Each fold's model is kept, in ``folds/<i>/model.pt``.
    """
    from topotorch.evaluation.crossval import cross_validate

    k = int(cfg.evaluation.cv_folds)
    pool = data.pooled()
    folds = cv_fold_splits(cfg, pool)
    check_validation_split(cfg, sum(len(f.val) for f in folds), len(pool), cross_validated=True)
    last = {}

    def fit(fold, i):
        fitted = _fit_all(cfg, fold.train, fold.val, progress, out / "folds" / str(i))
        last["fitted"] = fitted
        return fitted

    def keep(fitted, i):
        if cfg.save_model:
            model, baselines = fitted
            model.save(out / "folds" / str(i) / MODEL_FILE, baselines=baselines,
                       meta=_model_meta(cfg, fold=i, n_folds=k), **_time_base(cfg, data))

    cv = cross_validate(folds, fit, lambda fitted, tracks: _evaluate_split(
        cfg, fitted, tracks, progress), keep)
    info = {"splits": {"train": sum(s["train"] for s in cv.sizes) // k,
                       "val": sum(s["val"] for s in cv.sizes) // k, "test": len(pool)},
            "cv_folds": k, "folds": cv.sizes,
            "models": f"folds/<i>/{MODEL_FILE}, one per fold" if cfg.save_model else None}
    by_id = {t: i for i, t in enumerate(pool.ids)}
    tested = pool.subset([by_id[t] for t in cv.test.ids])
    summary = write_results(out, last["fitted"], data, cv.test, cfg.evaluation, cv.validation,
                            seed=int(cfg.seed), extra=info, figures_data=tested)
    if "validation" in summary:
        _log_summary(summary["validation"], "validation")
    _log_summary(summary, f"test, {k}-fold")
    return _select(summary, cfg.optimized_metric)


def check_run_settings(cfg: DictConfig) -> None:
    """The run-level settings, checked before any work; a ConfigError names the key."""
    seed = cfg.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise ConfigError(f"seed must be an integer in [0, 2**32 - 1], got {seed!r}")
    ev = cfg.evaluation
    if ev.protocol not in PROTOCOLS:
        raise ConfigError(f"evaluation.protocol must be one of {PROTOCOLS}, "
                          f"got {ev.protocol!r}")
    if int(ev.k) < 1:
        raise ConfigError(f"evaluation.k (minADE_k over the top k components) must be >= 1, "
                          f"got {ev.k}")
    _check_evaluation_numbers(ev)
    fractions = list(ev.get("snapshot_fractions") or [])
    if ev.get("figures", True) and (not fractions or not all(0 < float(f) <= 1
                                                             for f in fractions)):
        raise ConfigError("evaluation.snapshot_fractions must be a non-empty list of fractions "
                          f"of T in (0, 1] (or evaluation.figures=false), got {fractions}")


def _is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _check_evaluation_numbers(ev) -> None:
    """The horizons, samples, resamples and folds of ``evaluation``: ConfigError naming the
    key (``t_obs`` against T waits for the data: :func:`check_horizons`)."""
    step = ev.get("step_fraction", 0.05)
    if isinstance(step, bool) or not isinstance(step, (int, float)) or not 0 < step <= 1:
        raise ConfigError(f"evaluation.step_fraction (horizons at every step_fraction of T) "
                          f"must be in (0, 1], got {step!r}")
    t_obs = ev.get("t_obs")
    if t_obs is not None:
        counts = list(t_obs) if OmegaConf.is_list(t_obs) or isinstance(t_obs, (list, tuple)) \
            else [t_obs]
        if not counts or not all(_is_integer(t) and t >= 1 for t in counts):
            raise ConfigError("evaluation.t_obs must be null or a non-empty list of observed "
                              f"point counts >= 1, got {counts}")
    for key, low in (("n_samples", 0), ("n_resamples", 1)):
        value = ev.get(key)
        if not _is_integer(value) or value < low:
            raise ConfigError(f"evaluation.{key} must be an integer >= {low}, got {value!r}")
    folds = ev.get("cv_folds")
    if folds is not None and (not _is_integer(folds) or folds < 2):
        raise ConfigError(f"evaluation.cv_folds must be null or an integer >= 2, got {folds!r}")


def check_evaluation(cfg: DictConfig, n_steps: int) -> None:
    """The evaluation's horizons and samples against the data's T, before any fit (a
    ConfigError naming the key)."""
    t_obs = cfg.evaluation.get("t_obs")
    horizon_grid(int(n_steps), cfg.evaluation.step_fraction,
                 None if t_obs is None else list(t_obs))
    validation = _validation_horizons(cfg)
    if validation is not None and max(validation) >= n_steps:
        # what the fit's choices score on validation (TopologyInformedPredictor), and
        # what the test scores: the steps after t_obs, of which t = T leaves none
        raise ConfigError(f"evaluation.t_obs must lie in [1, T-1={n_steps - 1}] under "
                          "evaluation.protocol=future (it scores the steps after t_obs), got "
                          f"{validation}")
    check_n_samples(int(cfg.evaluation.n_samples), int(n_steps))


def _steps_setting(node, n_steps: int) -> str:
    """The dataset key(s) that set T, with its value, for a message."""
    if node is not None and "n_steps" in node:
        return f"dataset.n_steps={n_steps}"
    if node is not None and "obs_len" in node and "pred_len" in node:
        return f"dataset.obs_len + dataset.pred_len = {n_steps}"
    return f"the dataset's T={n_steps}"


def _targets(value, key: str):
    """(dotted key, ``_target_``) of every component a plain config value names
    (``lowlevel=auto``: its candidates)."""
    if isinstance(value, dict):
        if isinstance(value.get("_target_"), str):
            yield key, value["_target_"]
        for k, v in value.items():
            yield from _targets(v, f"{key}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _targets(v, f"{key}[{i}]")


def check_steps(cfg: DictConfig, n_steps: int) -> None:
    """T against the fewest points per track that each configured expert fits on (its
    ``min_steps``), before any fit: a ConfigError naming the dataset key."""
    parts = {"lowlevel": cfg.lowlevel,
             **{f"baseline.{name}": node for name, node in _baseline_nodes(cfg).items()}}
    for key, node in parts.items():
        for where, target in _targets(OmegaConf.to_container(node, resolve=True), key):
            try:
                need = getattr(get_object(target), "min_steps", None)
            except (ImportError, AttributeError, ValueError):
                continue  # not importable: instantiating it says so
            if isinstance(need, int) and n_steps < need:
                raise ConfigError(
                    f"{_steps_setting(cfg.get('dataset'), n_steps)}: {where} "
                    f"({target.rsplit('.', 1)[-1]}) fits on tracks of at least {need} points")


def check_validation_split(cfg: DictConfig, n_val: int, n_pool: int,
                           cross_validated: bool = False) -> None:
    """An empty validation split against what reads it (``optimized_metric`` under
    ``validation.``, ``evaluation.score_test=false`` outside cross-validation), before
    any fit: a ConfigError naming the dataset key that sized it. ``n_pool``: the tracks
    it was taken from."""
    if n_val:
        return
    metric = str(cfg.get("optimized_metric") or "")
    readers, others = [], []
    if metric.split(".")[0] == "validation":
        readers.append(f"optimized_metric={metric!r} is read on it")
        others.append("an optimized_metric outside validation")
    if not cross_validated and not bool(cfg.evaluation.get("score_test", True)):
        readers.append("evaluation.score_test=false scores it only")
        others.append("evaluation.score_test=true")
    if not readers:
        return
    node = cfg.get("dataset")
    key = "n_val" if node is not None and node.get("n_val") is not None else "val_fraction"
    value = node.get(key) if node is not None and key in node else None
    setting = f"dataset.{key}={value}" if value is not None else "the dataset's split"
    raise ConfigError(
        f"{setting} leaves the validation split empty (of {n_pool} training tracks), and "
        f"{' and '.join(readers)}: set dataset.val_fraction or dataset.n_val to keep at least "
        f"one validation track, or {' and '.join(others)}")


def check_data(cfg: DictConfig, data: DatasetSplits) -> None:
    """The settings that depend on the data (T, the split sizes), before any fit."""
    check_evaluation(cfg, data.train.n_steps)
    check_steps(cfg, data.train.n_steps)
    if not cfg.evaluation.get("cv_folds"):  # the folds carve their own: _cross_validate
        check_validation_split(cfg, len(data.val), len(data.train) + len(data.val))


def input_paths(cfg: DictConfig) -> list[tuple[str, str]]:
    """(key, path) of every file or folder the config names for a run to read: the
    dataset's recordings and scene, evaluate's model_path and run_dir."""
    found = []
    node = OmegaConf.select(cfg, "dataset", default=None, throw_on_missing=False)
    keys = [f"dataset.{k}" for k in DATASET_INPUTS if node is not None and k in node]
    for key in [*keys, "model_path", "run_dir"]:
        value = OmegaConf.select(cfg, key, default=None, throw_on_missing=False,
                                 throw_on_resolution_failure=False)
        many = OmegaConf.is_list(value) or isinstance(value, (list, tuple))
        found += [(key, v) for v in (value if many else [value]) if isinstance(v, str) and v]
    return found


def check_inputs_kept(cfg: DictConfig, out: Path) -> None:
    """A ConfigError naming the key when one of the run's outputs in ``out`` would replace
    a file the run reads (``hydra.run.dir=X dataset.scene=X/config.yaml``)."""
    folder = Path(out).resolve()
    for key, value in input_paths(cfg):
        path = Path(value).resolve()  # through a symbolic link: the output replaces its target
        if folder not in path.parents:
            continue
        top = path.relative_to(folder).parts[0]
        if top in RUN_OUTPUTS or top.endswith(".log"):
            raise ConfigError(f"{key}={value} is in the run folder {out}, where the run writes "
                              f"its own {top}: it would be replaced before it is read; move "
                              "it, or give the run another hydra.run.dir")


def check_relative_inputs(cfg: DictConfig) -> None:
    """With ``hydra.job.chdir=true`` a run works in its own folder: a relative input path
    that exists from the folder the command was started in, but not from there, is a
    ConfigError saying so (not the reader's "no such file" for a file that exists)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        hydra_cfg = HydraConfig.get()
    except ValueError:  # no Hydra app running (compose API)
        return
    launched = Path(hydra_cfg.runtime.cwd)
    if not hydra_cfg.job.get("chdir") or Path.cwd() == launched:
        return
    for key, value in input_paths(cfg):
        path = Path(value)
        if not path.is_absolute() and not path.exists() and (launched / path).exists():
            raise ConfigError(f"{key}={value}: hydra.job.chdir=true runs the job in {Path.cwd()}, "
                              f"where this relative path does not exist (it does in {launched}, "
                              "where the command started): give an absolute path, or leave "
                              "hydra.job.chdir=false")


def evaluation_folder(out: Path) -> Path:
    """Where an evaluation into ``out`` writes: ``out``, or, when ``out`` holds a training
    run, a new ``out/evaluations/<time>/`` (a training run's results are never replaced)."""
    if not _holds_training_run(out):
        return out
    new = out / "evaluations" / time.strftime("%Y-%m-%d_%H-%M-%S")
    log.info("%s holds a training run; writing this evaluation to %s", out, new)
    return new


def check_evaluation_folder(out: Path) -> None:
    """A ConfigError when ``out`` already holds an evaluation's results: a second
    evaluation into it would replace them (train.py refuses such a folder too)."""
    if (out / "metrics.json").exists():
        raise ConfigError(f"run folder {out} already holds the results of an evaluation "
                          "(metrics.json): give this evaluation another hydra.run.dir")


def prepare_run_folder(config: DictConfig, command: str) -> Path | None:
    """Before Hydra writes its record into ``hydra.run.dir`` (``config`` with its ``hydra``
    node): pin the folder (an evaluation into a training run's folder goes to its own
    ``evaluations/<time>/``), refuse one whose outputs would replace an input or, for an
    evaluation, that holds results, and take its lock, so that a run refused because
    another one holds the folder has written nothing into it. Returns the folder (None
    when ``hydra.run.dir`` cannot be resolved: Hydra reports that)."""
    from omegaconf import open_dict, read_write

    found = OmegaConf.select(config, "hydra.run.dir", throw_on_resolution_failure=False)
    if found is None:  # Hydra reports a folder it cannot name
        return None
    folder = Path(str(found))
    if command == "evaluate":
        folder = evaluation_folder(folder)
        check_evaluation_folder(folder)
    check_inputs_kept(config, folder)
    claim_run_folder(folder)
    with read_write(config.hydra.run), open_dict(config.hydra.run):
        config.hydra.run.dir = str(folder)  # the folder claimed, whatever ${now:} says later
    return folder


def train(cfg: DictConfig, output_dir=None) -> float:
    """Fit ours and the baselines (choosing on validation), score the test split once, write
    the run folder; with ``evaluation.cv_folds`` cross-validate instead."""
    out = _output_dir(output_dir)
    check_relative_inputs(cfg)
    check_inputs_kept(cfg, out)
    with run_folder_lock(out):
        return _train_in(out, cfg)


def _stored_config_differences(out: Path, cfg: DictConfig) -> list[str]:
    """How ``cfg`` (resolved) differs from the config a completed run folder was made with."""
    try:
        stored = yaml.safe_load((out / "config.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return ["config.yaml: missing or unreadable"]
    return config_differences(stored, yaml.safe_load(OmegaConf.to_yaml(cfg, resolve=True)))


def _train_in(out: Path, cfg: DictConfig) -> float:
    if cfg.skip_completed and is_completed(out):
        diff = _stored_config_differences(out, cfg)
        if not diff:
            # a resumed sweep: this run finished before with this config, keep its results
            log.info("skipping %s: it completed in an earlier invocation", out)
            return float(read_status(out).get("optimized_metric", float("nan")))
        more = f" (and {len(diff) - 5} more)" if len(diff) > 5 else ""
        raise ConfigError(
            f"run folder {out} holds a completed run of another config ({'; '.join(diff[:5])}"
            f"{more}): give this run another hydra.run.dir, or skip_completed=false to "
            "replace it"
        )
    status = RunStatus(out)
    status.start(kind="train")
    write_text(out / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    try:
        t0 = time.perf_counter()
        check_run_settings(cfg)
        _seed_everything(cfg.seed)
        data = build_data(cfg.dataset)
        log.info("dataset: %d train, %d validation, %d test, classes %s", len(data.train),
                 len(data.val), len(data.test),
                 {str(k): v for k, v in data.train.class_counts().items()})
        check_data(cfg, data)
        note_data(cfg, data)
        write_provenance(out, data)
        progress = bool(cfg.evaluation.progress) and not _is_multirun()
        if cfg.evaluation.get("cv_folds"):
            value = _cross_validate(out, cfg, data, progress)
            fit_s = time.perf_counter() - t0
        else:
            fitted = _fit_all(cfg, data.train, data.val, progress, out)
            model, baselines = fitted
            fit_s = time.perf_counter() - t0
            log.info("fitted in %.1f s: %d components (ours); baselines %s", fit_s,
                     model.lowlevel.n_components_, ", ".join(baselines) or "none")
            for part, choices in chosen_settings(fitted).items():
                log.info("chosen by %s: %s", part, choices)
            if cfg.save_model:
                model.save(out / MODEL_FILE, baselines=baselines, meta=_model_meta(cfg),
                           **_time_base(cfg, data))
            value = _evaluate_and_report(out, fitted, data, cfg, progress)
    except BaseException as err:
        remove_partial_files(out)
        status.fail(f"{type(err).__name__}: {err}")
        raise
    status.finish(optimized_metric=value, fit_s=round(fit_s, 2))
    announce(verdict_line(read_metrics(out), out))
    return value


def evaluate(cfg: DictConfig, output_dir=None) -> float:
    """Re-evaluate a saved run or model file, optionally on another dataset."""
    out = _output_dir(output_dir)
    if (cfg.run_dir is None) == (cfg.model_path is None):
        raise ConfigError("give exactly one of run_dir=<run folder> or model_path=<model file>")
    check_relative_inputs(cfg)
    out = evaluation_folder(out)
    check_inputs_kept(cfg, out)
    with run_folder_lock(out):
        check_evaluation_folder(out)
        return _evaluate_in(out, cfg)


def _holds_training_run(folder: Path) -> bool:
    status = read_status(folder)
    if status.get("kind"):
        return status["kind"] == "train"
    return (folder / MODEL_FILE).exists() or (folder / "config.yaml").exists()


def _evaluate_in(out: Path, cfg: DictConfig) -> float:
    check_run_settings(cfg)
    path = Path(cfg.model_path) if cfg.model_path else Path(cfg.run_dir) / MODEL_FILE
    bundle = load_bundle(path)
    model = bundle.model
    check_evaluation(cfg, model.n_steps_)
    if not bundle.baselines:
        raise ConfigError(f"{path} holds no baseline to compare against")
    status = RunStatus(out)
    status.start(kind="evaluate")
    try:
        node = cfg.dataset
        if node is None:
            # the file's record is data: its factory is looked up in an allowlist and
            # called with checked arguments, never instantiated by name
            trained = bundle.meta.get("config", {}) if isinstance(bundle.meta, dict) else None
            if not isinstance(trained, dict) or "dataset" not in trained:
                raise ConfigError(f"{path} does not record its dataset: pass dataset=<name>")
            factory, kwargs = recorded_dataset(trained["dataset"], str(path))
            seed = trained.get("seed", cfg.seed)
            if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
                raise ModelFileError(f"{path}: meta.config.seed must be an integer in "
                                     f"[0, 2**32 - 1], got {seed!r}")
            _seed_everything(seed)
        else:
            _seed_everything(cfg.seed)
            if "n_steps" in node and int(node.n_steps) != int(model.n_steps_):
                # the model predicts T points: a dataset of another T cannot be scored
                log.info("dataset.n_steps=%s differs from the model's T=%d: using T=%d",
                         node.n_steps, model.n_steps_, model.n_steps_)
                node = OmegaConf.merge(node, {"n_steps": int(model.n_steps_)})
        data = build_data(node) if node is not None else _splits(factory(**kwargs), factory)
        check_validation_split(cfg, len(data.val), len(data.train) + len(data.val))
        write_provenance(out, data)
        progress = bool(cfg.evaluation.progress) and not _is_multirun()
        value = _evaluate_and_report(out, (model, bundle.baselines), data, cfg, progress,
                                     extra={"model_path": str(path.resolve())})
    except BaseException as err:
        remove_partial_files(out)
        status.fail(f"{type(err).__name__}: {err}")
        raise
    status.finish(optimized_metric=value)
    announce(verdict_line(read_metrics(out), out, where="written to"))
    return value
