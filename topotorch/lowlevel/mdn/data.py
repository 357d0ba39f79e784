"""LightningDataModule of :class:`~topotorch.lowlevel.mdn.ClassConditionedMDN`.

Holds normalised whole trajectories and their class indices, and a validation
part: the given validation tracks (``X_val``, ``labels_val``: the run's
validation split) or, without them, a seeded ``val_fraction`` of the
training tracks.
"""

from __future__ import annotations

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, TensorDataset

__all__ = ["MDNDataModule"]


class MDNDataModule(L.LightningDataModule):
    """Trajectories ``X`` (N, T, 2), already normalised, and class indices ``labels`` (N,).

    Parameters
    ----------
    X : ndarray of shape (N, T, 2)
        Normalised training trajectories.
    labels : ndarray of shape (N,)
        Their class indices.
    batch_size : int
        Training batch size.
    val_fraction : float
        Without ``X_val``: the seeded share of ``X`` held out for validation.
    seed : int
        Seeds the holdout and the shuffling.
    X_val, labels_val : ndarray of shape (M, T, 2) and (M,), optional
        Validation tracks: every training track then trains and these validate.
    val_horizons : int
        0: validation batches are ``(x, labels)``; n > 0: each validation track
        is repeated n times with a horizon (observed steps, 0 .. T-1) drawn
        once, seeded, and batches are ``(x, labels, horizons)``: the same
        conditional NLL every epoch.

    Attributes
    ----------
    validation_source : str
        ``"validation"`` (``X_val``), ``"holdout"`` (``val_fraction``) or ``"none"``.
    val_tracks : Tensor of shape (M, 2T)
        The validation tracks, flattened, each once.
    """

    def __init__(
        self,
        X: np.ndarray,
        labels: np.ndarray,
        batch_size: int = 64,
        val_fraction: float = 0.2,
        seed: int = 0,
        X_val: np.ndarray | None = None,
        labels_val: np.ndarray | None = None,
        val_horizons: int = 0,
    ) -> None:
        super().__init__()
        if X.ndim != 3 or X.shape[-1] != 2:
            raise ValueError(f"X must have shape (N, T, 2), got {X.shape}")
        if len(labels) != len(X):
            raise ValueError(f"{len(labels)} labels for {len(X)} trajectories")
        if not 0.0 <= val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        n, n_steps = X.shape[0], X.shape[1]
        x = torch.as_tensor(X, dtype=torch.float32).reshape(n, 2 * n_steps)
        y = torch.as_tensor(labels, dtype=torch.long)
        if X_val is not None and len(X_val) > 0:
            if X_val.ndim != 3 or X_val.shape[1:] != X.shape[1:]:
                raise ValueError(f"X_val must have shape (M, {n_steps}, 2), got {X_val.shape}")
            if labels_val is None or len(labels_val) != len(X_val):
                raise ValueError("X_val needs one label per trajectory")
            self.train_set = TensorDataset(x, y)
            x_val = torch.as_tensor(X_val, dtype=torch.float32).reshape(len(X_val), -1)
            y_val = torch.as_tensor(labels_val, dtype=torch.long)
            self.validation_source = "validation"
        else:
            order = np.random.default_rng(self.seed).permutation(n)
            # keep at least one training track; a validation part that small is no use anyway
            n_val = min(int(round(val_fraction * n)), n - 1)
            val_idx, train_idx = np.sort(order[:n_val]), np.sort(order[n_val:])
            self.train_set = TensorDataset(x[train_idx], y[train_idx])
            x_val, y_val = x[val_idx], y[val_idx]
            self.validation_source = "holdout" if n_val > 0 else "none"
        self.val_tracks = x_val  # (M, 2T) each validation track once
        self.val_set: TensorDataset | None = None
        if len(x_val) > 0 and val_horizons > 0:
            reps = int(val_horizons)
            draw = np.random.default_rng([self.seed, 1]).integers(0, n_steps, len(x_val) * reps)
            self.val_set = TensorDataset(x_val.repeat(reps, 1), y_val.repeat(reps),
                                         torch.as_tensor(draw, dtype=torch.long))
        elif len(x_val) > 0:
            self.val_set = TensorDataset(x_val, y_val)

    @property
    def has_validation(self) -> bool:
        return self.val_set is not None

    def train_dataloader(self) -> DataLoader:
        gen = torch.Generator().manual_seed(self.seed)
        return DataLoader(self.train_set, batch_size=self.batch_size, shuffle=True, generator=gen)

    def val_dataloader(self) -> DataLoader:
        if self.val_set is None:
            return []  # type: ignore[return-value]
        # one batch when it fits: validation is cheap and the per-batch overhead is not
        return DataLoader(self.val_set, batch_size=max(self.batch_size, 1024), shuffle=False)
