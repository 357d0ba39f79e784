"""What a run's config builds: the dataset's splits, and ours and every baseline, fitted
on the training split and choosing on validation (``lowlevel=auto``: the expert too)."""

from __future__ import annotations

import logging
import random
from pathlib import Path

import numpy as np
import torch
from hydra.errors import InstantiationException
from hydra.utils import get_object, instantiate
from omegaconf import DictConfig, OmegaConf

from topotorch.data.trajectories import DatasetSplits
from topotorch.errors import ConfigError, ModelFileError, TopotorchError
from topotorch.pipeline.schema import recorded_dataset
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor
from topotorch.selection import ExpertChoice, choose_expert

log = logging.getLogger("topotorch")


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


def _validation_horizons(cfg: DictConfig) -> list[int] | None:
    """The observed counts every choice on validation is scored at, for ours and the
    baselines alike: the protocol's ``evaluation.t_obs`` under the future protocol, else
    None (25, 50 and 75% of T)."""
    t_obs = cfg.evaluation.get("t_obs")
    future = cfg.evaluation.get("protocol") == "future" and t_obs is not None
    return [int(t) for t in t_obs] if future else None


def _is_built_by(estimator, node) -> bool:
    """Whether ``node`` builds an estimator of ``estimator``'s kind: its ``_target_`` is
    the estimator's class, and each nested component node builds the estimator's
    parameter of that name (an agent-centric naive GMM is not an agent-centric MDN)."""
    if type(estimator) is not get_object(str(node.get("_target_", ""))):
        return False
    params = estimator.get_params(deep=False)
    return all(_is_built_by(params[key], sub) for key, sub in node.items()
               if OmegaConf.is_dict(sub) and "_target_" in sub and key in params
               and params[key] is not None)


def _fit_baselines(cfg: DictConfig, lowlevel, train_set, val_set,
                   log_dir: Path | None = None) -> dict[str, NaivePredictor]:
    """Every baseline, fitted on ``train_set`` and choosing on ``val_set``. A baseline of
    the class of the expert's naive twin (``naive_twin``: a GMM expert's naive GMM, the
    MDN's one-class MDN) is that twin, fitted already where the expert holds that very
    fit; another baseline with components gets as many as the fitted expert."""
    horizons = _validation_horizons(cfg)
    twin = (lowlevel.naive_twin(random_state=cfg.seed) if hasattr(lowlevel, "naive_twin")
            else None)
    out = {}
    for name, node in _baseline_nodes(cfg).items():
        if twin is not None and _is_built_by(twin, node):
            if hasattr(twin, "n_steps_"):  # fitted: the expert's own fit of it
                out[name] = NaivePredictor.from_fitted(twin, train_set,
                                                       validation_horizons=horizons)
                continue
            expert = twin
        else:
            expert = _build_component(node, False, log_dir)
            if "n_components" in expert.get_params():  # ours' budget, without classes
                expert.set_params(n_components=int(lowlevel.n_components_))
        out[name] = NaivePredictor(expert, validation_horizons=horizons).fit(train_set, val_set)
    return out


def fit_all(cfg: DictConfig, train_set, val_set, progress: bool, out: Path | None = None):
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


def _choose_expert(fitted: dict, val_set) -> TopologyInformedPredictor:
    """``lowlevel=auto``: the fitted model chosen by :func:`~topotorch.selection.choose_expert`
    (one-SE rule, ties to the earlier candidate). A single expert is returned as it is."""
    return fitted[None] if list(fitted) == [None] else choose_expert(fitted, val_set)


def cv_fold_splits(cfg: DictConfig, data) -> list[DatasetSplits]:
    """The ``evaluation.cv_folds`` folds a run splits ``data`` (a DatasetSplits, whose
    pooled tracks are split, or those pooled tracks) into; fold ``i``'s model is
    ``folds/<i>/model.pt`` of the run folder."""
    from topotorch.data.splits import fold_splits

    split = cfg.dataset.get("split") or {}
    return fold_splits(data, int(cfg.evaluation.cv_folds),
                       val_fraction=float(split.get("val_fraction", 0.1)),
                       n_val=split.get("n_val"), seed=int(cfg.seed))


def build_data(node) -> DatasetSplits:
    """The dataset of a ``dataset`` config node; a topotorch error raised while building
    it arrives as itself (one line), not wrapped in Hydra's "Error in call to target".
    The node's ``split`` node reaches the factory as a mapping of SplitSpec fields."""
    try:
        make = instantiate(node, _convert_="all", _partial_=True)
    except InstantiationException as err:
        if isinstance(err.__cause__, TopotorchError):
            raise err.__cause__ from None
        raise
    data = make()  # called here, so that what it raises is not wrapped either
    return _splits(data, node.get("_target_"))


def _splits(data, target) -> DatasetSplits:
    if not isinstance(data, DatasetSplits):
        raise ConfigError(f"dataset target {getattr(target, '__name__', target)} returned "
                          f"{type(data).__name__}, expected DatasetSplits")
    return data


def evaluation_data(cfg: DictConfig, bundle, path: Path) -> DatasetSplits:
    """The dataset an evaluation of ``bundle`` (read from ``path``) scores, seeded: the
    config's ``dataset`` on the model's T, else the one the model file records."""
    model = bundle.model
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
        seed_everything(seed)
        data = _splits(factory(**kwargs), factory)
    else:
        seed_everything(cfg.seed)
        if "n_steps" in node and int(node.n_steps) != int(model.n_steps_):
            # the model predicts T points: a dataset of another T cannot be scored
            log.info("dataset.n_steps=%s differs from the model's T=%d: using T=%d",
                     node.n_steps, model.n_steps_, model.n_steps_)
            node = OmegaConf.merge(node, {"n_steps": int(model.n_steps_)})
        data = build_data(node)
    return data


def seed_everything(seed: int) -> None:
    """Seed the run's global generators, Python's, numpy's and torch's: what Lightning's
    ``seed_everything`` seeds. Lightning itself (seconds to import) is left to the
    networks, whose fits seed with it inside their own isolated random state."""
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 (the legacy global generator is what is seeded)
    torch.manual_seed(seed)
