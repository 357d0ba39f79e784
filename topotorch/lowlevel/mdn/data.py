"""LightningDataModule of the conditional MDN: windows of (prefix features, future).

A window is one track cut at one horizon (:meth:`ConditionalMDN._windows
<topotorch.lowlevel.mdn.estimator.ConditionalMDN>` builds them): a mapping of equal-length
tensors. Batches are drawn as index slices of those tensors (one gather per batch, not one
Python call per window).
"""

from __future__ import annotations

import lightning as L
import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, RandomSampler, SequentialSampler

__all__ = ["MDNDataModule", "WindowSet"]


class WindowSet(Dataset):
    """Windows as a mapping of tensors with one row each; indexed by a list of rows."""

    def __init__(self, tensors: dict[str, torch.Tensor]) -> None:
        self.tensors = tensors
        lengths = {len(v) for v in tensors.values()}
        if len(lengths) != 1:
            raise ValueError(f"window tensors of different lengths: {sorted(lengths)}")
        self.n = lengths.pop()

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, rows) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(rows, dtype=torch.long)
        return {k: v[idx] for k, v in self.tensors.items()}


class MDNDataModule(L.LightningDataModule):
    """Training and validation windows.

    Parameters
    ----------
    train, val : dict of str to Tensor
        Window tensors (``val`` may be None: no validation).
    batch_size : int
        Windows per training batch.
    seed : int
        Seeds the shuffling.
    windows_per_epoch : int or None
        An epoch draws this many training windows at random, without replacement (all of
        them when there are fewer, or with None): the cost of an epoch, and so of the
        validation between epochs, does not grow with the data.
    """

    def __init__(self, train: dict, val: dict | None, batch_size: int = 512,
                 seed: int = 0, windows_per_epoch: int | None = None) -> None:
        super().__init__()
        self.train_set = WindowSet(train)
        self.val_set = None if val is None else WindowSet(val)
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        self.windows_per_epoch = windows_per_epoch

    def _loader(self, data: WindowSet, shuffle: bool, batch_size: int) -> DataLoader:
        n = len(data) if self.windows_per_epoch is None else min(len(data),
                                                                  int(self.windows_per_epoch))
        sampler = RandomSampler(data, num_samples=n,
                                generator=torch.Generator().manual_seed(self.seed)) \
            if shuffle else SequentialSampler(data)
        return DataLoader(data, sampler=BatchSampler(sampler, batch_size, drop_last=False),
                          batch_size=None)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, True, self.batch_size)

    def val_dataloader(self) -> DataLoader:
        if self.val_set is None:
            return []  # type: ignore[return-value]
        return self._loader(self.val_set, False, max(self.batch_size, 2048))
