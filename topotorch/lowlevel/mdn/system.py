"""The conditional MDN's LightningModule: the exact log-likelihood of the future."""

from __future__ import annotations

from typing import Any

import lightning as L
import torch

from topotorch.lowlevel.mdn.network import (
    ConditionalMDNNetwork,
    future_log_prob,
    mixture_log_weights,
)

__all__ = ["OBJECTIVES", "ConditionalMDNSystem", "window_log_likelihood"]

# marginal: log p(u | prefix) under the whole mixture; joint: log p(u, h | prefix) of the
# track's own class h (a class's components then model that class's futures)
OBJECTIVES = ("marginal", "joint")


def window_log_likelihood(network: ConditionalMDNNetwork, batch: dict,
                          objective: str = "marginal") -> torch.Tensor:
    """(B,) log-likelihood of each window's future (normalised units), per coordinate.

    ``batch`` holds ``features``, ``coef``, ``mask``, ``n_future``, ``perp2``, ``class_log_prior``
    (B, C) and ``label`` (B,) (:meth:`ConditionalMDN._windows`).
    """
    out = network(batch["features"])
    lp = future_log_prob(out, batch["coef"], batch["mask"], batch["n_future"], batch["perp2"])
    log_w = mixture_log_weights(out, batch["class_log_prior"])
    if objective == "joint":
        # log P(h | p, prefix) + log p(u | h, prefix), h the track's own class
        own = out.component_class[None, :] == batch["label"][:, None]
        ll = torch.where(own, log_w + lp, -torch.inf).logsumexp(-1)
    else:
        ll = (log_w + lp).logsumexp(-1)
    return ll / (2.0 * batch["n_future"]).to(ll.dtype)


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
