"""Summarise a sweep folder: ``python -m topotorch.cli.aggregate <sweep dir> [--at LABEL]``.

Every finished run (``status.json`` says ``completed``) with a ``metrics.json``
is read; runs are grouped into *combinations* by their Hydra overrides
(``.hydra/overrides.yaml``) minus ``seed`` and ``hydra.*``. A combination is
labelled by the overrides whose values differ between runs of the sweep; those
every run has alike (``evaluation.figures=false save_model=false``) are left out
of the labels and listed once (``(all runs)`` when no override differs). For each
combination, metric and summary horizon the seeds are summarised as mean ± sd
of the per-run medians (ours and every baseline), mean ± sd of the paired
improvement ``(baseline - ours) / baseline`` over each baseline, the mean of
its 95% CI bounds, and how many seeds have a CI above 0 (ours better), below 0
(ours worse) or containing 0 (a tie).

Each baseline is also summarised once per distinct *baseline configuration*:
its config node in the run's ``.hydra/config.yaml`` (for the naive GMM beside a
per-class GMM, the low-level settings it copies instead), the n_components
metrics.json records for it, and the overrides of the sweep that change what it
is scored on (dataset, evaluation protocol, ...). A baseline that differs between
runs (more components when the low level changes) gets one line per group.

Writes, atomically, into the sweep folder:

- ``results.md``: the overrides fixed in every run, then one table per headline
  metric at one horizon label (``--at``; default the label whose observed steps
  are nearest 50% of ``n_steps``): per combination the number of seeds, mean ± sd
  of the medians and of the improvement, the mean 95% CI and the +/-/= counts,
  with ``≈`` on a combination whose mean improvement is within noise of the next
  one in the ranking by that mean; then one line per baseline configuration;
- ``results.csv``: one row per combination x metric x horizon with the numbers
  (``n_seeds``, ``*_mean`` / ``*_sd``, ``improvement_*_ci_low`` / ``_ci_high``, and
  ``<baseline>_config``, the label of the baseline configuration(s) its runs used);
- ``runs.csv``: one row per finished run (folder, combination, seed, baseline
  configurations);
- ``results.png``: per combination the improvement over each baseline with its
  band (mean CI bounds over seeds) and the seeds as points, one panel per
  headline metric, over the summary horizons every run shares
  (``aggregate(..., figure=False)`` skips it);
- and, when the combinations differ in ``dataset.split.n_train`` (a learning curve;
  ``dataset.n_train`` in sweeps run before the split was one node),
  ``learning_curve.md``, ``.csv`` and ``.png`` (:mod:`topotorch.pipeline.learning_curve`).
"""

from __future__ import annotations

import csv
import functools
import inspect
import json
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from topotorch.errors import DataError
from topotorch.evaluation.driver import HEADLINE_METRICS, method_name
from topotorch.evaluation.stats import format_number, format_percent
from topotorch.pipeline.learning_curve import is_learning_curve, write_learning_curve
from topotorch.pipeline.outputs import is_completed, read_status, write_csv, write_text
from topotorch.pipeline.scene_table import is_scene_sweep, write_scene_table

__all__ = [
    "BaselineGroup",
    "CellSummary",
    "Run",
    "aggregate",
    "baseline_groups",
    "baseline_settings",
    "combination_labels",
    "fixed_overrides",
    "load_runs",
    "nearest_half_label",
    "not_a_number",
    "read_run",
    "render_markdown",
    "run_folders",
    "summarise",
    "varying_keys",
]

log = logging.getLogger(__name__)

NOISE_MARK = "≈"
_REQUIRED = ("n_steps", "horizons", "methods")


# ---------------------------------------------------------------------- reading runs
@dataclass
class Run:
    """One finished run: its folder (relative to the sweep), grouping and metrics.json.

    ``overrides``: its Hydra overrides without ``seed`` and ``hydra.*``;
    ``baseline_settings``: per baseline, the settings that make it what it is (see
    :func:`baseline_settings`).
    """

    name: str
    combination: str
    seed: str
    metrics: dict
    overrides: list[str] = field(default_factory=list)
    baseline_settings: dict[str, dict] = field(default_factory=dict)
    folder: Path | None = None

    def by_horizon(self) -> list[dict]:
        """The rows of the run's ``metrics_by_horizon.csv`` (one per method and observed
        count ``t``; every value a string, as the file holds it)."""
        path = Path(self.folder) / "metrics_by_horizon.csv"
        try:
            with open(path, newline="") as fh:
                return list(csv.DictReader(fh))
        except OSError as err:
            raise DataError(f"{path}: unreadable ({err})") from None

    @property
    def baselines(self) -> list[str]:
        names = self.metrics.get("baselines")
        if names is None:
            names = [k for k in self.metrics["methods"] if k != "ours"]
        return list(names)

    def fraction(self, label: str) -> float:
        return float(self.metrics["horizons"][label]) / float(self.metrics["n_steps"])


def _strip(override: str) -> str:
    return override.lstrip("+~")


def _key(override: str) -> str:
    """The config key an override sets (``+a.b=1`` and ``a.b=2`` set the same; ``~a`` its own)."""
    return override.lstrip("+").split("=", 1)[0]


def _is_grouping(override: str) -> bool:
    return not _strip(override).startswith(("seed=", "hydra.", "hydra/"))


