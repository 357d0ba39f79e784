"""The GRU itself: embedding -> GRU -> linear logits over the letters and the end token;
and its input, token sequences padded to one length."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["IGNORE", "SignatureGRU", "pad_batch"]


class SignatureGRU(nn.Module):
    """Embedding -> GRU -> linear logits over the letters and the end token.

    Token ids: the letters ``0 .. n_letters - 1``, end ``n_letters``, start
    ``n_letters + 1`` and padding ``n_letters + 2`` (the last two are inputs only).

    Parameters
    ----------
    n_letters : int
        |A|, the size of the alphabet.
    embedding_dim : int
        Size of the token embedding.
    hidden_size : int
        Width of the GRU's state.
    num_layers : int
        Stacked GRU layers.

    Attributes
    ----------
    embed : nn.Embedding
        |A| + 3 tokens, the padding one fixed at zero.
    gru : nn.GRU
        ``batch_first``.
    out : nn.Linear
        The state to |A| + 1 logits (the letters and the end token).
    """

    def __init__(self, n_letters: int, embedding_dim: int = 16, hidden_size: int = 32,
                 num_layers: int = 1):
        super().__init__()
        self.n_letters = n_letters
        self.embed = nn.Embedding(n_letters + 3, embedding_dim, padding_idx=n_letters + 2)
        self.gru = nn.GRU(embedding_dim, hidden_size, num_layers=num_layers, batch_first=True)
        self.out = nn.Linear(hidden_size, n_letters + 1)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, T) input tokens -> (B, T, |A| + 1) logits of the next token."""
        h, _ = self.gru(self.embed(tokens))
        return self.out(h)


IGNORE = -100  # target value cross_entropy skips


def pad_batch(pairs: list[tuple[list[int], list[int]]], pad: int):
    """(inputs, targets) lists -> (B, T) int64 tensors, inputs padded with ``pad``."""
    T = max(len(x) for x, _ in pairs)
    inputs = torch.full((len(pairs), T), pad, dtype=torch.int64)
    targets = torch.full((len(pairs), T), IGNORE, dtype=torch.int64)
    for i, (x, y) in enumerate(pairs):
        inputs[i, : len(x)] = torch.tensor(x, dtype=torch.int64)
        targets[i, : len(y)] = torch.tensor(y, dtype=torch.int64)
    return inputs, targets
