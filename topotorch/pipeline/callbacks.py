"""Hydra callbacks: the output folder's check, the sweep summary, and the best trial of a
hyperparameter search."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from topotorch.errors import ConfigError, DataError, TopotorchError
from topotorch.pipeline.aggregate import aggregate
from topotorch.pipeline.outputs import release_run_folder, write_text

log = logging.getLogger("topotorch")

# groups whose choice the best trial's experiment file pins
PINNED_GROUPS = ("dataset", "highlevel", "lowlevel", "trainer")


def check_output_folder(folder: str | os.PathLike, key: str = "hydra.run.dir") -> None:
    """ConfigError naming ``key`` when ``folder`` (or a folder above it) is an existing file:
    Hydra would fail to create it with a raw FileExistsError."""
    path = Path(folder)
    for place in (path, *path.parents):
        if place.exists():
            if not place.is_dir():
                what = ("is a file, not a folder" if place == path
                        else f"cannot be a folder: {place} is a file")
                raise ConfigError(f"{key}={folder} {what}; give {key} a new or existing folder "
                                  "for the run's outputs")
            return


class OutputFolderCheck(Callback):
    """Before Hydra creates the run (or sweep) folder: a path that is a file is one line,
    ``error: ...``, and exit status 2, as the commands report every bad input.

    The subclasses of a command (``command``: ``train`` or ``evaluate``) also prepare a
    single run's folder before Hydra writes its record into it
    (:func:`topotorch.pipeline.checks.prepare_run_folder`: an evaluation into a training run
    goes to its own ``evaluations/<time>/``; a folder held by another run, holding an
    evaluation's results, or where an output would replace an input, is refused with
    nothing written).
    """

    command: str | None = None

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._check(config, "hydra.run.dir")
        if self.command is not None:
            from topotorch.pipeline.checks import prepare_run_folder

            _one_line(prepare_run_folder, config, self.command)

    def on_run_end(self, config: DictConfig, **kwargs: Any) -> None:
        if self.command is not None:
            release_run_folder(str(config.hydra.run.dir))  # a run that never took it

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._check(config, "hydra.sweep.dir")

    @staticmethod
    def _check(config: DictConfig, key: str) -> None:
        from hydra.core.hydra_config import HydraConfig

        HydraConfig.instance().set_config(config)  # for ${hydra:...} in the folder's name
        folder = OmegaConf.select(config, key, throw_on_resolution_failure=False)
        if folder is None:
            return
        _one_line(check_output_folder, str(folder), key)


class TrainOutputFolderCheck(OutputFolderCheck):
    """train.py's: the run folder checked and taken before Hydra writes into it."""

    command = "train"


class EvaluateOutputFolderCheck(OutputFolderCheck):
    """evaluate.py's: the evaluation's folder chosen, checked and taken before Hydra
    writes into it."""

    command = "evaluate"


def _one_line(fn, *args) -> None:
    """``fn(*args)``; a topotorch error is one line, ``error: ...``, and exit status 2 (the
    commands' own handler does not run yet), or the traceback when debugging."""
    try:
        fn(*args)
    except TopotorchError as err:
        if "1" in (os.environ.get("TOPOTORCH_DEBUG"), os.environ.get("HYDRA_FULL_ERROR")):
            raise  # the traceback, as the commands give it
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        raise SystemExit(2) from None