def combination_labels(overrides: Sequence[Sequence[str]]) -> tuple[list[str], list[str]]:
    """Each run's label from the overrides that differ between runs, and those every run has.

    ``overrides`` holds each run's overrides; ``seed`` and ``hydra.*`` are left out. An
    override is *fixed* when every run sets its key to the same value; a run's label is
    its other overrides, sorted by key: ``(all runs)`` when nothing differs, ``(defaults)``
    for a run that sets none of the keys that differ.
    """
    per_run = [{_key(o): o for o in ovs if _is_grouping(o)} for ovs in overrides]
    keys = sorted({k for d in per_run for k in d})
    fixed_keys = [k for k in keys if per_run and all(k in d for d in per_run)
                  and len({_strip(d[k]) for d in per_run}) == 1]
    fixed = [per_run[0][k] for k in fixed_keys]
    varying = [k for k in keys if k not in fixed_keys]
    if not varying:
        return ["(all runs)"] * len(per_run), fixed
    labels = [" ".join(d[k] for k in varying if k in d) or "(defaults)" for d in per_run]
    return labels, fixed


def varying_keys(runs: Sequence[Run]) -> list[str]:
    """The override keys whose values differ between ``runs`` (absent counts as a value)."""
    per_run = [{_key(o): _strip(o) for o in r.overrides} for r in runs]
    keys = sorted({k for d in per_run for k in d})
    return [k for k in keys if len({d.get(k) for d in per_run}) > 1]


def fixed_overrides(runs: Sequence[Run]) -> list[str]:
    """The overrides every run of ``runs`` has alike (``seed`` and ``hydra.*`` aside)."""
    return combination_labels([r.overrides for r in runs])[1]


def _seed(overrides: Sequence[str]) -> str:
    return next((_strip(o).split("=", 1)[1] for o in overrides
                 if _strip(o).startswith("seed=")), "0")


def _read_metrics(path: Path) -> dict:
    try:
        m = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise DataError(f"{path}: unreadable metrics.json ({err})") from None
    if not isinstance(m, dict):
        raise DataError(f"{path}: metrics.json is not a mapping")
    missing = [k for k in _REQUIRED if k not in m]
    if missing:
        raise DataError(f"{path}: metrics.json lacks {missing} (written by an older topotorch?)")
    horizons, methods = m["horizons"], m["methods"]
    if not isinstance(horizons, dict) or not all(_is_number(t) for t in horizons.values()):
        raise DataError(f"{path}: metrics.json horizons must map each label to its observed "
                        f"count, e.g. {{\"48%\": 24}}, got {horizons!r:.80}")
    if not _is_number(m["n_steps"]):
        raise DataError(f"{path}: metrics.json n_steps must be a number, got {m['n_steps']!r:.80}")
    if not isinstance(methods, dict) or "ours" not in methods:
        raise DataError(f"{path}: metrics.json has no 'ours' under 'methods'")
    for name, per_metric in methods.items():
        if not isinstance(per_metric, dict) or not all(
                isinstance(v, dict) for v in per_metric.values()):
            raise DataError(f"{path}: metrics.json methods.{name} must map each metric to its "
                            f"values per horizon label, got {per_metric!r:.80}")
    if not horizons or not float(m["n_steps"]) > 0:
        raise DataError(f"{path}: metrics.json needs horizons and n_steps > 0")
    return m


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _read_overrides(path: Path) -> list[str]:
    """``.hydra/overrides.yaml``: Hydra's list of ``key=value`` strings ([] without one)."""
    if not path.exists():
        return []
    try:
        overrides = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise DataError(f"{path}: unreadable overrides.yaml "
                        f"({' '.join(str(err).split())})") from None
    if overrides is None:
        return []
    if not isinstance(overrides, list):
        raise DataError(f"{path}: overrides.yaml must be a list of overrides (key=value), "
                        f"got {type(overrides).__name__} {overrides!r:.80}")
    return [str(o) for o in overrides]


# what NaiveGMM.matching copies from a per-class GMM (the baseline node's own settings
# are then not used); the component count comes from metrics.json
_NAIVE_COPIES = ("covariance", "time_stride", "basis", "n_basis", "basis_candidates",
                 "auto_candidates", "auto_holdout", "reg_covar", "obs_noise", "max_iter",
                 "n_init", "n_factors", "pooling", "pooling_kappa")
# the seed of a fit is not part of a configuration: seeds are what the summary is over
_SEED_SETTINGS = ("random_state", "seed")


# an interpolation that only names another key of the same file (``${obs_noise}``)
_REFERENCE = re.compile(r"\$\{([A-Za-z_][\w-]*(?:\.[\w-]+)*)\}")
# ${oc.select:a.b,default}: the file's a.b where it has the key, else a plain default
_SELECT = re.compile(r"\$\{oc\.select:([A-Za-z_][\w-]*(?:\.[\w-]+)*),([^${}]*)\}")


def _read_config(path: Path) -> dict | None:
    """``.hydra/config.yaml`` as plain data, ``baseline`` and ``lowlevel`` with their
    references to the file's own keys (``${obs_noise}``) followed; None when there is none
    or it cannot be read. A sweep folder is data: no resolver runs (``${oc.env:...}``
    would read an environment variable into the tables), any other interpolation is a
    DataError naming the file and the key."""
    if not path.exists():
        return None
    try:
        out = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:  # the summary still works without it
        log.warning("aggregate: cannot read %s (%s); baselines grouped without it", path,
                    " ".join(str(err).split()))
        return None
    if not isinstance(out, dict):
        return None
    for node in ("baseline", "lowlevel"):
        if node in out:
            out[node] = _followed(out[node], out, node, path)
    return out


