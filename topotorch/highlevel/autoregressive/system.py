"""The GRU's LightningModule: per-token cross-entropy, held-out log-loss per word."""

from __future__ import annotations

import lightning as L
import torch
from torch.nn import functional as F

from topotorch.highlevel.autoregressive.network import IGNORE, SignatureGRU

__all__ = ["AutoregressiveSystem"]


def _nll_sum(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    return F.cross_entropy(
        logits.reshape(-1, logits.shape[-1]), targets.reshape(-1), ignore_index=IGNORE,
        reduction="sum",
    )


class AutoregressiveSystem(L.LightningModule):
    """Training system: per-token cross-entropy; held-out log-loss per word as ``val_logloss``.

    The checkpoint of :func:`topotorch._lightning.fit_system` keeps the best epoch;
    ``history`` records each epoch's value in float64.

    Parameters
    ----------
    network : SignatureGRU
        The model.
    learning_rate : float
        Adam's learning rate.
    weight_decay : float
        Adam's (L2) weight decay.

    Attributes
    ----------
    history : dict of int to float
        ``val_logloss`` (nats per word) after each validation epoch, by epoch.
    """

    def __init__(self, network: SignatureGRU, learning_rate: float = 0.01,
                 weight_decay: float = 0.0):
        super().__init__()
        self.network = network
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.history: dict[int, float] = {}
        self._val_sum = 0.0
        self._val_words = 0

    def training_step(self, batch, batch_idx):
        inputs, targets = batch
        n_tokens = (targets != IGNORE).sum().clamp(min=1)
        loss = _nll_sum(self.network(inputs), targets) / n_tokens
        self.log("train_loss", loss, on_step=False, on_epoch=True, batch_size=len(inputs))
        return loss

    def on_validation_epoch_start(self) -> None:
        self._val_sum, self._val_words = 0.0, 0

    def validation_step(self, batch, batch_idx):
        inputs, targets = batch
        self._val_sum += float(_nll_sum(self.network(inputs), targets))
        self._val_words += len(inputs)

    def on_validation_epoch_end(self) -> None:
        value = self._val_sum / max(self._val_words, 1)
        self.history[int(self.current_epoch)] = value
        self.log("val_logloss", value)

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=self.learning_rate,
                                weight_decay=self.weight_decay)
