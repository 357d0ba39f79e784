"""Structured-config schemas, so that a wrong key or type fails before any work.

The schema of each component option is derived from its target's signature
(parameter names, simple annotated types and defaults), so a config node can
only name parameters the component really has.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import logging
from dataclasses import field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

log = logging.getLogger(__name__)

# group -> option -> "module:callable": the components a config can select
COMPONENTS: dict[str, dict[str, str]] = {
    "dataset": {
        "toy": "topotorch.data.toy:make_toy_dataset",
        "gc": "topotorch.data.gc:make_gc_dataset",
        "csv": "topotorch.data.csv:make_csv_dataset",
        "atc": "topotorch.data.atc:make_atc_dataset",
        "eth_ucy": "topotorch.data.eth_ucy:make_eth_ucy_dataset",
        "pillars": "topotorch.data.pillars:make_pillars_dataset",
    },
    "highlevel": {
        "vomp": "topotorch.highlevel.vomp:VOMP",
        "ngram": "topotorch.highlevel.ngram:NGram",
        "autoregressive": "topotorch.highlevel.autoregressive:AutoregressiveSignatureModel",
    },
    "lowlevel": {
        "gmm": "topotorch.lowlevel.gmm:ClassGMM",
        "mdn": "topotorch.lowlevel.mdn:ClassConditionedMDN",
    },
    "baseline": {
        "naive_gmm": "topotorch.lowlevel.gmm:NaiveGMM",
        "constant_velocity": "topotorch.lowlevel.baselines:ConstantVelocity",
    },
}

_SIMPLE = {"int": int, "float": float, "str": str, "bool": bool}


def _field_type(annotation: Any) -> Any:
    """Map an annotation (often a string, under postponed evaluation) to an OmegaConf type."""
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    parts = [p.strip() for p in str(text).split("|")]
    optional = "None" in parts
    parts = [p for p in parts if p != "None"]
    if len(parts) == 1 and parts[0] in _SIMPLE:
        base = _SIMPLE[parts[0]]
        return Optional[base] if optional else base  # noqa: UP045 - OmegaConf needs typing.Optional
    return Any


def _resolve(path: str):
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def schema_for(target_path: str, name: str) -> type:
    """A dataclass with ``_target_`` and one field per parameter of the target."""
    target = _resolve(target_path)
    fn = target.__init__ if inspect.isclass(target) else target
    fields: list = [("_target_", str, field(default=target_path.replace(":", ".")))]
    for p in inspect.signature(fn).parameters.values():
        if p.name == "self" or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        typ = _field_type(p.annotation)
        default = p.default
        if default is inspect.Parameter.empty:
            fields.append((p.name, typ, field(default=MISSING)))  # "???": must be given
        elif isinstance(default, (list, tuple, dict)):
            value = list(default) if isinstance(default, tuple) else default
            fields.append((p.name, Any, field(default_factory=lambda v=value: v)))
        else:
            if default is None and typ is not Any:
                typ = Optional[typ]  # noqa: UP045
            fields.append((p.name, typ, field(default=default)))
    return dataclasses.make_dataclass(name, fields)


@dataclasses.dataclass
class TrainerConfig:
    accelerator: str = "cpu"
    devices: Any = 1


@dataclasses.dataclass
class EvaluationConfig:
    protocol: str = "paper"  # paper: all T points | future: the unobserved steps only
    step_fraction: float = 0.05  # horizons at every step_fraction of T ...
    t_obs: Optional[list] = None  # noqa: UP045 - ... or these absolute observed counts
    k: int = 5  # minADE_k / minFDE_k over the top-k components
    n_samples: int = 20  # minADE_N / minFDE_N over N coherent samples (0: off)
    n_resamples: int = 2000  # bootstrap resamples of the paired 95% CIs
    cv_folds: Optional[int] = None  # noqa: UP045 - K-fold cross-validation instead of one split
    topology_metrics: bool = True  # obstacle_cut and class_accuracy
    progress: bool = True
    figures: bool = True
    snapshot_index: int = 0
    snapshot_fractions: list = field(default_factory=lambda: [0.1, 0.3, 0.5, 0.7, 0.9])


@dataclasses.dataclass
class TrainConfig:
    dataset: Any = dataclasses.MISSING
    highlevel: Any = dataclasses.MISSING
    lowlevel: Any = dataclasses.MISSING
    baseline: Any = dataclasses.MISSING
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    seed: int = 0
    obs_noise: float = 0.1
    save_model: bool = True
    skip_completed: bool = True  # a rerun into a completed run folder keeps it (resumed sweeps)
    optimized_metric: str = "validation.methods.ours.ade.50%"
    name: str = "topotorch"


@dataclasses.dataclass
class EvaluateConfig:
    run_dir: Optional[str] = None  # noqa: UP045
    model_path: Optional[str] = None  # noqa: UP045
    dataset: Any = None
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    seed: int = 0
    obs_noise: float = 0.1
    optimized_metric: str = "validation.methods.ours.ade.50%"


@dataclasses.dataclass
class DescribeConfig:
    dataset: Any = dataclasses.MISSING
    seed: int = 0
    max_per_class: int = 200  # tracks drawn per class in describe.png


def register() -> None:
    """Put every schema in Hydra's ConfigStore (idempotent)."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="evaluate_schema", node=EvaluateConfig)
    cs.store(name="describe_schema", node=DescribeConfig)
    for group, options in COMPONENTS.items():
        for option, path in options.items():
            try:
                node = schema_for(path, f"{option}_schema")
            except (ImportError, AttributeError) as err:  # an optional component is missing
                log.debug("no schema for %s/%s: %s", group, option, err)
                continue
            cs.store(group=group, name=f"{option}_schema", node=node)