def _followed(value, config: dict, key: str, path: Path, depth: int = 0):
    """``value`` with each ``${a.b}`` that is the whole string replaced by the file's value
    at ``a.b``; an interpolation of any other form is refused, never resolved."""
    if isinstance(value, dict):
        return {k: _followed(v, config, f"{key}.{k}", path, depth) for k, v in value.items()}
    if isinstance(value, list):
        return [_followed(v, config, f"{key}[{i}]", path, depth) for i, v in enumerate(value)]
    if not isinstance(value, str) or "${" not in value:
        return value
    select = _SELECT.fullmatch(value)
    if select is not None and depth < 10:  # the key where the file has it, else the default
        if _has(config, select.group(1)):
            return _followed(_get(config, *select.group(1).split(".")), config, key, path,
                             depth + 1)
        return yaml.safe_load(select.group(2))
    ref = _REFERENCE.fullmatch(value)
    target = _get(config, *ref.group(1).split(".")) if ref else None
    if ref is None or depth >= 10 or (target is None and not _has(config, ref.group(1))):
        raise DataError(f"{path}: {key}: {value!r} is an interpolation that aggregation does "
                        "not resolve (it reads a sweep folder as data: only a reference to a "
                        "key of the same file, such as ${obs_noise}, is followed)")
    return _followed(target, config, key, path, depth + 1)


def _has(config: dict, dotted: str) -> bool:
    node = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


@functools.cache
def _component_targets() -> dict[str, str]:
    """The ``_target_`` of every component a packaged config can select, exactly as the
    schemas write it, -> its "module:class" (:func:`topotorch.pipeline.schema.components`)."""
    from topotorch.io import MOVED_COMPONENTS
    from topotorch.pipeline.schema import components

    registry = components()
    known = {path.replace(":", "."): path for group in ("highlevel", "lowlevel", "baseline")
             for path in registry.get(group, {}).values()}
    # a folder written before a component moved names it where it was
    known.update({old.replace(":", "."): new for old, new in MOVED_COMPONENTS.items()
                  if new in known.values()})
    return known


@functools.cache
def _library_defaults(path: str) -> tuple[tuple[str, object], ...]:
    """The keyword defaults of one of topotorch's own components ("module:class")."""
    from topotorch.pipeline.schema import _resolve

    try:
        params = inspect.signature(_resolve(path)).parameters
    except (ImportError, AttributeError):  # an optional component that is not installed
        return ()
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return tuple((k, p.default) for k, p in params.items()
                 if p.kind in kinds and p.default is not inspect.Parameter.empty)


def _defaults(target: str, where: str) -> tuple[tuple[str, object], ...]:
    """The keyword defaults of a config node's ``_target_`` (none for a node without one):
    a setting a node leaves out is the class's default. A sweep folder is data: only
    topotorch's own components, matched exactly, are looked up; any other target is a
    DataError naming ``where`` (nothing the folder names is imported)."""
    if not target:
        return ()
    known = _component_targets()
    if target not in known:
        raise DataError(f"{where}: {target!r} is not one of topotorch's components "
                        f"({', '.join(sorted(known))}); aggregation imports nothing a sweep "
                        "folder names")
    return _library_defaults(known[target])


def _effective(node: dict, where: str = "config") -> dict:
    """A config node as its target gets it: the class's defaults, then the node's keys."""
    written = {k: v for k, v in node.items() if k == "_target_" or not str(k).startswith("_")}
    target = str(node.get("_target_") or "")
    if target:  # where the component lives now, so that runs before and after a move match
        written["_target_"] = _component_targets().get(target, target).replace(":", ".")
    return {**dict(_defaults(target, f"{where}._target_")), **written}


