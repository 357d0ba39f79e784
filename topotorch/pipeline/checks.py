"""The checks a run makes before any work: its settings against each other and against
the data (a ConfigError naming the key), and its folder against its inputs and results."""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml
from hydra.utils import get_object
from omegaconf import DictConfig, OmegaConf

from topotorch.data.splits import SplitSpec
from topotorch.data.trajectories import DatasetSplits
from topotorch.errors import ConfigError
from topotorch.evaluation.driver import PROTOCOLS, check_n_samples, horizon_grid
from topotorch.pipeline.build import _baseline_nodes, _validation_horizons
from topotorch.pipeline.outputs import (
    MODEL_FILE,
    STATUS_FILE,
    claim_run_folder,
    config_differences,
    is_completed,
    read_status,
)

log = logging.getLogger("topotorch")

# what a run writes at the top of its folder (and Hydra's record, its <job>.log aside):
# an input there would be replaced before, or while, the run reads it
RUN_OUTPUTS = ("config.yaml", STATUS_FILE, ".lock", "metrics.json", "metrics_by_horizon.csv",
               "provenance.json", MODEL_FILE, "horizon_metrics.png", "snapshots.png",
               "class_probabilities.png", ".hydra", "lightning", "folds", "evaluations")

# the config keys that name the files a run reads
DATASET_INPUTS = ("path", "paths", "scene", "root", "split.test_scene")


def check_split_overrides(overrides: Sequence[str]) -> None:
    """A ConfigError for a command-line override that names a split setting by its key
    from before the split was one node of the dataset config (``dataset.n_train=1000``,
    ``dataset.split=per_class``), naming the key it is now (``dataset.split.n_train``,
    ``dataset.split.method``): Hydra itself would only say the old key is not in the
    config. Checked before Hydra composes."""
    fields = {f.name for f in dataclasses.fields(SplitSpec)} - {"method"}
    for override in overrides:
        key, sep, value = override.partition("=")
        name = key.lstrip("~+")
        field = name.removeprefix("dataset.")
        if not sep or field == name:
            continue
        if field in fields:
            now = f"dataset.split.{field}"
        elif field == "split" and not value.lstrip().startswith("{"):  # not a whole node
            now = "dataset.split.method"
        else:
            continue
        raise ConfigError(f"{name} is now {now} (the split is one node of the dataset "
                          f"config): write {now}={value}")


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
    split = OmegaConf.select(cfg, "dataset.split", default=None) or {}
    key = "n_val" if split.get("n_val") is not None else "val_fraction"
    value = split.get(key)
    setting = f"dataset.split.{key}={value}" if value is not None else "the dataset's split"
    raise ConfigError(
        f"{setting} leaves the validation split empty (of {n_pool} training tracks), and "
        f"{' and '.join(readers)}: set dataset.split.val_fraction or dataset.split.n_val to "
        f"keep at least one validation track, or {' and '.join(others)}")

def check_data(cfg: DictConfig, data: DatasetSplits) -> None:
    """The settings that depend on the data (T, the split sizes), before any fit."""
    check_evaluation(cfg, data.train.n_steps)
    check_steps(cfg, data.train.n_steps)
    if not cfg.evaluation.get("cv_folds"):  # the folds carve their own: _cross_validate
        check_validation_split(cfg, len(data.val), len(data.train) + len(data.val))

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

def input_paths(cfg: DictConfig) -> list[tuple[str, str]]:
    """(key, path) of every file or folder the config names for a run to read: the
    dataset's recordings and scene, evaluate's model_path and run_dir."""
    found = []
    node = OmegaConf.select(cfg, "dataset", default=None, throw_on_missing=False)
    keys = [f"dataset.{k}" for k in DATASET_INPUTS if node is not None
            and OmegaConf.select(node, k, default=None, throw_on_missing=False) is not None]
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

def _holds_training_run(folder: Path) -> bool:
    status = read_status(folder)
    if status.get("kind"):
        return status["kind"] == "train"
    return (folder / MODEL_FILE).exists() or (folder / "config.yaml").exists()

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

def _stored_config_differences(out: Path, cfg: DictConfig) -> list[str]:
    """How ``cfg`` (resolved) differs from the config a completed run folder was made with."""
    try:
        stored = yaml.safe_load((out / "config.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return ["config.yaml: missing or unreadable"]
    return config_differences(stored, yaml.safe_load(OmegaConf.to_yaml(cfg, resolve=True)))


def completed_value(out: Path, cfg: DictConfig) -> float | None:
    """Under ``skip_completed``, the recorded metric of a run that completed in ``out`` with
    this very config (a resumed sweep keeps its results), else None; a completed run of
    another config is a ConfigError naming the differences."""
    if not cfg.skip_completed or not is_completed(out):
        return None
    diff = _stored_config_differences(out, cfg)
    if diff:
        more = f" (and {len(diff) - 5} more)" if len(diff) > 5 else ""
        raise ConfigError(
            f"run folder {out} holds a completed run of another config ({'; '.join(diff[:5])}"
            f"{more}): give this run another hydra.run.dir, or skip_completed=false to "
            "replace it"
        )
    log.info("skipping %s: it completed in an earlier invocation", out)
    return float(read_status(out).get("optimized_metric", float("nan")))
