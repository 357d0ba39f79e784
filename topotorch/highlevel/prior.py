"""The ablation floor of the high level: training frequencies, no sequence model.

P(h) is the share of training tracks whose reduced word is h (add-k smoothed over
the candidates), and P(h | p) is proportional to P(h) over the candidates that have
p as a prefix. It knows which classes are common and which a partial signature
rules out, nothing about how one letter follows another: a sequence model earns
its place by beating it in the log-loss of the true class.
"""

from __future__ import annotations

import math
from numbers import Real
from typing import ClassVar

import numpy as np
from sklearn.utils._param_validation import Interval

from topotorch._params import is_integer
from topotorch.errors import ModelFileError
from topotorch.highlevel.base import HighLevelPredictor
from topotorch.topology.words import Word

__all__ = ["FrequencyPrior"]


class FrequencyPrior(HighLevelPredictor):
    """P(h | p) proportional to the training frequency of h among candidates extending p.

    Parameters
    ----------
    k : float, default 0.0
        Add-k pseudo-count per candidate (0: the plain frequencies; > 0 gives
        every candidate of ``candidates="all"`` some mass).
    candidates, length_prior, uniform_at_start, max_candidates
        As for every :class:`~topotorch.highlevel.base.HighLevelPredictor`;
        ``length_prior`` defaults to False here, since the frequencies of whole
        words already hold their lengths.

    Attributes
    ----------
    counts_ : dict of Word to int
        Training tracks per reduced word.
    """

    def __init__(
        self,
        k: float = 0.0,
        candidates: str = "observed",
        length_prior: bool = False,
        uniform_at_start: bool = False,
        max_candidates: int = 100_000,
    ):
        super().__init__(
            candidates=candidates,
            length_prior=length_prior,
            uniform_at_start=uniform_at_start,
            max_candidates=max_candidates,
        )
        self.k = k

    _parameter_constraints: ClassVar[dict] = {
        **HighLevelPredictor._parameter_constraints,
        "k": [Interval(Real, 0, None, closed="left")],  # the add-k pseudo-count
    }

    def _fit(self, words: list[Word]) -> None:
        counts: dict[Word, int] = {}
        for w in words:
            counts[w] = counts.get(w, 0) + 1
        self.counts_ = counts
        self._set_totals()

    def _set_totals(self) -> None:
        self._total = float(sum(self.counts_.values())) + float(self.k) * len(self.candidates_)

    def _log_prob_reduced(self, words: list[Word]) -> np.ndarray:
        mass = np.array([self.counts_.get(w, 0) + float(self.k) for w in words], dtype=np.float64)
        with np.errstate(divide="ignore"):
            return np.log(mass / self._total)

    def _next_letter_log_proba(self, prefixes: list[Word]) -> np.ndarray:
        """log P(next letter a | p): the candidates' mass extending p by a over all of p's
        (the rest is the chance that the word ends at p); uniform where p has no mass."""
        probs = np.exp(self._log_prob_reduced(list(self.candidates_)))
        out = np.empty((len(prefixes), len(self.alphabet_)))
        for i, p in enumerate(prefixes):
            n = len(p)
            ext = np.zeros(len(self.alphabet_))
            total = 0.0
            for h, q in zip(self.candidates_, probs, strict=True):
                if len(h) >= n and h[:n] == p:
                    total += q
                    if len(h) > n:
                        ext[self._letter_index[h[n]]] += q
            with np.errstate(divide="ignore"):
                out[i] = np.log(ext / total) if total > 0 else -math.log(len(self.alphabet_))
        return out

    def _fitted_to_dict(self) -> dict:
        keys = sorted(self.counts_, key=lambda w: (len(w), w))
        return {"words": [list(w) for w in keys], "counts": [int(self.counts_[w]) for w in keys]}

    def _fitted_from_dict(self, d: dict, where: str) -> None:
        words, counts = d.get("words"), d.get("counts")
        if not isinstance(words, list) or not isinstance(counts, list) \
                or len(words) != len(counts):
            raise ModelFileError(f"{where}: frequency prior words and counts do not match")
        out = {}
        for w, c in zip(words, counts, strict=True):
            if not isinstance(w, list) or not all(a in self._letter_index for a in w) \
                    or not is_integer(c, 0):
                raise ModelFileError(f"{where}: bad frequency prior entry {w!r}: {c!r}")
            out[tuple(w)] = c
        self.counts_ = out
        self._set_totals()
