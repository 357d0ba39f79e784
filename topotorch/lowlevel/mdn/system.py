"""The conditional MDN's LightningModule: the exact log-likelihood of the future."""

from __future__ import annotations

from typing import Any

import lightning as L
import torch

from topotorch.lowlevel.mdn.network import ConditionalMDNNetwork, window_log_likelihood

__all__ = ["ConditionalMDNSystem"]


class ConditionalMDNSystem(L.LightningModule):
    """Trains a :class:`ConditionalMDNNetwork` on windows (prefix, future).

    The loss is the negative log-likelihood of each window's future per coordinate
    (``objective``); ``val_nll`` is always the marginal one, the predictive score every
    choice is made by, in nats per coordinate of metres (``offset`` adds log(scale)),
    logged after every validation epoch.

    Parameters
    ----------
    network : ConditionalMDNNetwork
        The model.
    learning_rate, weight_decay : float
        AdamW's.
    objective : {"marginal", "joint"}
        The training loss.
    offset : float
        log of the length scale: normalised nats to nats of metres.
    """

    def __init__(self, network: ConditionalMDNNetwork, learning_rate: float = 3e-3,
                 weight_decay: float = 1e-4, objective: str = "marginal",
                 offset: float = 0.0) -> None:
        super().__init__()
        self.network = network
        self.learning_rate = float(learning_rate)
        self.weight_decay = float(weight_decay)
        self.objective = objective
        self.offset = float(offset)

    def training_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        loss = -window_log_likelihood(self.network, batch, self.objective).mean()
        self.log("train_nll", loss + self.offset, on_step=False, on_epoch=True,
                 batch_size=len(batch["coef"]))
        return loss

    def validation_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        nll = -window_log_likelihood(self.network, batch, "marginal").mean()
        self.log("val_nll", nll + self.offset, on_step=False, on_epoch=True,
                 batch_size=len(batch["coef"]))
        return nll

    def configure_optimizers(self) -> Any:
        return torch.optim.AdamW(self.parameters(), lr=self.learning_rate,
                                 weight_decay=self.weight_decay)
