"""The MDN's LightningModule: the exact NLL of whole trajectories under their class's mixture."""

from __future__ import annotations

from typing import Any

import lightning as L
import torch

from topotorch.errors import ConfigError
from topotorch.lowlevel.mdn.network import MDNNetwork, conditional_log_prob, mixture_log_prob

__all__ = ["OBJECTIVES", "MDNSystem"]

OBJECTIVES = ("joint", "conditional")


class MDNSystem(L.LightningModule):
    """Training and validation of an :class:`MDNNetwork`.

    ``objective="joint"``: the loss of a trajectory x (flattened, normalised)
    of class c is its negative log-likelihood under the class's K components,
    divided by T,

        -log sum_k pi_k(c) N(x | mu_k(c), W_k W_k^T + diag(d_k) + noise_var I) / T,

    exact (Woodbury, :func:`~topotorch.lowlevel.mdn.network.lowrank_log_prob`);
    ``noise_var`` (normalised units squared; 0 by default) adds the
    observation noise to the fitted density. ``objective="conditional"``:
    the NLL of the unobserved steps given the first t noisy ones,
    -log p(x_u | y_o) / (T - t), with t drawn uniformly from 0 .. T-1 per
    trajectory and step (the validation batches carry fixed horizons), the
    predictive density a query's posterior gives
    (:func:`~topotorch.lowlevel.mdn.network.conditional_log_prob`, whose
    observation noise is ``obs_var``).

    Parameters
    ----------
    network : MDNNetwork
        The model.
    learning_rate : float
        AdamW's learning rate.
    weight_decay : float
        AdamW's (decoupled) weight decay.
    noise_var : float
        Isotropic variance added in the likelihood.
    lr_patience : int
        Halve the learning rate after this many epochs without a better
        validation NLL (0: constant rate).
    objective : {"joint", "conditional"}
        The training loss.
    obs_var : float
        The observation noise of the conditional objective (normalised units).
    """

    def __init__(
        self,
        network: MDNNetwork,
        learning_rate: float = 1e-3,
        weight_decay: float = 0.0,
        noise_var: float = 0.0,
        lr_patience: int = 0,
        objective: str = "joint",
        obs_var: float = 0.0,
    ) -> None:
        super().__init__()
        if objective not in OBJECTIVES:
            raise ConfigError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        self.objective = objective
        self.obs_var = float(obs_var)
        self.network = network
        self.learning_rate = float(learning_rate)
        self.weight_decay = float(weight_decay)
        self.noise_var = float(noise_var)
        self.lr_patience = int(lr_patience)

    def nll(
        self, x: torch.Tensor, labels: torch.Tensor, horizons: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B,) NLL per step of flattened trajectories ``x`` (B, 2T) under their class.

        With ``horizons`` (B,) (the conditional objective), of the steps after
        each horizon given the noisy steps before it, per unobserved step.
        """
        out = self.network(labels)
        n_steps = x.shape[-1] // 2
        if horizons is None:
            return -mixture_log_prob(x, *out, noise=self.noise_var) / n_steps
        ll = conditional_log_prob(x, *out, n_obs=horizons, noise=self.obs_var)
        return -ll / (n_steps - horizons).to(x.dtype)

    def _horizons(self, batch: Any) -> torch.Tensor | None:
        if self.objective == "joint":
            return None
        if len(batch) > 2:
            return batch[2]
        x = batch[0]
        return torch.randint(0, x.shape[-1] // 2, (x.shape[0],), device=x.device)

    @torch.no_grad()
    def validation_nll(self, data: L.LightningDataModule) -> float:
        """The mean validation NLL of the network as it is (what ``val_nll`` logs)."""
        total, count = 0.0, 0
        for batch in data.val_dataloader():
            total += float(self.nll(batch[0], batch[1], self._horizons(batch)).sum())
            count += len(batch[0])
        return total / max(count, 1)

    def training_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        x, labels = batch[0], batch[1]
        loss = self.nll(x, labels, self._horizons(batch)).mean()
        self.log("train_nll", loss, on_step=False, on_epoch=True, batch_size=x.shape[0])
        return loss

    def validation_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        x, labels = batch[0], batch[1]
        loss = self.nll(x, labels, self._horizons(batch)).mean()
        self.log("val_nll", loss, on_step=False, on_epoch=True, batch_size=x.shape[0])
        return loss

    def configure_optimizers(self) -> Any:
        optimizer = torch.optim.AdamW(self.parameters(), lr=self.learning_rate,
                                      weight_decay=self.weight_decay)
        if self.lr_patience <= 0:
            return optimizer
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, factor=0.5, patience=self.lr_patience
        )
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "monitor": "val_nll", "interval": "epoch"},
        }
