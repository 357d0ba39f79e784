"""A known word source for tests and benchmarks: a seeded order-k Markov chain over letters.

Each context of the ``order`` previous symbols (the start marker padding the
left) has its own next-letter distribution, drawn from a Dirichlet; a letter is
never followed by its inverse, so every sampled word is already reduced. A word
ends before each letter with probability ``p_end`` (or at ``max_len``).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import product

import numpy as np

from topotorch.topology.words import Word

__all__ = ["MarkovWordSource"]


class MarkovWordSource:
    """Order-``order`` Markov source over ``alphabet`` with exact log-probabilities."""

    def __init__(
        self,
        alphabet: Sequence[int],
        order: int = 2,
        concentration: float = 0.3,
        p_end: float = 0.2,
        max_len: int = 12,
        seed: int = 0,
    ):
        if order < 0 or not 0 < p_end < 1 or concentration <= 0 or max_len < 0:
            raise ValueError(
                f"need order >= 0, 0 < p_end < 1, concentration > 0, max_len >= 0; got "
                f"{order}, {p_end}, {concentration}, {max_len}"
            )
        self.alphabet = tuple(int(a) for a in alphabet)
        self.order = order
        self.p_end = p_end
        self.max_len = max_len
        rng = np.random.default_rng(seed)
        letters = np.array(self.alphabet)
        self.table: dict[tuple[int, ...], np.ndarray] = {}
        # 0 pads contexts on the left (before the first letter)
        for ctx in product((0, *self.alphabet), repeat=order):
            p = rng.dirichlet(np.full(len(letters), concentration))
            if ctx and ctx[-1] != 0:
                p[letters == -ctx[-1]] = 0.0  # keep words reduced
            total = p.sum()
            self.table[ctx] = p / total if total > 0 else np.where(letters != -ctx[-1], 1.0, 0.0)
        for ctx, p in self.table.items():
            if p.sum() != 1.0:
                self.table[ctx] = p / p.sum()

    def _context(self, w: Sequence[int]) -> tuple[int, ...]:
        if self.order == 0:
            return ()
        padded = (0,) * self.order + tuple(w)
        return padded[len(padded) - self.order :]

    def sample(self, n: int, seed: int = 0) -> list[Word]:
        """``n`` words drawn with a seeded generator."""
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(n):
            w: list[int] = []
            while len(w) < self.max_len and rng.random() >= self.p_end:
                p = self.table[self._context(w)]
                w.append(self.alphabet[int(rng.choice(len(p), p=p))])
            out.append(tuple(w))
        return out

    def log_prob(self, words: Sequence[Sequence[int]]) -> np.ndarray:
        """Exact log-probability of each word under the source."""
        index = {a: i for i, a in enumerate(self.alphabet)}
        out = np.empty(len(words))
        for i, w in enumerate(words):
            lp = 0.0
            for t, a in enumerate(w):
                p = self.table[self._context(w[:t])][index[a]]
                with np.errstate(divide="ignore"):
                    lp += np.log(1 - self.p_end) + np.log(p)
            if len(w) < self.max_len:
                lp += np.log(self.p_end)
            out[i] = lp
        return out
