"""``train(cfg)`` and ``evaluate(cfg)``: the only code that reads configuration."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from topotorch import plots
from topotorch.data.trajectories import DatasetSplits
from topotorch.errors import ConfigError
from topotorch.evaluation import HEADLINE_METRICS, EvaluationResult, horizon_grid
from topotorch.evaluation import evaluate as evaluate_models
from topotorch.pipeline.outputs import (
    RunStatus,
    is_completed,
    read_status,
    remove_partial_files,
    write_csv,
    write_json,
    write_text,
)
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor
from topotorch.topology.signature import partial_signatures

log = logging.getLogger("topotorch")

MODEL_FILE = "model.pt"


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


def _build_dataset(node) -> DatasetSplits:
    data = instantiate(node, _convert_="all")
    if not isinstance(data, DatasetSplits):
        raise ConfigError(f"dataset target {node.get('_target_')} returned "
                          f"{type(data).__name__}, expected DatasetSplits")
    return data


def _build_component(node, progress: bool):
    """Instantiate a component; neural ones show Lightning's progress bar unless quiet."""
    extra = {"enable_progress_bar": progress} if "enable_progress_bar" in node else {}
    return instantiate(node, _convert_="all", **extra)


def _build_baseline(cfg: DictConfig, lowlevel) -> NaivePredictor:
    """The paper's naive GMM with as many components as the fitted expert."""
    from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM

    if isinstance(lowlevel, ClassGMM) and cfg.baseline._target_.endswith("NaiveGMM"):
        expert = NaiveGMM.matching(lowlevel, random_state=cfg.seed)
    else:
        expert = instantiate(cfg.baseline, n_components=int(lowlevel.n_components_))
    return NaivePredictor(expert)


def _select(summary: dict, dotted: str) -> float:
    node = summary
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f"optimized_metric {dotted!r}: no {part!r} in metrics.json "
                              f"(have {sorted(node) if isinstance(node, dict) else node})")
        node = node[part]
    return float(node)


def _log_summary(summary: dict) -> None:
    for name in HEADLINE_METRICS:
        parts = []
        for key, value in summary["methods"]["ours"][name].items():
            naive = summary["methods"].get("naive", {}).get(name, {}).get(key)
            imp = summary["improvement"].get(name, {}).get(key)
            parts.append(f"{key}: {value:.3f}" + (f" vs {naive:.3f} ({100 * imp:+.1f}%)"
                                                  if naive is not None else ""))
        log.info("%s median, ours vs naive: %s", name.upper(), "; ".join(parts))


def write_results(out: Path, model, baseline, data: DatasetSplits, result: EvaluationResult,
                  cfg_eval, extra: dict | None = None) -> dict:
    """metrics.json, metrics_by_horizon.csv and the figures."""
    summary = result.summary()
    summary["n_train"], summary["n_test"] = len(data.train), len(data.test)
    summary["n_components"] = {"ours": int(model.lowlevel.n_components_),
                               "naive": int(baseline.expert.n_components_)}
    summary["n_classes"] = len(model.candidates_)
    summary.update(extra or {})
    write_json(out / "metrics.json", summary)
    write_csv(out / "metrics_by_horizon.csv", result.by_horizon())
    if cfg_eval.figures:
        _write_figures(out, model, baseline, data, result, cfg_eval)
    return summary


def _write_figures(out, model, baseline, data, result, cfg_eval) -> None:
    test = data.test
    name = test.scene.name or "scene"
    plots.plot_horizon_metrics(result, out / "horizon_metrics.png",
                               title=f"{name}: topology-informed vs naive GMM")
    i = int(cfg_eval.snapshot_index) % len(test)
    truth = test.trajectories[i]
    T = test.n_steps
    ts = [max(1, min(T, int(round(f * T)))) for f in cfg_eval.snapshot_fractions]
    Y = truth[None]
    mixtures = {"ours": [model.posterior(Y, t) for t in ts],
                "naive": [baseline.posterior(Y, t) for t in ts]}
    plots.plot_snapshots(test.scene, truth, mixtures, ts, out / "snapshots.png",
                         classes=model.candidates_, title=f"test trajectory {test.ids[i]}")
    partials = partial_signatures(truth, test.scene)
    probs = model.class_probs(partials)
    plots.plot_class_probabilities(probs, model.candidates_, out / "class_probabilities.png",
                                   truth=test.words[i])


