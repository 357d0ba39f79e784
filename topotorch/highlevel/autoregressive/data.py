"""The GRU's batches: padded (inputs, targets) token sequences of words."""

from __future__ import annotations

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from topotorch.highlevel.autoregressive.network import IGNORE, pad_batch

__all__ = ["IGNORE", "WordDataModule", "pad_batch"]


class _Collate:
    def __init__(self, pad: int):
        self.pad = pad

    def __call__(self, pairs):
        return pad_batch(pairs, self.pad)


class WordDataModule(L.LightningDataModule):
    """Training and validation (inputs, targets) token sequences.

    With ``val_pairs`` (the run's validation words, non-empty) every training pair
    trains and validation (early stopping, the best checkpoint) uses exactly
    ``val_pairs``: ``validation_source == "validation"``. Without them a seeded
    ``val_fraction`` of the training pairs is held out for validation and the rest
    trains: ``validation_source == "holdout"``; with fewer than 2 training pairs the
    held-out set is the training set (nothing to split).

    Parameters
    ----------
    pairs : list of (list of int, list of int)
        The training words as (inputs, targets) token lists.
    pad : int
        The padding token of the inputs.
    batch_size : int
        Training batch size (validation batches: at least 512).
    val_fraction : float
        Without ``val_pairs``: the share of ``pairs`` held out for validation.
    seed : int
        Seeds the hold-out and the order of the training batches.
    val_pairs : list of (list of int, list of int), optional
        The validation words; None or empty: the hold-out.

    Attributes
    ----------
    validation_source : {"validation", "holdout"}
        What validates.
    train_pairs, val_pairs : list
        After :meth:`setup`: what trains and what validates.
    """

    def __init__(
        self,
        pairs: list[tuple[list[int], list[int]]],
        pad: int,
        batch_size: int = 128,
        val_fraction: float = 0.1,
        seed: int = 0,
        val_pairs: list[tuple[list[int], list[int]]] | None = None,
    ):
        super().__init__()
        self.pairs = pairs
        self.pad = pad
        self.batch_size = batch_size
        self.val_fraction = val_fraction
        self.seed = seed
        self.given_val_pairs = list(val_pairs) if val_pairs else None
        self.validation_source = "validation" if self.given_val_pairs else "holdout"

    def setup(self, stage: str | None = None) -> None:
        if self.given_val_pairs is not None:
            self.train_pairs = list(self.pairs)
            self.val_pairs = list(self.given_val_pairs)
            return
        n = len(self.pairs)
        perm = np.random.default_rng(self.seed).permutation(n)
        n_val = min(n - 1, max(1, int(round(self.val_fraction * n)))) if n >= 2 else 0
        if n_val == 0:
            self.train_pairs = self.val_pairs = list(self.pairs)
        else:
            self.val_pairs = [self.pairs[i] for i in np.sort(perm[:n_val])]
            self.train_pairs = [self.pairs[i] for i in np.sort(perm[n_val:])]

    def train_dataloader(self) -> DataLoader:
        return DataLoader(
            self.train_pairs,
            batch_size=self.batch_size,
            shuffle=True,
            generator=torch.Generator().manual_seed(self.seed),
            collate_fn=_Collate(self.pad),
        )

    def val_dataloader(self) -> DataLoader:
        return DataLoader(
            self.val_pairs, batch_size=max(self.batch_size, 512), collate_fn=_Collate(self.pad)
        )
