"""Fixed-order n-gram model over letters with start and end markers.

A word h = (h1..hm) is the token sequence (^ x (n-1), h1, ..., hm, $); P(h) is the
product of P(token | previous n-1 tokens) over h1..hm and the end marker $, so P is
a distribution over all finite letter sequences.

Smoothing is add-k *interpolated* with the next lower order (a Dirichlet prior
centred on the lower-order distribution, k pseudo-counts per predicted symbol):

    P_j(a | c) = (F(c, a) + k |V| P_{j-1}(a | c')) / (F(c) + k |V|),

where c is a context of j tokens, c' is c without its oldest token, V is the
alphabet plus $, and P_{-1} is uniform over V. The unigram level is plain add-k.
An unseen context (F(c) = 0) predicts exactly like its shorter context.
"""

from __future__ import annotations

from numbers import Integral, Real
from typing import ClassVar

import numpy as np
from sklearn.utils._param_validation import Interval

from topotorch.errors import ModelFileError
from topotorch.highlevel.base import HighLevelPredictor
from topotorch.topology.words import Word

__all__ = ["NGram"]

START = 0  # the start marker inside stored contexts; 0 is never a letter


class NGram(HighLevelPredictor):
    """Order-``n`` Markov model over letters (``n - 1`` letters of context).

    Parameters: ``n`` (the order: 1 is order 0, the unigram), ``k`` (add-k pseudo-count),
    plus the common ones of :class:`HighLevelPredictor`.

    ``fit(words, alphabet=None, validation_words=None)``: ``validation_words`` is
    accepted and ignored: nothing of this model is chosen while fitting.

    Learned: ``counts_`` ({context tuple: (|A| + 1,) int64 counts}, the last column
    for the end marker; contexts are oldest first with ``0`` for the start marker).
    """

    def __init__(
        self,
        n: int = 3,
        k: float = 0.5,
        candidates: str = "observed",
        length_prior: bool = True,
        uniform_at_start: bool = False,
        max_candidates: int = 100_000,
    ):
        super().__init__(
            candidates=candidates,
            length_prior=length_prior,
            uniform_at_start=uniform_at_start,
            max_candidates=max_candidates,
        )
        self.n = n
        self.k = k

    _parameter_constraints: ClassVar[dict] = {
        **HighLevelPredictor._parameter_constraints,
        "n": [Interval(Integral, 1, None, closed="left")],
        "k": [Interval(Real, 0, None, closed="neither")],
    }

    def _fit(self, words: list[Word]) -> None:
        n, V = int(self.n), len(self.alphabet_) + 1
        li = self._letter_index
        end = V - 1
        counts: dict[tuple[int, ...], np.ndarray] = {}
        for w in words:
            seq = [START] * (n - 1) + list(w)
            toks = [li[a] for a in w] + [end]
            for i, tok in enumerate(toks):
                hist = seq[i : i + n - 1]  # the n-1 symbols before token i
                for j in range(n):
                    c = tuple(hist[len(hist) - j :]) if j else ()
                    row = counts.get(c)
                    if row is None:
                        row = counts[c] = np.zeros(V, dtype=np.int64)
                    row[tok] += 1
        self.counts_ = counts
        self._dist_cache: dict[tuple[int, ...], np.ndarray] = {}

    def _log_dist(self, context: tuple[int, ...]) -> np.ndarray:
        """log P(. | context) over the alphabet plus $, for a context of n-1 symbols."""
        got = self._dist_cache.get(context)
        if got is not None:
            return got
        V = len(self.alphabet_) + 1
        kv = float(self.k) * V
        p = np.full(V, 1.0 / V)
        for j in range(len(context) + 1):
            c = context[len(context) - j :] if j else ()
            row = self.counts_.get(c)
            if row is not None:
                p = (row + kv * p) / (row.sum() + kv)
        out = np.log(p)
        self._dist_cache[context] = out
        return out

    def _context(self, history: Word) -> tuple[int, ...]:
        m = int(self.n) - 1
        if m == 0:
            return ()
        padded = (START,) * m + tuple(history)
        return padded[len(padded) - m :]

    def _log_prob_reduced(self, words: list[Word]) -> np.ndarray:
        li, end = self._letter_index, len(self.alphabet_)
        out = np.empty(len(words))
        for i, w in enumerate(words):
            total = 0.0
            for t in range(len(w) + 1):
                tok = li[w[t]] if t < len(w) else end
                total += self._log_dist(self._context(w[:t]))[tok]
            out[i] = total
        return out

    def _next_letter_log_proba(self, prefixes: list[Word]) -> np.ndarray:
        nA = len(self.alphabet_)
        return np.stack([self._log_dist(self._context(p))[:nA] for p in prefixes])

    def end_proba(self, prefixes) -> np.ndarray:
        """P(end of word | reduced prefix); (B,)."""
        self._check_fitted()
        ps = self._validated_list(prefixes, "prefix")
        return np.array([np.exp(self._log_dist(self._context(p))[-1]) for p in ps])

    def _fitted_to_dict(self) -> dict:
        keys = sorted(self.counts_, key=lambda c: (len(c), c))
        return {
            "contexts": [list(c) for c in keys],
            "counts": [self.counts_[c].tolist() for c in keys],
        }

    def _fitted_from_dict(self, d: dict, where: str) -> None:
        ctxs, rows = d["contexts"], d["counts"]
        V = len(self.alphabet_) + 1
        if not isinstance(ctxs, list) or not isinstance(rows, list) or len(ctxs) != len(rows):
            raise ModelFileError(f"{where}: n-gram contexts and counts do not match")
        counts = {}
        for c, row in zip(ctxs, rows, strict=True):
            ok = (
                isinstance(c, list)
                and len(c) <= int(self.n) - 1
                and all(isinstance(a, int) and (a == START or a in self._letter_index) for a in c)
                and isinstance(row, list)
                and len(row) == V
                and all(isinstance(x, int) and x >= 0 for x in row)
            )
            if not ok:
                raise ModelFileError(f"{where}: bad n-gram context {c!r}: {row!r}")
            counts[tuple(c)] = np.array(row, dtype=np.int64)
        if () not in counts:
            raise ModelFileError(f"{where}: n-gram counts lack the empty context")
        self.counts_ = counts
        self._dist_cache = {}
