"""``train(cfg)`` and ``evaluate(cfg)``: the recipe of a run, from config to run folder.

The steps live beside it: the checks before any work (:mod:`~topotorch.pipeline.checks`),
the dataset and the fit (:mod:`~topotorch.pipeline.build`), what a run writes and logs
(:mod:`~topotorch.pipeline.report`) and the folder's files (:mod:`~topotorch.pipeline.outputs`).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from topotorch.data.trajectories import DatasetSplits
from topotorch.errors import ConfigError
from topotorch.evaluation.driver import EvaluationResult, horizon_grid
from topotorch.evaluation.driver import evaluate as evaluate_models
from topotorch.pipeline.build import (
    build_data,
    cv_fold_splits,
    evaluation_data,
    fit_all,
    seed_everything,
)
from topotorch.pipeline.checks import (
    check_data,
    check_evaluation,
    check_evaluation_folder,
    check_inputs_kept,
    check_relative_inputs,
    check_run_settings,
    check_validation_split,
    completed_value,
    evaluation_folder,
    note_data,
)
from topotorch.pipeline.outputs import (
    MODEL_FILE,
    RunStatus,
    remove_partial_files,
    run_folder_lock,
    write_text,
)
from topotorch.pipeline.report import chosen_settings, model_record, report_run, write_provenance
from topotorch.pipeline.verdict import announce, read_metrics, verdict_line
from topotorch.predictor import load_bundle

log = logging.getLogger("topotorch")


def train(cfg: DictConfig, output_dir=None) -> float:
    """Fit ours and the baselines (choosing on validation), score the test split once, write
    the run folder; with ``evaluation.cv_folds`` cross-validate instead."""
    out = output_folder(output_dir)
    check_relative_inputs(cfg)
    check_inputs_kept(cfg, out)
    with run_folder_lock(out):
        done = completed_value(out, cfg)
        return done if done is not None else _run(out, "train", lambda: _train_in(out, cfg))


def evaluate(cfg: DictConfig, output_dir=None) -> float:
    """Re-evaluate a saved run or model file, optionally on another dataset."""
    out = output_folder(output_dir)
    if (cfg.run_dir is None) == (cfg.model_path is None):
        raise ConfigError("give exactly one of run_dir=<run folder> or model_path=<model file>")
    check_relative_inputs(cfg)
    out = evaluation_folder(out)
    check_inputs_kept(cfg, out)
    with run_folder_lock(out):
        check_evaluation_folder(out)
        check_run_settings(cfg)
        path = Path(cfg.model_path) if cfg.model_path else Path(cfg.run_dir) / MODEL_FILE
        bundle = load_bundle(path)
        check_evaluation(cfg, bundle.model.n_steps_)
        if not bundle.baselines:
            raise ConfigError(f"{path} holds no baseline to compare against")
        return _run(out, "evaluate", lambda: _evaluate_in(out, cfg, bundle, path))


def _run(out: Path, kind: str, work) -> float:
    """``work()`` under the folder's status (a failure leaves no partial results),
    then the one-line verdict."""
    status = RunStatus(out)
    status.start(kind=kind)
    try:
        value, recorded = work()
    except BaseException as err:
        remove_partial_files(out)
        status.fail(f"{type(err).__name__}: {err}")
        raise
    status.finish(optimized_metric=value, **recorded)
    where = "written to" if kind == "evaluate" else "run folder"
    announce(verdict_line(read_metrics(out), out, where=where))
    return value


def _train_in(out: Path, cfg: DictConfig) -> tuple[float, dict]:
    write_text(out / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    t0 = time.perf_counter()
    check_run_settings(cfg)
    seed_everything(cfg.seed)
    data = build_data(cfg.dataset)
    log.info("dataset: %d train, %d validation, %d test, classes %s", len(data.train),
             len(data.val), len(data.test),
             {str(k): v for k, v in data.train.class_counts().items()})
    check_data(cfg, data)
    note_data(cfg, data)
    write_provenance(out, data)
    if cfg.evaluation.get("cv_folds"):
        value = _cross_validate(out, cfg, data)
        return value, {"fit_s": round(time.perf_counter() - t0, 2)}
    fitted = model, baselines = fit_all(cfg, data.train, data.val, _progress(cfg), out)
    fit_s = time.perf_counter() - t0
    log.info("fitted in %.1f s: %d components (ours); baselines %s", fit_s,
             model.lowlevel.n_components_, ", ".join(baselines) or "none")
    for part, choices in chosen_settings(fitted).items():
        log.info("chosen by %s: %s", part, choices)
    if cfg.save_model:
        model.save(out / MODEL_FILE, baselines=baselines, **model_record(cfg, data))
    return _evaluate_and_report(out, fitted, data, cfg), {"fit_s": round(fit_s, 2)}


def _evaluate_in(out: Path, cfg: DictConfig, bundle, path: Path) -> tuple[float, dict]:
    model = bundle.model
    data = evaluation_data(cfg, bundle, path)
    check_validation_split(cfg, len(data.val), len(data.train) + len(data.val))
    write_provenance(out, data)
    return _evaluate_and_report(out, (model, bundle.baselines), data, cfg,
                                extra={"model_path": str(path.resolve())}), {}


def _evaluate_and_report(out: Path, fitted, data: DatasetSplits, cfg: DictConfig,
                         extra: dict | None = None) -> float:
    """Score validation (what sweeps choose on), then test once; write; return the metric."""
    validation = None
    if len(data.val):
        validation = _evaluate_split(cfg, fitted, data.val)
    # false with no validation split was refused before the fit (check_validation_split)
    score_test = bool(cfg.evaluation.get("score_test", True))
    # a search's trials choose on validation and leave the test split unscored
    result = _evaluate_split(cfg, fitted, data.test) if score_test else validation
    info = {"splits": data.sizes, "cv_folds": None, **(extra or {})}
    return report_run(out, fitted, data, result, validation, cfg, info,
                      test_label="test" if score_test else None,
                      figures_data=None if score_test else data.val)


def _cross_validate(out: Path, cfg: DictConfig, data: DatasetSplits) -> float:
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
        last["fitted"] = fit_all(cfg, fold.train, fold.val, _progress(cfg), out / "folds" / str(i))
        return last["fitted"]

    def keep(fitted, i):
        if cfg.save_model:
            model, baselines = fitted
            model.save(out / "folds" / str(i) / MODEL_FILE, baselines=baselines,
                       **model_record(cfg, data, fold=i, n_folds=k))

    cv = cross_validate(folds, fit, lambda fitted, tracks: _evaluate_split(cfg, fitted, tracks),
                        keep)
    info = {"splits": {"train": sum(s["train"] for s in cv.sizes) // k,
                       "val": sum(s["val"] for s in cv.sizes) // k, "test": len(pool)},
            "cv_folds": k, "folds": cv.sizes,
            "models": f"folds/<i>/{MODEL_FILE}, one per fold" if cfg.save_model else None}
    by_id = {t: i for i, t in enumerate(pool.ids)}
    tested = pool.subset([by_id[t] for t in cv.test.ids])
    return report_run(out, last["fitted"], data, cv.test, cv.validation, cfg, info,
                      test_label=f"test, {k}-fold", figures_data=tested)


def _evaluate_split(cfg: DictConfig, fitted, tracks) -> EvaluationResult:
    model, baselines = fitted
    ev = cfg.evaluation
    t_obs = ev.get("t_obs")
    horizons = horizon_grid(tracks.n_steps, ev.step_fraction,
                            None if t_obs is None else list(t_obs))
    return evaluate_models(model, baselines, tracks, horizons, progress=_progress(cfg), k=ev.k,
                           protocol=ev.protocol, n_samples=int(ev.n_samples),
                           seed=int(cfg.seed), absolute=t_obs is not None,
                           topology=bool(ev.topology_metrics))


def output_folder(output_dir=None) -> Path:
    """``output_dir``, else the folder of the running Hydra job."""
    if output_dir is not None:
        return Path(output_dir)
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def _progress(cfg: DictConfig) -> bool:
    """Progress bars unless told otherwise or one of a sweep's jobs (they would interleave)."""
    if not cfg.evaluation.progress:
        return False
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode != RunMode.MULTIRUN
    except ValueError:  # no Hydra app running (compose API)
        return True