def _evaluate_and_report(out: Path, model, baseline, data: DatasetSplits, cfg: DictConfig,
                         progress: bool, extra: dict | None = None) -> float:
    """Evaluate ours and the baseline on the test split, write the results, return the metric."""
    horizons = horizon_grid(data.test.n_steps, cfg.evaluation.step_fraction)
    result = evaluate_models(model, baseline, data.test, horizons, progress=progress,
                             k=cfg.evaluation.k)
    summary = write_results(out, model, baseline, data, result, cfg.evaluation, extra=extra)
    _log_summary(summary)
    return _select(summary, cfg.optimized_metric)


def train(cfg: DictConfig, output_dir=None) -> float:
    """Fit both levels and the baseline, evaluate on the test split, write the run folder."""
    out = _output_dir(output_dir)
    if cfg.skip_completed and is_completed(out):
        # a resumed sweep: this run finished before, keep its results
        log.info("skipping %s: it completed in an earlier invocation", out)
        return float(read_status(out).get("optimized_metric", float("nan")))
    out.mkdir(parents=True, exist_ok=True)
    status = RunStatus(out)
    status.start()
    write_text(out / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    try:
        t0 = time.perf_counter()
        _seed_everything(cfg.seed)
        data = _build_dataset(cfg.dataset)
        log.info("dataset: %d train, %d test, classes %s", len(data.train), len(data.test),
                 {str(k): v for k, v in data.train.class_counts().items()})
        progress = bool(cfg.evaluation.progress) and not _is_multirun()
        model = TopologyInformedPredictor(_build_component(cfg.highlevel, progress),
                                          _build_component(cfg.lowlevel, progress))
        model.fit(data.train)
        baseline = _build_baseline(cfg, model.lowlevel).fit(data.train)
        fit_s = time.perf_counter() - t0
        log.info("fitted in %.1f s: %d components (ours), %d (naive)", fit_s,
                 model.lowlevel.n_components_, baseline.expert.n_components_)
        if cfg.save_model:
            model.save(out / MODEL_FILE, baseline=baseline,
                       meta={"config": OmegaConf.to_container(cfg, resolve=True)})
        value = _evaluate_and_report(out, model, baseline, data, cfg, progress)
    except BaseException as err:
        remove_partial_files(out)
        status.fail(f"{type(err).__name__}: {err}")
        raise
    status.finish(optimized_metric=value, fit_s=round(fit_s, 2))
    log.info("run folder: %s", out)
    return value


def evaluate(cfg: DictConfig, output_dir=None) -> float:
    """Re-evaluate a saved run or model file, optionally on another dataset."""
    out = _output_dir(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    if (cfg.run_dir is None) == (cfg.model_path is None):
        raise ConfigError("give exactly one of run_dir=<run folder> or model_path=<model file>")
    path = Path(cfg.model_path) if cfg.model_path else Path(cfg.run_dir) / MODEL_FILE
    model = TopologyInformedPredictor.load(path)
    if model.baseline is None:
        raise ConfigError(f"{path} holds no naive baseline to compare against")
    status = RunStatus(out)
    status.start()
    try:
        node = cfg.dataset
        if node is None:
            trained = model.meta.get("config", {})
            if "dataset" not in trained:
                raise ConfigError(f"{path} does not record its dataset: pass dataset=<name>")
            node = OmegaConf.create(trained["dataset"])
            _seed_everything(int(trained.get("seed", cfg.seed)))
        else:
            _seed_everything(cfg.seed)
        data = _build_dataset(node)
        progress = bool(cfg.evaluation.progress) and not _is_multirun()
        value = _evaluate_and_report(out, model, model.baseline, data, cfg, progress,
                                     extra={"model_path": str(path.resolve())})
    except BaseException as err:
        remove_partial_files(out)
        status.fail(f"{type(err).__name__}: {err}")
        raise
    status.finish(optimized_metric=value)
    return value


