"""LightningDataModule for :class:`~topotorch.lowlevel.mdn.ClassConditionedMDN`.

Holds normalised trajectories and class indices, split once (seeded) into a
training and a validation part. Training horizons are drawn per sample inside
the training step; validation horizons are drawn once here so that the
validation NLL that early stopping watches is the same quantity every epoch.
"""

from __future__ import annotations

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, TensorDataset

VAL_HORIZONS = 4  # horizons drawn per validation trajectory


class MDNDataModule(L.LightningDataModule):
    """Trajectories ``X`` (N, T, 2), already normalised, and class indices ``labels`` (N,)."""

    def __init__(
        self,
        X: np.ndarray,
        labels: np.ndarray,
        batch_size: int = 64,
        val_fraction: float = 0.2,
        seed: int = 0,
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
        rng = np.random.default_rng(self.seed)
        order = rng.permutation(n)
        n_val = int(round(val_fraction * n))
        # Keep at least one training sample; a validation part that small is no use anyway.
        n_val = min(n_val, n - 1)
        val_idx, train_idx = np.sort(order[:n_val]), np.sort(order[n_val:])
        x = torch.as_tensor(X, dtype=torch.float32)
        y = torch.as_tensor(labels, dtype=torch.long)
        self.train_set = TensorDataset(x[train_idx], y[train_idx])
        self.val_set: TensorDataset | None = None
        if n_val > 0:
            # Several horizons per validation trajectory: a steadier signal for early stopping.
            reps = VAL_HORIZONS
            horizons = rng.integers(0, n_steps + 1, size=n_val * reps)
            self.val_set = TensorDataset(
                x[val_idx].repeat(reps, 1, 1),
                y[val_idx].repeat(reps),
                torch.as_tensor(horizons, dtype=torch.long),
            )

    @property
    def has_validation(self) -> bool:
        return self.val_set is not None

    def train_dataloader(self) -> DataLoader:
        gen = torch.Generator().manual_seed(self.seed)
        return DataLoader(self.train_set, batch_size=self.batch_size, shuffle=True, generator=gen)

    def val_dataloader(self) -> DataLoader:
        if self.val_set is None:
            return []  # type: ignore[return-value]
        # One batch when it fits: validation is cheap and the per-batch overhead is not.
        return DataLoader(self.val_set, batch_size=max(self.batch_size, 1024), shuffle=False)
