"""The Lightning plumbing of the neural models (the GRU and the MDN), written once.

- :func:`fit_system`: the one Trainer factory and fit. Any ``lightning.pytorch.Trainer``
  keyword passes through the ``trainer`` mapping (the ``trainer`` config node:
  ``accelerator``, ``devices``, ``strategy``, ``precision``, ``max_epochs``,
  ``gradient_clip_val``, ...); with a ``log_dir`` the epochs are logged by
  ``CSVLogger`` (or ``TensorBoardLogger``, ``trainer.logger=tensorboard``) into
  ``<log_dir>/<name>/version_<n>/``, and ``ModelCheckpoint(save_top_k=1)`` keeps the
  weights of the best validation epoch there (in a temporary folder without one);
- :func:`make_trainer`: ``Trainer(**kwargs)`` with a one-line error for an accelerator
  the machine lacks;
- :class:`LogScore`: a validation criterion that is not a loss (the MDN's ADE), computed
  after every validation epoch and logged for the checkpoint and early stopping;
- :func:`quiet_lightning`, :func:`restored_torch_flags` and :func:`torch_threads`
  (:mod:`topotorch.distributions.runtime`'s, re-exported: the ground floor's, so this
  module imports no level); the global random state is isolated with Lightning's
  ``isolate_rng``.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import math
import signal
import tempfile
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.fabric.utilities.exceptions import MisconfigurationException
from lightning.fabric.utilities.warnings import PossibleUserWarning
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from lightning.pytorch.utilities.seed import isolate_rng

from topotorch._params import LOGGERS
from topotorch.distributions.runtime import torch_threads  # the ground floor's, re-exported
from topotorch.errors import ConfigError

__all__ = [
    "LOGGERS",
    "FitResult",
    "LogScore",
    "fit_system",
    "isolate_rng",
    "make_trainer",
    "quiet_lightning",
    "restored_torch_flags",
    "torch_threads",
]


# Lightning's loggers: their banner lines ("GPU available", tips) are noise inside a pipeline
LIGHTNING_LOGGERS = ("lightning.pytorch", "lightning.fabric", "lightning")
# warnings that say nothing about small in-memory fits (worker processes would cost more
# than they save; one batch an epoch is below any logging interval)
QUIET_WARNINGS = (
    r".*does not have many workers.*",
    r".*smaller than the logging interval.*",
    r".*GPU available but not used.*",
    r".*treespec.*",  # Lightning vs torch
)


def make_trainer(**kwargs):
    """``lightning.pytorch.Trainer(**kwargs)``; an accelerator this machine lacks is a
    one-line ConfigError that names the override to use instead."""
    try:
        return L.Trainer(**kwargs)
    except MisconfigurationException as err:
        raise ConfigError(
            f"trainer accelerator={kwargs.get('accelerator')!r} devices="
            f"{kwargs.get('devices')!r}: {err} on this machine; use trainer=cpu "
            "(or trainer.accelerator=auto)"
        ) from None


@contextlib.contextmanager
def quiet_lightning() -> Iterator[None]:
    """Lightning's loggers at WARNING and its chatty warnings ignored, for the block only."""
    loggers = [logging.getLogger(name) for name in LIGHTNING_LOGGERS]
    levels = [lg.level for lg in loggers]
    try:
        for lg in loggers:
            lg.setLevel(logging.WARNING)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=PossibleUserWarning)
            for message in QUIET_WARNINGS:
                warnings.filterwarnings("ignore", message=message)
            yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