def _flatten(d, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = tuple(v) if isinstance(v, list) else v
    return out


def baseline_settings(config: dict | None, metrics: dict,
                      where: str = ".hydra/config.yaml") -> dict[str, dict]:
    """Per baseline of a run, the flat settings that decide it (its seed aside).

    The baseline's node under ``baseline`` in ``config`` (the run's
    ``.hydra/config.yaml``), or, for a naive GMM beside a per-class GMM, the
    low-level settings it copies (:meth:`NaiveGMM.matching`), over the defaults of
    the classes they name; and the ``n_components`` metrics.json records for it.
    Without a config, the count alone.
    """
    names = metrics.get("baselines")
    if names is None:
        names = [k for k in metrics["methods"] if k != "ours"]
    node = (config or {}).get("baseline") or {}
    single = "_target_" in node  # one baseline node (configs written before the list)
    nodes = {"naive": node} if single else {
        str(k): v for k, v in node.items() if isinstance(v, dict)}
    low = (config or {}).get("lowlevel") or {}
    recorded = metrics.get("n_components") or {}
    out = {}
    for name in names:
        own = nodes.get(name) or {}
        key = "baseline" if single else f"baseline.{name}"
        target = str(own.get("_target_", ""))
        if target.endswith("NaiveGMM") and str(low.get("_target_", "")).endswith("ClassGMM"):
            copied = _effective(low, f"{where}: lowlevel")
            settings = {**_effective({"_target_": target}, f"{where}: {key}"),
                        **{k: copied[k] for k in _NAIVE_COPIES if k in copied}}
        else:
            settings = _effective(own, f"{where}: {key}")
        settings = {k: v for k, v in _flatten(settings).items()
                    if k.rsplit(".", 1)[-1] not in _SEED_SETTINGS}
        if recorded.get(name) is not None:
            settings["n_components"] = int(recorded[name])
        out[name] = settings
    return out


def run_folders(path: str | Path) -> list[Path]:
    """The completed training runs with a metrics.json at or under ``path`` (a run folder,
    or a sweep's), in folder order.

    Runs whose status is not ``completed`` (still running, failed, interrupted) and the
    evaluations written into a run's folder (``<run>/evaluations/<time>/``: an evaluation
    of that run, not one more run) are left out and counted in the log.
    """
    path = Path(path)
    if not path.is_dir():
        what = "is not a folder" if path.exists() else "does not exist"
        raise DataError(f"run or sweep folder {path} {what}: give a run folder or the multirun "
                        "folder (hydra.sweep.dir) that holds one subfolder per run")
    found = sorted(m.parent for m in path.glob("**/metrics.json"))
    trained = {f for f in found if read_status(f).get("kind") != "evaluate"}
    evaluations = [f for f in found if any(p in trained for p in f.parents)]
    kept = [f for f in found if f not in evaluations and is_completed(f)]
    if len(found) - len(evaluations) > len(kept):
        log.info("aggregate: left out %d run(s) of %s that did not complete",
                 len(found) - len(evaluations) - len(kept), path)
    if evaluations:
        log.info("aggregate: left out %d evaluation(s) of the runs, not runs of the sweep: %s",
                 len(evaluations), ", ".join(str(f.relative_to(path)) for f in evaluations))
    return kept


def read_run(folder: str | Path, root: str | Path | None = None) -> Run:
    """One finished run folder: its metrics.json (checked: a DataError names the file),
    Hydra's overrides and config, named relative to ``root`` (default: the folder's
    parent). Its ``combination`` is left to :func:`load_runs`, which labels a sweep's."""
    folder = Path(folder)
    overrides = _read_overrides(folder / ".hydra" / "overrides.yaml")
    config = _read_config(folder / ".hydra" / "config.yaml")
    metrics = _read_metrics(folder / "metrics.json")
    seed = _seed(overrides) if any(_strip(o).startswith("seed=") for o in overrides) else \
        str((config or {}).get("seed", 0))
    return Run(str(folder.relative_to(folder.parent if root is None else root)), "", seed,
               metrics, [o for o in overrides if _is_grouping(o)],
               baseline_settings(config, metrics, str(folder / ".hydra" / "config.yaml")),
               folder)


def load_runs(sweep_dir: str | Path) -> list[Run]:
    """Every completed run with a metrics.json under ``sweep_dir`` (:func:`run_folders`),
    read (:func:`read_run`), in folder order.

    A completed run with a malformed metrics.json is a DataError naming the file. Each
    run's combination is labelled by the overrides that differ between the completed
    runs (:func:`combination_labels`).
    """
    runs = _one_split([read_run(f, sweep_dir) for f in run_folders(sweep_dir)], Path(sweep_dir))
    labels, _ = combination_labels([r.overrides for r in runs])
    for r, label in zip(runs, labels, strict=True):
        r.combination = label
    return runs


def _one_split(runs: list[Run], sweep_dir: Path) -> list[Run]:
    """The runs scored on the split most runs were scored on: a table never mixes a
    search's validation-only trials with the rerun of its best trial on test."""
    splits = [str(r.metrics.get("scored_on", "test")) for r in runs]
    if len(set(splits)) < 2:
        return runs
    main = max(sorted(set(splits)), key=splits.count)
    kept = [r for r, sp in zip(runs, splits, strict=True) if sp == main]
    log.info("aggregate: %s: left out %s, scored on another split than the %d runs scored "
             "on %s", sweep_dir, ", ".join(r.name for r, sp in zip(runs, splits, strict=True)
                                           if sp != main), len(kept), main)
    return kept


# ---------------------------------------------------------------------- baseline groups
# overrides that change neither a baseline nor what it is scored on
_NOT_SCORING = ("highlevel", "lowlevel", "baseline", "trainer", "save_model", "skip_completed",
                "name", "optimized_metric", "evaluation.figures", "evaluation.progress",
                "evaluation.snapshot_index", "evaluation.snapshot_fractions")


def _scores_baseline(key: str) -> bool:
    key = key.lstrip("~")
    return not any(key == k or key.startswith((f"{k}.", f"{k}/")) for k in _NOT_SCORING)


@dataclass
class BaselineGroup:
    """The runs whose baseline ``baseline`` had one configuration and was scored alike."""

    baseline: str
    label: str
    settings: dict
    context: tuple[str, ...]  # the overrides of the sweep that change what it is scored on
    runs: list[Run]


def _setting_text(key: str, value) -> str:
    if key.endswith("_target_"):
        return f"target {str(value).rsplit('.', 1)[-1]}"
    if isinstance(value, tuple):
        value = ",".join(str(v) for v in value)
    return f"{key} {value}"


def _seed_order(seed: str) -> tuple:
    return (0, int(seed), "") if seed.lstrip("-").isdigit() else (1, 0, seed)


def _runs_text(group: Sequence[Run], runs: Sequence[Run]) -> str:
    """Which runs a group holds: ``all``, the overrides (and seeds) that pick exactly
    them, or else their combinations (with the seeds where it holds only some)."""
    if len(group) == len(runs):
        return "all"
    names = {r.name for r in group}
    common = set(group[0].overrides).intersection(*(r.overrides for r in group[1:]))
    common -= set(fixed_overrides(runs))
    seeds = sorted({r.seed for r in group}, key=_seed_order)
    parts = sorted(common, key=_key)
    if set(seeds) != {r.seed for r in runs}:
        parts.append(f"seed {', '.join(seeds)}")
    picked = {r.name for r in runs if common <= set(r.overrides) and r.seed in seeds}
    if parts and picked == names:
        return " ".join(parts)
    out = []
    for combo in sorted({r.combination for r in group}):
        every = [r for r in runs if r.combination == combo]
        mine = sorted((r.seed for r in every if r.name in names), key=_seed_order)
        out.append(combo if len(mine) == len(every) else f"{combo} (seed {', '.join(mine)})")
    return ", ".join(out)


def baseline_groups(runs: Sequence[Run]) -> list[BaselineGroup]:
    """One group per baseline and distinct configuration (and scoring context), labelled
    by what sets it apart, e.g. ``naive GMM (n_components 9; runs: lowlevel=gmm)``."""
    context_keys = [k for k in varying_keys(runs) if _scores_baseline(k)]
    names: list[str] = []
    for r in runs:
        names += [b for b in r.baselines if b not in names]
    groups: list[BaselineGroup] = []
    for b in names:
        mine: dict[str, BaselineGroup] = {}
        for r in runs:
            if b not in r.baselines:
                continue
            settings = r.baseline_settings.get(b, {})
            context = tuple(o for o in r.overrides if _key(o) in context_keys)
            key = json.dumps([sorted(settings.items(), key=lambda kv: kv[0]), context],
                             default=str)
            if key not in mine:
                mine[key] = BaselineGroup(b, "", settings, context, [])
            mine[key].runs.append(r)
        found = list(mine.values())
        keys = sorted({k for g in found for k in g.settings})
        differ = [k for k in keys if len({json.dumps(g.settings.get(k), default=str)
                                          for g in found}) > 1]
        for g in found:
            shown = [k for k in differ if k in g.settings]
            if "n_components" not in shown and g.settings.get("n_components", 1) != 1:
                shown.insert(0, "n_components")
            shown.sort(key=lambda k: (k != "n_components", k))
            parts = [_setting_text(k, g.settings[k]) for k in shown]
            parts.append(f"runs: {_runs_text(g.runs, runs)}")
            g.label = f"{method_name(b)} ({'; '.join(parts)})"
        groups += sorted(found, key=lambda g: g.label)
    return groups


# ---------------------------------------------------------------------- horizon labels
def nearest_half_label(horizons: dict[str, float], n_steps: float) -> str:
    """The label whose observed steps ``t`` make ``t / n_steps`` nearest 0.5 (earlier on ties)."""
    if not horizons:
        raise DataError("no horizons to choose from")
    return min(horizons, key=lambda k: (abs(float(horizons[k]) / float(n_steps) - 0.5),
                                        float(horizons[k])))


def _shared_labels(runs: Sequence[Run]) -> list[str]:
    """Horizon labels every run has, ordered by their fraction of the first run's n_steps."""
    shared = set(runs[0].metrics["horizons"])
    for r in runs[1:]:
        shared &= set(r.metrics["horizons"])
    return sorted(shared, key=runs[0].fraction)


# ---------------------------------------------------------------------- statistics
def _mean_sd(values: Sequence[float]) -> tuple[float, float | None]:
    """Mean and sample sd (ddof=1) over seeds; sd is None with one seed."""
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return math.nan, None
    return float(a.mean()), (float(a.std(ddof=1)) if a.size > 1 else None)


def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _as_float(x) -> float:
    return math.nan if x is None else float(x)


@dataclass
class Comparison:
    """Ours against one baseline over the seeds of one combination, metric and horizon."""

    mean: float
    sd: float | None
    ci_low: float  # mean over seeds of the CI bounds
    ci_high: float
    better: int  # seeds whose CI is above 0
    worse: int  # seeds whose CI is below 0
    tie: int  # seeds whose CI contains 0 (or has none)
    seeds: list[float]  # the per-seed improvements
    seed_cis: list[tuple[float, float]]
    within_noise: bool = False  # of the next combination in the ranking by ``mean``


@dataclass
class CellSummary:
    """One combination, metric and horizon label, summarised over its seeds."""

    combination: str
    metric: str
    label: str
    t: float
    fraction: float
    n_seeds: int
    medians: dict[str, tuple[float, float | None]]  # method -> (mean, sd) of the medians
    comparisons: dict[str, Comparison] = field(default_factory=dict)  # baseline -> ...
    # baseline -> the oracle bound (ours told each test track's true class) against it
    bounds: dict[str, Comparison] = field(default_factory=dict)


def _comparison(runs: Sequence[Run], baseline: str, metric: str, label: str,
                section: tuple[str, ...] = ("paired",)) -> Comparison | None:
    """None when no run compares ours with ``baseline`` on this metric and label.

    ``section`` is where metrics.json keeps the comparisons: ``("paired",)`` for ours,
    ``("oracle", "bound")`` for the oracle bound (ours told the true class).
    """
    if all(_get(r.metrics, *section, baseline, metric, label) is None
           and _get(r.metrics, "improvement", baseline, metric, label) is None for r in runs):
        return None
    records = [_get(r.metrics, *section, baseline, metric, label) for r in runs]
    if all(isinstance(p, dict) and p.get("n") == 0 for p in records):
        return None  # nothing to compare (KLD of a one-component baseline)
    if section != ("paired",) and not any(isinstance(p, dict) for p in records):
        return None
    imps, cis = [], []
    for r in runs:
        p = _get(r.metrics, *section, baseline, metric, label)
        if isinstance(p, dict):
            imps.append(_as_float(p.get("improvement")))
            ci = p.get("ci") or (None, None)
            cis.append((_as_float(ci[0]), _as_float(ci[1])))
        else:  # no paired record: the improvement alone, without an interval
            imps.append(_as_float(_get(r.metrics, "improvement", baseline, metric, label)))
            cis.append((math.nan, math.nan))
    mean, sd = _mean_sd(imps)
    lows = np.array([c[0] for c in cis])
    highs = np.array([c[1] for c in cis])
    better = int(np.sum(lows > 0))
    worse = int(np.sum(highs < 0))
    return Comparison(mean, sd, float(lows.mean()), float(highs.mean()), better, worse,
                      len(runs) - better - worse, imps, cis)


def _metrics_of(runs: Sequence[Run]) -> list[str]:
    shared = set(runs[0].metrics["methods"]["ours"])
    for r in runs[1:]:
        shared &= set(r.metrics["methods"]["ours"])
    first = [m for m in HEADLINE_METRICS if m in shared]
    return first + sorted(shared - set(first))


def _baselines_of(runs: Sequence[Run]) -> list[str]:
    names = runs[0].baselines
    return [b for b in names if all(b in r.baselines for r in runs)]


def _mark_noise(cells: list[CellSummary]) -> None:
    """Set ``within_noise`` on each comparison that is within noise of the next-ranked one.

    Cells of one metric and horizon, ranked per baseline by mean improvement (best
    first); a cell is within noise of the next when the difference of the means is
    below sqrt(sd_a^2 + sd_b^2) (or zero), or, when either has a single seed, when
    their mean CIs overlap.
    """
    baselines = {b for c in cells for b in c.comparisons}
    for b in baselines:
        ranked = sorted((c.comparisons[b] for c in cells
                         if b in c.comparisons and math.isfinite(c.comparisons[b].mean)),
                        key=lambda x: -x.mean)
        for a, nxt in zip(ranked, ranked[1:], strict=False):
            if a.sd is not None and nxt.sd is not None:
                diff = a.mean - nxt.mean
                a.within_noise = diff == 0 or diff < math.hypot(a.sd, nxt.sd)
            else:
                a.within_noise = a.ci_low <= nxt.ci_high and nxt.ci_low <= a.ci_high


def summarise(runs: Sequence[Run]) -> list[CellSummary]:
    """Summaries over seeds for every combination x metric x shared horizon label.

    Metrics and baselines are those every run of a combination has; horizons are
    the labels every run of the combination has. ``within_noise`` compares
    combinations at the same metric and label.
    """
    groups: dict[str, list[Run]] = {}
    for r in runs:
        groups.setdefault(r.combination, []).append(r)
    cells: list[CellSummary] = []
    for combo, rs in sorted(groups.items()):
        baselines = _baselines_of(rs)
        for metric in _metrics_of(rs):
            for label in _shared_labels(rs):
                medians = {}
                for method in ["ours", "oracle", *baselines]:
                    values = [_get(r.metrics, "methods", method, metric, label) for r in rs]
                    if method == "ours" or any(v is not None for v in values):
                        medians[method] = _mean_sd([_as_float(v) for v in values])
                cell = CellSummary(combo, metric, label, float(rs[0].metrics["horizons"][label]),
                                   rs[0].fraction(label), len(rs), medians)
                for b in baselines:
                    comp = _comparison(rs, b, metric, label)
                    if comp is not None:
                        cell.comparisons[b] = comp
                    bound = _comparison(rs, b, metric, label, section=("oracle", "bound"))
                    if bound is not None:
                        cell.bounds[b] = bound
                cells.append(cell)
    by_key: dict[tuple[str, str], list[CellSummary]] = {}
    for c in cells:
        by_key.setdefault((c.metric, c.label), []).append(c)
    for group in by_key.values():
        _mark_noise(group)
    return cells


def _chosen_labels(runs: Sequence[Run], at: str | None) -> dict[str, str]:
    """combination -> the table's horizon label (``at``, or the one nearest 50%)."""
    groups: dict[str, list[Run]] = {}
    for r in runs:
        groups.setdefault(r.combination, []).append(r)
    out = {}
    for combo, rs in groups.items():
        labels = _shared_labels(rs)
        if not labels:
            raise DataError(f"the runs of {combo!r} share no horizon label")
        if at is None:
            first = rs[0].metrics
            out[combo] = nearest_half_label({k: first["horizons"][k] for k in labels},
                                            first["n_steps"])
        elif at in labels:
            out[combo] = at
        else:
            raise DataError(f"horizon {at!r} is not in every run of {combo!r} "
                            f"(shared labels: {labels})")
    return out


# ---------------------------------------------------------------------- outputs
def _num_pm(mean: float, sd: float | None) -> str:
    return format_number(mean) + ("" if sd is None else f" ± {format_number(sd)}")


def _pct_pm(mean: float, sd: float | None) -> str:
    return format_percent(mean) + ("" if sd is None else f" ± {format_percent(sd).lstrip('+')}")


def _pct_ci(low: float, high: float) -> str:
    if not (math.isfinite(low) and math.isfinite(high)):
        return "—"
    return f"[{format_percent(low)}, {format_percent(high)}]"


def _group_of(groups: Sequence[BaselineGroup]) -> dict[tuple[str, str], BaselineGroup]:
    """(run folder, baseline) -> its baseline group."""
    return {(r.name, g.baseline): g for g in groups for r in g.runs}


def _group_labels(runs: Sequence[Run], baseline: str,
                  of: dict[tuple[str, str], BaselineGroup]) -> str:
    labels = dict.fromkeys(of[(r.name, baseline)].label for r in runs
                           if (r.name, baseline) in of)
    return "; ".join(labels)


def _baseline_lines(groups: Sequence[BaselineGroup], chosen: dict[str, str]) -> list[str]:
    """results.md's baselines table: one line per baseline configuration, the headline
    medians at each run's table label, mean ± sd over seeds (runs of one seed averaged
    first: they fit the same baseline on the same tracks)."""
    if not groups:
        return []
    head = ["baseline", "runs", "n seeds", "horizon", *(m.upper() for m in HEADLINE_METRICS)]
    lines = ["", "## Baselines", "",
             "One line per distinct baseline configuration: its settings in the runs' "
             "`.hydra/config.yaml` (for the naive GMM beside a per-class GMM, the low-level "
             "settings it copies), the n_components metrics.json records, and the overrides "
             "that change what it is scored on; labelled by what sets it apart. Each cell: "
             "mean ± sd over seeds of the run's median over tracks.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        seeds = sorted({r.seed for r in g.runs}, key=_seed_order)
        labels = sorted({chosen[r.combination] for r in g.runs})
        row = [g.label, str(len(g.runs)), str(len(seeds)), ", ".join(labels)]
        for metric in HEADLINE_METRICS:
            per_seed = []
            for s in seeds:
                values = [_get(r.metrics, "methods", g.baseline, metric, chosen[r.combination])
                          for r in g.runs if r.seed == s]
                values = [float(v) for v in values if v is not None]
                if values:
                    per_seed.append(float(np.mean(values)))
            row.append(_num_pm(*_mean_sd(per_seed)) if per_seed else "—")
        lines.append("| " + " | ".join(row) + " |")
    return lines


def render_markdown(runs: Sequence[Run], cells: Sequence[CellSummary], at: str | None = None
                    ) -> str:
    """results.md: the fixed overrides, one table per headline metric at the chosen label of
    each combination, and one line per baseline configuration."""
    chosen = _chosen_labels(runs, at)
    baselines: list[str] = []
    for r in runs:
        baselines += [b for b in r.baselines if b not in baselines]
    protocols = sorted({str(r.metrics.get("protocol", "?")) for r in runs})
    scored = sorted({str(r.metrics.get("scored_on", "?")) for r in runs})
    labels = sorted(set(chosen.values()))
    fixed = fixed_overrides(runs)
    lines = [
        f"# Sweep summary: {len(runs)} runs, {len(chosen)} combinations",
        "",
        f"Protocol {', '.join(protocols)}, scored on {', '.join(scored)}; horizon "
        f"{', '.join(labels)} ({'as asked' if at else 'the label nearest 50% of T'}).",
        "Rows are labelled by the overrides that differ between runs (seed aside); "
        + (f"fixed in every run: `{' '.join(fixed)}`." if fixed
           else "fixed in every run: no override."),
        "Each cell: mean ± sd over seeds of the run's median over tracks; `n seeds`: the "
        "runs (seeds) of the combination. Improvement = (baseline - ours) / baseline of the "
        "medians, positive = ours better.",
        "`95% CI`: the mean over seeds of each seed's paired 95% CI bounds of the improvement. "
        "`+/-/=`: seeds whose paired 95% CI is above 0 (ours better) / below 0 (ours worse) / "
        "contains 0 (tie).",
        f"`{NOISE_MARK}`: within noise of the next combination when ranked by that mean "
        "improvement (difference below sqrt(sd_a² + sd_b²) over seeds; with one seed, "
        "overlapping CIs).",
    ]
    nans = not_a_number(runs, chosen)
    if nans:
        more = f" (and {len(nans) - 10} more)" if len(nans) > 10 else ""
        lines += ["", f"**Not a number**: {len(nans)} value(s) of the tables are NaN in their "
                  f"run's metrics.json: {'; '.join(nans[:10])}{more}. A mean or sd over seeds "
                  "with a NaN is `nan`: rerun or leave out those runs."]
    index = {(c.combination, c.metric, c.label): c for c in cells}
    for metric in HEADLINE_METRICS:
        rows = [index[(combo, metric, label)] for combo, label in sorted(chosen.items())
                if (combo, metric, label) in index]
        if not rows:
            continue
        first = baselines[0] if baselines else None

        def rank(c: CellSummary, first=first) -> tuple:
            comp = c.comparisons.get(first) if first else None
            m = comp.mean if comp is not None and math.isfinite(comp.mean) else -math.inf
            return (-m, c.combination)

        rows.sort(key=rank)
        head = ["combination", "horizon", "n seeds", "ours", *baselines]
        for b in baselines:
            head += [f"vs {b}", f"95% CI vs {b}", f"+/-/= {b}"]
        lines += ["", f"## {metric.upper()}", "", "| " + " | ".join(head) + " |",
                  "|" + "---|" * len(head)]
        for c in rows:
            cells_ = [c.combination, c.label, str(c.n_seeds)]
            for method in ["ours", *baselines]:
                cells_.append(_num_pm(*c.medians[method]) if method in c.medians else "—")
            for b in baselines:
                comp = c.comparisons.get(b)
                if comp is None:
                    cells_ += ["—", "—", "—"]
                    continue
                mark = f" {NOISE_MARK}" if comp.within_noise else ""
                cells_ += [_pct_pm(comp.mean, comp.sd) + mark, _pct_ci(comp.ci_low, comp.ci_high),
                           f"{comp.better}/{comp.worse}/{comp.tie}"]
            lines.append("| " + " | ".join(cells_) + " |")
    lines += _baseline_lines(baseline_groups(runs), chosen)
    return "\n".join(lines) + "\n"


def not_a_number(runs: Sequence[Run], chosen: dict[str, str]) -> list[str]:
    """``<run>: <method> <METRIC> <label>`` for each headline value of the tables (at each
    run's table label) that its metrics.json holds as NaN, in run order."""
    out = []
    for r in runs:
        label = chosen[r.combination]
        for metric in HEADLINE_METRICS:
            for method in ["ours", *r.baselines]:
                sections = {"": ("methods", method), "improvement over ": ("paired", method)}
                for what, (section, name) in sections.items():
                    v = _get(r.metrics, section, name, metric, label)
                    if isinstance(v, dict):
                        v = v.get("improvement")
                    if isinstance(v, float) and math.isnan(v):
                        who = f"{what}{method}" if what else method
                        out.append(f"{r.name}: {who} {metric.upper()} {label}")
    return out


def _csv_rows(runs: Sequence[Run], cells: Sequence[CellSummary], chosen: dict[str, str]
              ) -> list[dict]:
    of = _group_of(baseline_groups(runs))
    by_combo: dict[str, list[Run]] = {}
    for r in runs:
        by_combo.setdefault(r.combination, []).append(r)
    rows = []
    for c in cells:
        row = {"combination": c.combination, "metric": c.metric, "horizon": c.label,
               "t": c.t, "fraction": c.fraction, "in_table": chosen.get(c.combination) == c.label,
               "n_seeds": c.n_seeds}
        for method, (mean, sd) in c.medians.items():
            row[f"{method}_mean"], row[f"{method}_sd"] = mean, sd
        for b, comp in c.comparisons.items():
            row.update({
                f"improvement_{b}_mean": comp.mean,
                f"improvement_{b}_sd": comp.sd,
                f"improvement_{b}_ci_low": comp.ci_low,
                f"improvement_{b}_ci_high": comp.ci_high,
                f"{b}_ci_better": comp.better,
                f"{b}_ci_worse": comp.worse,
                f"{b}_ci_tie": comp.tie,
                f"{b}_within_noise": comp.within_noise,
            })
        for b in c.medians:
            if b != "ours":
                row[f"{b}_config"] = _group_labels(by_combo[c.combination], b, of)
        rows.append(row)
    return rows


def _run_rows(runs: Sequence[Run], chosen: dict[str, str]) -> list[dict]:
    of = _group_of(baseline_groups(runs))
    rows = []
    for r in runs:
        label = chosen[r.combination]
        row = {"run": r.name, "combination": r.combination, "seed": r.seed, "horizon": label}
        for metric in HEADLINE_METRICS:
            row[f"ours_{metric}"] = _get(r.metrics, "methods", "ours", metric, label)
            for b in r.baselines:
                row[f"{b}_{metric}"] = _get(r.metrics, "methods", b, metric, label)
                p = _get(r.metrics, "paired", b, metric, label)
                row[f"improvement_{b}_{metric}"] = (
                    p.get("improvement") if isinstance(p, dict)
                    else _get(r.metrics, "improvement", b, metric, label))
        for b in r.baselines:
            row[f"{b}_config"] = _group_labels([r], b, of)
        rows.append(row)
    return rows


def _figure(runs: Sequence[Run], cells: Sequence[CellSummary], path: Path) -> bool:
    """results.png; False (and nothing written) when the runs share no horizon label."""
    labels = _shared_labels(runs)
    if not labels:
        log.warning("aggregate: the runs share no horizon label; no results.png")
        return False
    from topotorch import plots

    metrics = [m for m in HEADLINE_METRICS if any(c.metric == m for c in cells)]
    if not metrics:
        return False
    plots.plot_sweep(cells, labels, metrics, path)
    return True


def aggregate(sweep_dir: str | Path, at: str | None = None, figure: bool = True) -> list[dict]:
    """Write results.md, results.csv, runs.csv (and results.png unless ``figure=False``).

    ``at`` is the table's horizon label (default: the label nearest 50% of T, per
    combination). Returns one dict per finished run (its folder, combination, seed
    and headline values at the table's label), the rows of ``runs.csv``. A DataError
    when no run finished, or when ``at`` is not a label every run of a combination has.
    """
    sweep_dir = Path(sweep_dir)
    runs = load_runs(sweep_dir)
    if not runs:
        raise DataError(f"no finished runs (completed, with metrics.json) in {sweep_dir}")
    chosen = _chosen_labels(runs, at)
    nans = not_a_number(runs, chosen)
    if nans:
        log.warning("aggregate: %d value(s) are NaN in their run's metrics.json (%s%s): "
                    "their cells in results.md are nan", len(nans), "; ".join(nans[:5]),
                    " ..." if len(nans) > 5 else "")
    cells = summarise(runs)
    run_rows = _run_rows(runs, chosen)
    write_csv(sweep_dir / "results.csv", _csv_rows(runs, cells, chosen))
    write_csv(sweep_dir / "runs.csv", run_rows)
    write_text(sweep_dir / "results.md", render_markdown(runs, cells, at))
    if figure:
        _figure(runs, cells, sweep_dir / "results.png")
    if is_scene_sweep(runs):
        write_scene_table(sweep_dir, runs)
    if is_learning_curve([r.combination for r in runs]):
        baselines = _baselines_of(runs)
        if baselines:
            write_learning_curve(sweep_dir, cells, baselines[0], figure=figure,
                                 fixed=fixed_overrides(runs))
    return run_rows
