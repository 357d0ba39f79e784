"""Lightning plumbing shared by the neural models (the GRU and the MDN), written once.

- :func:`make_trainer`: ``lightning.pytorch.Trainer`` with a one-line error for an
  accelerator the machine lacks;
- :func:`fit_quietly`: one fit with the settings both models train with (no logger,
  checkpoints or files, deterministic, no sanity check), quiet, leaving torch's
  determinism flags as it found them;
- :func:`quiet_lightning`, :func:`restored_torch_flags`, :func:`isolated_rng` and
  :func:`torch_threads` (:mod:`topotorch.lowlevel.mixture`'s, re-exported): the
  context managers it and the models are made of;
- :class:`BestWeights` and the :class:`KeepBest` callback: an in-memory copy of the
  weights of the best validation epoch.
"""

from __future__ import annotations

import contextlib
import logging
import math
import random
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.fabric.utilities.exceptions import MisconfigurationException
from lightning.fabric.utilities.warnings import PossibleUserWarning
from lightning.pytorch.callbacks import Callback

from topotorch.errors import ConfigError
from topotorch.lowlevel.mixture import torch_threads  # the sampling code's, re-exported

__all__ = [
    "BestWeights",
    "KeepBest",
    "fit_quietly",
    "isolated_rng",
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
        return pl.Trainer(**kwargs)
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


@contextlib.contextmanager
def isolated_rng() -> Iterator[None]:
    """Give back the global generators (Python, NumPy's legacy one, torch, CUDA) after the block.

    What ``lightning.pytorch.utilities.seed.isolate_rng`` does, except that the
    states come back also when the block raises (there they do not): a fit that
    calls ``seed_everything`` inside leaves its caller's random streams alone.
    """
    py_state, torch_state = random.getstate(), torch.get_rng_state()
    np_state = np.random.get_state()  # noqa: NPY002 (the legacy global is what seeding sets)
    cuda_states = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None
    try:
        yield
    finally:
        random.setstate(py_state)
        np.random.set_state(np_state)  # noqa: NPY002
        torch.set_rng_state(torch_state)
        if cuda_states is not None:
            torch.cuda.set_rng_state_all(cuda_states)


def fit_quietly(
    system: pl.LightningModule,
    datamodule: pl.LightningDataModule,
    *,
    max_epochs: int,
    accelerator: str = "auto",
    devices: int | str = 1,
    callbacks: Sequence[Any] = (),
    enable_progress_bar: bool = False,
) -> int:
    """Train ``system`` on ``datamodule`` the way every neural model here trains.

    A Trainer without logger, checkpoints or model summary, deterministic, with no
    sanity validation and its root in a temporary folder (nothing is written where
    the caller runs), inside :func:`quiet_lightning` and
    :func:`restored_torch_flags`. Seeding is the caller's (``seed_everything``
    before building the network).

    Parameters
    ----------
    system : LightningModule
        What trains.
    datamodule : LightningDataModule
        Its training and validation batches.
    max_epochs : int
        Upper bound on the epochs (early stopping, if any, is among ``callbacks``).
    accelerator, devices
        Lightning's (see :func:`make_trainer` for an accelerator the machine lacks).
    callbacks : sequence of Callback
        Early stopping, :class:`KeepBest`, ...
    enable_progress_bar : bool
        Show Lightning's progress bar.

    Returns
    -------
    int
        The number of epochs trained (the Trainer's ``current_epoch`` at the end).
    """
    with tempfile.TemporaryDirectory() as tmp, quiet_lightning(), restored_torch_flags():
        trainer = make_trainer(
            max_epochs=int(max_epochs),
            accelerator=accelerator,
            devices=devices,
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=bool(enable_progress_bar),
            enable_model_summary=False,
            deterministic=True,
            num_sanity_val_steps=0,
            default_root_dir=tmp,
            callbacks=list(callbacks),
        )
        trainer.fit(system, datamodule=datamodule)
    return int(trainer.current_epoch)


class BestWeights:
    """The lowest validation value seen so far and a CPU copy of the weights that gave it.

    Attributes
    ----------
    best : float
        The lowest value offered to :meth:`consider` (``inf`` before any).
    state : dict of str to Tensor or None
        A detached CPU copy of the network's ``state_dict`` at ``best`` (None before any).
    epoch : int
        The (0-based) epoch of ``state``; -1 before any, or for the weights before
        training when those are offered as epoch -1.
    """

    def __init__(self) -> None:
        super().__init__()
        self.best = math.inf
        self.state: dict[str, torch.Tensor] | None = None
        self.epoch = -1

    def consider(self, value: float, network: torch.nn.Module, epoch: int) -> bool:
        """Keep ``network``'s weights if ``value`` is lower than any so far; True if kept."""
        if not value < self.best:
            return False
        self.best, self.epoch = value, int(epoch)
        self.state = {k: v.detach().cpu().clone() for k, v in network.state_dict().items()}
        return True


class KeepBest(BestWeights, Callback):
    """Callback keeping (in memory) the network weights of the epoch with the lowest ``monitor``.

    Without ``score``, ``monitor`` is a logged validation metric; with it,
    ``score(network)`` (lower is better: a validation criterion that is not a
    loss) is computed after every validation epoch and logged as ``monitor``,
    for early stopping to watch too. The LightningModule's network is its
    ``network`` attribute.

    Parameters
    ----------
    monitor : str
        The metric watched (or logged, with ``score``).
    score : callable, optional
        ``score(network) -> float``, lower is better; a non-finite value counts as ``inf``.

    Attributes
    ----------
    best, state, epoch
        As :class:`BestWeights`; ``epoch`` -1 is the weights before training, offered
        with :meth:`~BestWeights.consider`.
    """

    def __init__(self, monitor: str = "val_nll",
                 score: Callable[[torch.nn.Module], float] | None = None) -> None:
        super().__init__()
        self.monitor = monitor
        self.score = score

    def on_validation_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        if self.score is not None:
            value = float(self.score(pl_module.network))
            value = value if math.isfinite(value) else math.inf
            pl_module.log(self.monitor, value)
        else:
            value = trainer.callback_metrics.get(self.monitor)
            if value is None:
                return
        self.consider(float(value), pl_module.network, trainer.current_epoch)