class SweepSummary(Callback):
    """results.csv, results.md and a figure after every multirun."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = config.hydra.sweep.dir
        try:
            table = aggregate(sweep_dir)
        except DataError as err:
            log.warning("no sweep summary: %s", err)
            return
        log.info("sweep summary (%d runs) written to %s/results.md", len(table), sweep_dir)


def best_experiment(config: DictConfig, best_params: dict[str, Any]) -> dict:
    """The experiment config that reruns the best trial without the search.

    Every value of the search's config (``hydra`` aside, interpolations kept) with the
    best parameters set, so the rerun fits what the trial fitted; the group choices are
    pinned. The evaluation is the full one again (the defaults, plus the command line's
    ``evaluation.*`` overrides), with the test split scored, and the model is saved.
    """
    choices = OmegaConf.to_container(config.hydra.runtime.choices, resolve=True)
    defaults = [{f"override /{g}": choices[g]} for g in PINNED_GROUPS if choices.get(g)]
    values = OmegaConf.to_container(config, resolve=False)
    for key in ("hydra", "evaluation", "save_model"):
        values.pop(key, None)
    dotted: dict[str, Any] = {}
    for item in config.hydra.overrides.task:
        key, sep, value = str(item).lstrip("+~").partition("=")
        if sep and key.startswith("evaluation."):
            dotted[key] = yaml.safe_load(value) if value else value
    dotted.update(best_params)
    dotted["evaluation.score_test"] = True
    merged = OmegaConf.create(values)
    for key, value in dotted.items():
        OmegaConf.update(merged, key, value, force_add=True)
    return {"defaults": defaults, **OmegaConf.to_container(merged, resolve=False)}


class BestTrial(Callback):
    """After a search: write the best trial as ``<sweep>/experiment/best.yaml``, rerun it
    once on the test split into ``<sweep>/best/`` and summarise both in ``best_trial.md``.

    Parameters
    ----------
    rerun : bool
        Run the best config once more (with the test split scored); False only writes
        the experiment file.
    """

    def __init__(self, rerun: bool = True) -> None:
        self.rerun = rerun

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep = Path(config.hydra.sweep.dir)
        results = sweep / "optimization_results.yaml"
        if not results.is_file():
            log.warning("no best trial: %s was not written (is the sweeper optuna?)", results)
            return
        found = yaml.safe_load(results.read_text()) or {}
        best_params, best_value = dict(found.get("best_params") or {}), found.get("best_value")
        experiment = best_experiment(config, best_params)
        text = ("# @package _global_\n"
                f"# The best trial of the search in {sweep.name}: {config.optimized_metric} = "
                f"{best_value} on the validation split.\n"
                f"# Rerun: python train.py --config-dir {sweep} experiment=best\n"
                + yaml.safe_dump(experiment, sort_keys=False))
        write_text(sweep / "experiment" / "best.yaml", text)
        log.info("best trial (%s = %s): %s; written as %s", config.optimized_metric,
                 best_value, best_params, sweep / "experiment" / "best.yaml")
        if not self.rerun:
            return
        command = [sys.executable, "-m", "topotorch.cli.train", "--config-dir", str(sweep),
                   "experiment=best", f"hydra.run.dir={sweep / 'best'}"]
        log.info("scoring the best trial once on the test split: %s", " ".join(command[1:]))
        with open(sweep / "best.log", "w") as out:
            done = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT, check=False)
        if done.returncode != 0:
            log.error("the rerun of the best trial failed (exit %d): see %s",
                      done.returncode, sweep / "best.log")
            return
        metrics = json.loads((sweep / "best" / "metrics.json").read_text())
        write_text(sweep / "best_trial.md", best_trial_report(config, best_params, best_value,
                                                              metrics, sweep))
        log.info("best trial written to %s", sweep / "best_trial.md")


def _at(metrics: dict, dotted: str):
    node: Any = metrics
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _paired_lines(metrics: dict, path: str) -> list[str]:
    """The test split's paired comparison with each baseline at the optimised figure."""
    parts = path.split(".")
    if len(parts) != 4 or parts[:2] != ["methods", "ours"]:
        return []
    name, label = parts[2], parts[3]
    lines = []
    for b, per_metric in (metrics.get("paired") or {}).items():
        c = (per_metric.get(name) or {}).get(label)
        if c and c.get("n"):
            verdict = "a tie" if c["ci"][0] <= 0 <= c["ci"][1] else (
                "ours better" if c["improvement"] > 0 else "ours worse")
            lines.append(f"- test, paired with {b}: {100 * c['improvement']:+.1f}% "
                         f"[{100 * c['ci'][0]:+.1f}, {100 * c['ci'][1]:+.1f}] over "
                         f"{c['n']} tracks ({verdict})")
    return lines


def best_trial_report(config: DictConfig, best_params: dict, best_value, metrics: dict,
                      sweep: Path) -> str:
    """best_trial.md: the parameters, the search's validation value, the rerun's test value."""
    metric = str(config.optimized_metric)
    test_path = metric.removeprefix("validation.")
    sweeper = config.hydra.sweeper
    lines = [
        f"# Best trial of {sweep.name}",
        "",
        f"Optimised: `{metric}` ({sweeper.direction}), {sweeper.n_trials} trials, "
        f"sampler seed {sweeper.sampler.seed}.",
        "",
        "| parameter | value |",
        "|---|---|",
        *[f"| `{k}` | {v} |" for k, v in best_params.items()],
        "",
        f"- validation (the search): {best_value}",
        f"- validation (the rerun): {_at(metrics, metric)}",
        f"- test (scored once, in the rerun): {_at(metrics, test_path)}",
        *_paired_lines(metrics, test_path),
        "",
        f"Rerun: `python train.py --config-dir {sweep} experiment=best`",
        "",
    ]
    return "\n".join(lines)