@contextlib.contextmanager
def restored_torch_flags() -> Iterator[None]:
    """Give back torch's determinism and cuDNN flags after the block.

    ``Trainer(deterministic=True)`` switches deterministic algorithms on for the
    whole process (and cuDNN's benchmark off); the caller gets its own back.
    """
    deterministic = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    cudnn = (torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(deterministic, warn_only=warn_only)
        torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = cudnn


@dataclass
class FitResult:
    """What one :func:`fit_system` gives back.

    Attributes
    ----------
    n_epochs : int
        Epochs trained (the Trainer's ``current_epoch`` at the end).
    best_epoch : int or None
        The (0-based) epoch of the checkpoint kept; None without a monitored metric.
    best_state : dict of str to Tensor or None
        The network's ``state_dict`` at ``best_epoch`` (keys as in ``system.network``).
    history : dict of int to float
        The monitored value after each validation epoch, as ``LogScore`` or the
        system recorded it (float64; empty without one).
    log_dir : str or None
        The logger's folder of this fit (``<log_dir>/<name>/version_<n>``), if any.
    """

    n_epochs: int
    best_epoch: int | None = None
    best_state: dict | None = None
    history: dict[int, float] = field(default_factory=dict)
    log_dir: str | None = None

    @property
    def best_score(self) -> float:
        """The monitored value of ``best_epoch`` (``inf`` when there is none)."""
        return self.history.get(self.best_epoch, math.inf) if self.best_epoch is not None \
            else math.inf


# set by topotorch here, whatever the trainer mapping says: the caller's callbacks and
# the logger and checkpoint built below
_OWN_KEYS = ("callbacks", "logger", "enable_checkpointing", "default_root_dir")


def _logger(kind: Any, log_dir: str | None, name: str):
    kind = "none" if kind in (None, False) else str(kind)
    if kind not in LOGGERS:
        raise ConfigError(f"trainer.logger must be one of {', '.join(LOGGERS)}, got {kind!r}")
    if log_dir is None or kind == "none":
        return False
    if kind == "tensorboard":
        if importlib.util.find_spec("tensorboard") is None \
                and importlib.util.find_spec("tensorboardX") is None:
            raise ConfigError("trainer.logger=tensorboard needs the tensorboard package "
                              "(pip install tensorboard); trainer.logger=csv needs nothing")
        return TensorBoardLogger(save_dir=log_dir, name=name)
    return CSVLogger(save_dir=log_dir, name=name)


def fit_system(
    system: L.LightningModule,
    datamodule: L.LightningDataModule,
    *,
    max_epochs: int,
    monitor: str | None = None,
    trainer: Mapping[str, Any] | None = None,
    log_dir: str | None = None,
    name: str = "model",
    callbacks: Sequence[Any] = (),
    enable_progress_bar: bool = False,
) -> FitResult:
    """Train ``system`` on ``datamodule`` with one Lightning Trainer; keep the best epoch.

    The Trainer is deterministic, without sanity validation or model summary; every
    key of ``trainer`` overrides those defaults and is passed to ``Trainer`` as it
    is (``max_epochs`` too), except ``logger`` (``csv``, ``tensorboard`` or ``none``,
    used with ``log_dir``) and ``options`` (a mapping of further Trainer keywords).
    With ``monitor``, ``ModelCheckpoint(monitor=monitor, mode="min", save_top_k=1)``
    keeps the best weights; they are returned in :attr:`FitResult.best_state`.
    Seeding is the caller's (``seed_everything`` before building the network, inside
    ``isolate_rng``); torch's determinism flags are given back afterwards.

    Parameters
    ----------
    system : LightningModule
        What trains; its network is its ``network`` attribute. A system that logs
        ``monitor`` itself records each epoch's float64 value in a ``history`` dict.
    datamodule : LightningDataModule
        Its training and validation batches.
    max_epochs : int
        The model's epoch budget (``trainer["max_epochs"]`` overrides it).
    monitor : str, optional
        The validation metric, lower is better, that the checkpoint keeps the best of.
    trainer : mapping, optional
        Trainer keywords (the run's ``trainer`` config node).
    log_dir : str, optional
        Where the training curves and the best checkpoint go; None writes nothing.
    name : str
        The logger's name: the folder under ``log_dir``.
    callbacks : sequence of Callback
        Early stopping, :class:`LogScore`, ...
    enable_progress_bar : bool
        Show Lightning's progress bar (``trainer`` may override it).
    """
    settings = dict(trainer or {})
    options = dict(settings.pop("options", None) or {})
    logger_kind = settings.pop("logger", "csv")
    kwargs: dict[str, Any] = {
        "max_epochs": int(max_epochs), "accelerator": "auto", "devices": 1,
        "deterministic": True, "num_sanity_val_steps": 0, "enable_model_summary": False,
        "enable_progress_bar": bool(enable_progress_bar),
    }
    kwargs.update({k: v for k, v in {**settings, **options}.items() if v is not None})
    bad = [k for k in _OWN_KEYS if k in kwargs]
    if bad:
        raise ConfigError(f"trainer.{bad[0]} is set by topotorch (logger: trainer.logger="
                          f"{'|'.join(LOGGERS)}; checkpoints: always the best epoch)")
    with tempfile.TemporaryDirectory() as tmp, quiet_lightning(), restored_torch_flags():
        logger = _logger(logger_kind, log_dir, name)
        checkpoint = None
        own = list(callbacks)
        if monitor is not None:
            where = (Path(logger.log_dir) / "checkpoints") if logger else Path(tmp)
            checkpoint = ModelCheckpoint(dirpath=str(where), filename="best", monitor=monitor,
                                         mode="min", save_top_k=1, save_weights_only=True,
                                         auto_insert_metric_name=False)
            own.append(checkpoint)
        fit = make_trainer(**kwargs, logger=logger, callbacks=own,
                           enable_checkpointing=checkpoint is not None,
                           default_root_dir=log_dir or tmp)
        on_ctrl_c = signal.getsignal(signal.SIGINT)
        try:
            fit.fit(system, datamodule=datamodule)
        except SystemExit:
            if not fit.interrupted:
                raise
            # Lightning turns a Ctrl-C into exit(1) and ignores SIGINT after it: it is
            # the Ctrl-C again, for the run to mark itself failed and say so in one line
            signal.signal(signal.SIGINT, on_ctrl_c)
            raise KeyboardInterrupt from None
        result = FitResult(n_epochs=int(fit.current_epoch),
                           log_dir=str(logger.log_dir) if logger else None)
        for cb in own:
            if isinstance(cb, LogScore):
                result.history = dict(cb.history)
        if not result.history:
            result.history = dict(getattr(system, "history", {}) or {})
        if checkpoint is not None and checkpoint.best_model_path:
            ckpt = torch.load(checkpoint.best_model_path, map_location="cpu", weights_only=True)
            prefix = "network."
            result.best_state = {k[len(prefix):]: v for k, v in ckpt["state_dict"].items()
                                 if k.startswith(prefix)}
            result.best_epoch = int(ckpt["epoch"])
    return result
class LogScore(Callback):
    """Record the validation criterion after every validation epoch, computing it if asked.

    With ``score`` (a criterion that is not the system's loss, e.g. the MDN's ADE in
    metres), ``score(network)`` (lower is better; non-finite counts as ``inf``) is
    computed and logged as ``monitor``, for the checkpoint and early stopping to watch.
    Without it, the value the system logged as ``monitor`` is read. ``history``
    keeps every epoch's value.

    Parameters
    ----------
    monitor : str
        The metric's name.
    score : callable, optional
        ``score(network) -> float``.
    """

    def __init__(self, monitor: str,
                 score: Callable[[torch.nn.Module], float] | None = None) -> None:
        super().__init__()
        self.monitor = monitor
        self.score = score
        self.history: dict[int, float] = {}

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        if self.score is not None:
            value = float(self.score(pl_module.network))
            value = value if math.isfinite(value) else math.inf
            pl_module.log(self.monitor, value)
        else:
            logged = trainer.callback_metrics.get(self.monitor)
            if logged is None:
                return
            value = float(logged)
        self.history[int(trainer.current_epoch)] = value
