"""The interface every high-level predictor shares: P(h) over words and P(h | p).

A predictor learns P(h) over full h-signatures from training words. Given a
partial signature p it returns P(h | p) over its candidate words ``candidates_``:
proportional to P(h) * P(|h|) over the candidates that have p as a prefix (the
paper's length prior), or to P(h) alone with ``length_prior=False``. Words are
always reduced first, at fit and at prediction time.

Fallback: when no candidate is compatible with p, the row is the one of the
longest prefix of p that has a compatible candidate (the empty prefix is
compatible with all of them, so a row always exists); each such row is counted
in ``n_fallbacks_``.
"""

from __future__ import annotations

import math
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from numbers import Integral
from typing import Any, ClassVar

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from topotorch._params import is_integer, is_whole, ordered, validate_params
from topotorch.errors import DataError, ModelFileError
from topotorch.highlevel.tracking import WordTracker
from topotorch.io import load_component, resolve_class, save_component
from topotorch.topology.words import Word, reduce

__all__ = [
    "CANDIDATE_SETS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "HighLevelPredictor",
    "ModelFileError",
]

FORMAT_NAME = "topotorch.highlevel"
FORMAT_VERSION = 1

# what ``candidates`` may be: the distinct training words, or every reduced word
CANDIDATE_SETS = ("observed", "all")

# A row cache larger than this many floats is dropped after the batch that grew it.
_CACHE_FLOATS = 8_000_000


def _as_word(obj: Any, what: str) -> Word:
    """Reduce ``obj`` to a Word; a clear error when it is not a sequence of int letters."""
    if isinstance(obj, (str, bytes)):
        raise TypeError(f"{what} must be a sequence of int letters, got the string {obj!r}")
    try:
        letters = list(obj)
    except TypeError:
        raise TypeError(f"{what} must be a sequence of int letters, got {obj!r}") from None
    for a in letters:
        if not is_whole(a):
            raise TypeError(f"{what} = {obj!r}: letter {a!r} is not an int")
    try:
        return reduce(letters)
    except ValueError as err:
        raise DataError(f"{what} = {obj!r}: {err}") from None


def _sorted_words(words) -> list[Word]:
    """Deterministic candidate order: by length, then lexicographic."""
    return sorted(words, key=lambda w: (len(w), w))


def _count_reduced(alphabet: Sequence[int], max_len: int) -> int:
    """How many reduced words of length 0..max_len the alphabet spells."""
    letters = list(alphabet)
    index = {a: i for i, a in enumerate(letters)}
    inv = [index.get(-a, -1) for a in letters]
    counts = [1] * len(letters)  # words of length 1 ending in each letter
    total = 1 + (len(letters) if max_len >= 1 else 0)
    for _ in range(2, max_len + 1):
        s = sum(counts)
        counts = [s - (counts[inv[i]] if inv[i] >= 0 else 0) for i in range(len(letters))]
        total += sum(counts)
        if total > 10**15:  # already hopeless; avoid huge integers
            break
    return total


def _all_reduced(alphabet: Sequence[int], max_len: int) -> list[Word]:
    """Every reduced word up to ``max_len``, by length then lexicographic."""
    letters = sorted(alphabet)
    level: list[Word] = [()]
    out: list[Word] = [()]
    for _ in range(max_len):
        # Extending a sorted level by sorted letters keeps lexicographic order.
        level = [w + (a,) for w in level for a in letters if not (w and w[-1] == -a)]
        out.extend(level)
    return out


def _check_keys(d: dict, keys: Sequence[str], where: str) -> None:
    missing = [k for k in keys if k not in d]
    if missing:
        raise ModelFileError(f"{where}: missing field(s) {missing}")


def _word_list(obj: Any, where: str) -> list[Word]:
    if not isinstance(obj, (list, tuple)):
        raise ModelFileError(f"{where}: expected a list of words, got {type(obj).__name__}")
    out = []
    for w in obj:
        if not isinstance(w, (list, tuple)) or not all(
            is_integer(a) and a != 0 for a in w
        ):
            raise ModelFileError(f"{where}: {w!r} is not a word of nonzero int letters")
        out.append(tuple(w))
    return out


class HighLevelPredictor(BaseEstimator, ABC):
    """Distribution over full words h and the conditional P(h | p) given a partial p.

    Parameters (common to all predictors)
    ----------
    candidates : ``"observed"`` (the distinct reduced training words) or ``"all"``
        (every reduced word over ``alphabet_`` up to the longest training length).
    length_prior : weigh P(h) by the training length histogram P(|h|).
    uniform_at_start : for the empty partial, a uniform row over all candidates
        (the authors' variant) instead of P(h) P(|h|).
    max_candidates : with ``candidates="all"``, raise instead of enumerating more.

    Learned: ``alphabet_`` (letters, the column order of ``next_letter_proba``),
    ``candidates_`` (list of Word, by length then lexicographic),
    ``length_counts_`` ((max_len + 1,) int64: training words of each length),
    ``n_fallbacks_`` (running count of ``predict_proba`` rows that fell back).
    """

    # True for models that choose something (e.g. an early-stopping epoch) on validation
    # words: their ``_fit`` takes ``validation_words=`` (reduced, validated, or None).
    _uses_validation_words: ClassVar[bool] = False

    # what each parameter may be (scikit-learn's constraints; topotorch._params): a
    # subclass adds its own to these
    _parameter_constraints: ClassVar[dict] = {
        "candidates": [StrOptions(ordered(CANDIDATE_SETS))],
        "length_prior": ["boolean"],
        "uniform_at_start": ["boolean"],
        "max_candidates": [Interval(Integral, 1, None, closed="left")],
    }

    def __init__(
        self,
        candidates: str = "observed",
        length_prior: bool = True,
        uniform_at_start: bool = False,
        max_candidates: int = 100_000,
    ):
        self.candidates = candidates
        self.length_prior = length_prior
        self.uniform_at_start = uniform_at_start
        self.max_candidates = max_candidates

    # ------------------------------------------------------------------ model hooks
    @abstractmethod
    def _fit(self, words: list[Word]) -> None:
        """Learn from reduced words whose letters are all in ``alphabet_``.

        Models with ``_uses_validation_words = True`` also get ``validation_words``
        (a non-empty list of reduced, validated words, or None).
        """

    @abstractmethod
    def _log_prob_reduced(self, words: list[Word]) -> np.ndarray:
        """log P(h) for reduced, validated words; (N,) float64."""

    @abstractmethod
    def _next_letter_log_proba(self, prefixes: list[Word]) -> np.ndarray:
        """log P(a | prefix) for each letter of ``alphabet_``; (B, |A|) float64."""

    @abstractmethod
    def _fitted_to_dict(self) -> dict:
        """The model-specific learned state, as plain types (and tensors for torch files)."""

    @abstractmethod
    def _fitted_from_dict(self, d: dict, where: str) -> None:
        """Restore the model-specific learned state; raise ModelFileError on bad content."""

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        words: Sequence[Sequence[int]],
        alphabet: Sequence[int] | None = None,
        validation_words: Sequence[Sequence[int]] | None = None,
    ):
        """Learn P(h) from training words (reduced first). Returns self.

        ``validation_words`` are the run's validation split, for models that choose
        something while fitting (the GRU's early-stopping epoch and checkpoint, VOMP's
        word back-off). Models that choose nothing (NGram, the frequency prior) accept
        it and ignore it; models that use it
        reduce it and check its letters against the alphabet like the training words.
        None or an empty sequence means no validation words.
        """
        self._validate_params()
        if isinstance(words, (str, bytes)) or not hasattr(words, "__len__"):
            raise TypeError("words must be a sequence of words (tuples of int letters)")
        if len(words) == 0:
            raise DataError(f"{type(self).__name__}.fit: no training words")
        reduced = [_as_word(w, f"training word {i}") for i, w in enumerate(words)]
        self.alphabet_ = self._resolve_alphabet(reduced, alphabet)
        self._letter_index = {a: i for i, a in enumerate(self.alphabet_)}
        for i, w in enumerate(reduced):
            bad = [a for a in w if a not in self._letter_index]
            if bad:
                raise DataError(
                    f"training word {i} = {w} has letter(s) {bad} outside the alphabet "
                    f"{self.alphabet_}"
                )
        max_len = max(len(w) for w in reduced)
        self.length_counts_ = np.bincount(
            np.array([len(w) for w in reduced], dtype=np.int64), minlength=max_len + 1
        ).astype(np.int64)
        self.candidates_ = self._make_candidates(reduced, max_len)
        if self._uses_validation_words:
            self._fit(reduced, validation_words=self._validation_list(validation_words))
        else:
            self._fit(reduced)
        self._finalize()
        return self

    def _validation_list(self, words) -> list[Word] | None:
        """Reduced, alphabet-checked validation words; None when there are none."""
        if words is None:
            return None
        if isinstance(words, (str, bytes)) or not hasattr(words, "__len__"):
            raise TypeError("validation_words must be a sequence of words (tuples of int letters)")
        if len(words) == 0:
            return None
        out = []
        for i, w in enumerate(words):
            r = _as_word(w, f"validation word {i}")
            bad = [a for a in r if a not in self._letter_index]
            if bad:
                raise DataError(
                    f"validation word {i} = {r} has letter(s) {bad} outside the alphabet "
                    f"{self.alphabet_}"
                )
            out.append(r)
        return out

    def _validate_params(self) -> None:
        """Check the parameters against ``_parameter_constraints``: a ConfigError naming
        the key (``highlevel.<key> must be ...``). A subclass with rules that tie its
        parameters together checks them after calling this."""
        validate_params(self, "highlevel.")

    def _resolve_alphabet(self, words: list[Word], alphabet) -> tuple[int, ...]:
        if alphabet is None:
            m = max((abs(a) for w in words for a in w), default=0)
            if m == 0:
                raise ValueError(
                    "cannot infer the alphabet: every training word is empty; pass alphabet="
                )
            return tuple(range(1, m + 1)) + tuple(-k for k in range(1, m + 1))
        if isinstance(alphabet, (str, bytes)):
            raise TypeError(f"alphabet must be a sequence of int letters, got {alphabet!r}")
        letters = tuple(alphabet)
        # an empty alphabet is a scene without obstacles: every word is ()
        clean = []
        for a in letters:
            if not is_integer(a) or a == 0:
                raise ValueError(f"alphabet {letters!r}: {a!r} is not a nonzero int letter")
            clean.append(int(a))
        if len(set(clean)) != len(clean):
            raise ValueError(f"alphabet {letters!r} has repeated letters")
        return tuple(clean)

    def _make_candidates(self, words: list[Word], max_len: int) -> list[Word]:
        if self.candidates == "observed":
            return _sorted_words(set(words))
        n = _count_reduced(self.alphabet_, max_len)
        if n > self.max_candidates:
            raise ValueError(
                f"candidates='all' would enumerate {n} reduced words up to length {max_len} "
                f"over {len(self.alphabet_)} letters, more than max_candidates="
                f"{self.max_candidates}; use candidates='observed' or raise max_candidates"
            )
        return _all_reduced(self.alphabet_, max_len)

    def _finalize(self) -> None:
        """Precompute what P(h | p) needs: candidate log weights and the prefix index."""
        self.n_fallbacks_ = 0
        self._cand_index = {h: i for i, h in enumerate(self.candidates_)}
        logp = np.asarray(self._log_prob_reduced(list(self.candidates_)), dtype=np.float64)
        self._cand_log_prob = logp
        logw = logp.copy()
        if self._applies_length_prior():
            lengths = np.array([len(h) for h in self.candidates_], dtype=np.int64)
            counts = self.length_counts_[np.minimum(lengths, len(self.length_counts_) - 1)]
            counts = np.where(lengths < len(self.length_counts_), counts, 0)
            with np.errstate(divide="ignore"):
                logw = logw + np.log(counts / self.length_counts_.sum())
        self._cand_log_weight = logw
        # Every prefix of every candidate -> indices of the candidates it is a prefix of.
        groups: dict[Word, list[int]] = {}
        for i, h in enumerate(self.candidates_):
            for k in range(len(h) + 1):
                groups.setdefault(h[:k], []).append(i)
        self._prefix_groups = {
            p: np.array(ix, dtype=np.int64)
            for p, ix in groups.items()
            if np.isfinite(logw[ix]).any()  # a group only counts if it has positive mass
        }
        self._reset_cache()

    def _reset_cache(self) -> None:
        k = len(self.candidates_)
        self._cache_raw: dict[Any, int] = {}
        self._cache_reduced: dict[Word, int] = {}
        self._cache_cap = max(16, _CACHE_FLOATS // max(k, 1))
        self._cache_rows = np.zeros((16, k))
        self._cache_logrows = np.zeros((16, k))
        self._cache_fallback = np.zeros(16, dtype=bool)
        self._cache_n = 0

    def _applies_length_prior(self) -> bool:
        """Whether P(h | p) weighs P(h) by P(|h|); a model whose P(h) already holds
        the lengths says no."""
        return bool(self.length_prior)

    # ------------------------------------------------------------------ helpers
    def _check_fitted(self) -> None:
        check_is_fitted(self, "candidates_", msg="this %(name)s is not fitted yet: call fit first")

    def _validated(self, obj: Any, what: str) -> Word:
        w = _as_word(obj, what)
        bad = [a for a in w if a not in self._letter_index]
        if bad:
            raise DataError(
                f"{what} = {tuple(obj)} has letter(s) {bad} outside the alphabet {self.alphabet_}"
            )
        return w

    def _validated_list(self, words: Any, what: str) -> list[Word]:
        if isinstance(words, (str, bytes)) or not hasattr(words, "__len__"):
            raise TypeError(f"expected a sequence of {what}s, got {type(words).__name__}")
        return [self._validated(w, f"{what} {i}") for i, w in enumerate(words)]

    # ------------------------------------------------------------------ public API
    def log_prob(self, words: Sequence[Sequence[int]]) -> np.ndarray:
        """log P(h) of each (reduced) word; (N,) float64."""
        self._check_fitted()
        ws = self._validated_list(words, "word")
        if not ws:
            return np.zeros(0)
        return np.asarray(self._log_prob_reduced(ws), dtype=np.float64)

    def next_letter_proba(self, prefixes: Sequence[Sequence[int]]) -> np.ndarray:
        """P(next letter | reduced prefix), columns in ``alphabet_`` order; (B, |A|).

        For models with an end marker a row sums to 1 - P(end | prefix).
        """
        self._check_fitted()
        ps = self._validated_list(prefixes, "prefix")
        if not ps:
            return np.zeros((0, len(self.alphabet_)))
        return np.exp(self._next_letter_log_proba(ps))

    def tracker(self) -> WordTracker:
        """A fresh incremental state for one growing partial (the online predictor's).

        The default keeps the reduced partial and asks :meth:`next_letter_proba` of it;
        models with an automaton override this with a cheaper state.
        """
        self._check_fitted()
        return WordTracker(self)

    def score(self, words: Sequence[Sequence[int]]) -> float:
        """Mean log-loss -log P(h) per word, in nats (lower is better)."""
        lp = self.log_prob(words)
        if lp.size == 0:
            raise ValueError("score needs at least one word")
        return float(-lp.mean())

    def predict_proba(self, partials: Sequence[Sequence[int]]) -> np.ndarray:
        """P(h | p) for each partial; (B, len(candidates_)), rows sum to 1."""
        return self._gather(partials, log=False)

    def predict_log_proba(self, partials: Sequence[Sequence[int]]) -> np.ndarray:
        """log P(h | p); -inf exactly where predict_proba is 0 (incompatible candidates)."""
        return self._gather(partials, log=True)

    def _gather(self, partials: Any, log: bool) -> np.ndarray:
        self._check_fitted()
        if isinstance(partials, (str, bytes)) or not hasattr(partials, "__len__"):
            raise TypeError(f"partials must be a sequence of words, got {type(partials).__name__}")
        raw = self._cache_raw
        idx = np.empty(len(partials), dtype=np.int64)
        for i, p in enumerate(partials):
            if type(p) is tuple:
                key = p
            elif isinstance(p, list):
                key = tuple(p)
            elif isinstance(p, np.ndarray):
                key = tuple(p.tolist())
            else:
                key = None
            try:
                j = raw.get(key) if key is not None else None
            except TypeError:  # unhashable letters: validation below says what is wrong
                j, key = None, None
            if j is None:
                j = self._row_index(self._validated(p, f"partial {i}"))
                if key is not None:
                    raw[key] = j
            idx[i] = j
        self.n_fallbacks_ += int(self._cache_fallback[idx].sum())
        out = (self._cache_logrows if log else self._cache_rows)[idx]
        if self._cache_n > self._cache_cap or len(raw) > 4 * self._cache_cap:
            self._reset_cache()  # keeps memory bounded; rows are recomputed on demand
        return out

    def _row_index(self, p: Word) -> int:
        j = self._cache_reduced.get(p)
        if j is not None:
            return j
        log_row, fell_back = self._conditional(p)
        j = self._cache_n
        if j == len(self._cache_rows):
            grow = len(self._cache_rows)
            k = self._cache_rows.shape[1]
            self._cache_rows = np.concatenate([self._cache_rows, np.zeros((grow, k))])
            self._cache_logrows = np.concatenate([self._cache_logrows, np.zeros((grow, k))])
            self._cache_fallback = np.concatenate([self._cache_fallback, np.zeros(grow, bool)])
        self._cache_logrows[j] = log_row
        self._cache_rows[j] = np.exp(log_row)
        self._cache_fallback[j] = fell_back
        self._cache_n += 1
        self._cache_reduced[p] = j
        return j

    def _conditional(self, p: Word) -> tuple[np.ndarray, bool]:
        """log P(h | p) over the candidates and whether p needed the fallback."""
        k_len = len(p)
        while k_len > 0 and p[:k_len] not in self._prefix_groups:
            k_len -= 1
        fell_back = k_len < len(p)
        n = len(self.candidates_)
        log_row = np.full(n, -np.inf)
        if k_len == 0 and (self.uniform_at_start or () not in self._prefix_groups):
            log_row[:] = -math.log(n)
            return log_row, fell_back
        ix = self._prefix_groups[p[:k_len]]
        w = self._cand_log_weight[ix]
        m = w.max()
        log_row[ix] = w - (m + np.log(np.exp(w - m).sum()))
        return log_row, fell_back

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """The whole fitted predictor as plain data (plus tensors for torch models)."""
        self._check_fitted()
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "class": type(self).__name__,
            "module": type(self).__module__,
            "params": {k: v.item() if isinstance(v, np.generic) else v
                       for k, v in self.get_params(deep=False).items()},
            "alphabet": list(self.alphabet_),
            "candidates": [list(h) for h in self.candidates_],
            "length_counts": [int(c) for c in self.length_counts_],
            "fitted": self._fitted_to_dict(),
        }

    @classmethod
    def from_dict(cls, d: Any, where: str = "model data") -> HighLevelPredictor:
        """Rebuild a predictor from :meth:`to_dict` output; ModelFileError when it is not one."""
        if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
            raise ModelFileError(
                f"{where}: not a topotorch high-level predictor (expected format "
                f"{FORMAT_NAME!r})"
            )
        if d.get("version") != FORMAT_VERSION:
            raise ModelFileError(
                f"{where}: format version {d.get('version')!r}, this code reads version "
                f"{FORMAT_VERSION}"
            )
        _check_keys(d, ["class", "module", "params", "alphabet", "candidates", "length_counts",
                        "fitted"], where)
        name, module = d["class"], d["module"]
        # the defining module is imported on demand, from topotorch or a module the caller
        # already imported
        if not isinstance(name, str) or not isinstance(module, str) or name == "HighLevelPredictor":
            raise ModelFileError(f"{where}: unknown predictor class {name!r}")
        target = resolve_class(module, name, where, base=HighLevelPredictor)
        if not issubclass(target, cls):
            raise ModelFileError(f"{where}: holds a {name}, not a {cls.__name__}")
        params = d["params"]
        if not isinstance(params, dict):
            raise ModelFileError(f"{where}: params must be a mapping")
        params = dict(params)
        try:
            model = target(**params)
            model._validate_params()
        except (TypeError, ValueError) as err:
            raise ModelFileError(f"{where}: bad params for {name}: {err}") from None
        alphabet = d["alphabet"]
        if (
            not isinstance(alphabet, (list, tuple))
            or not all(is_integer(a) and a for a in alphabet)
            or len(set(alphabet)) != len(alphabet)
        ):
            raise ModelFileError(f"{where}: bad alphabet {alphabet!r}")
        model.alphabet_ = tuple(alphabet)
        model._letter_index = {a: i for i, a in enumerate(model.alphabet_)}
        model.candidates_ = _word_list(d["candidates"], f"{where}: candidates")
        if not model.candidates_ or any(
            a not in model._letter_index for h in model.candidates_ for a in h
        ):
            raise ModelFileError(f"{where}: candidates empty or outside the alphabet")
        lc = d["length_counts"]
        if (
            not isinstance(lc, (list, tuple))
            or not lc
            or not all(is_integer(c, 0) for c in lc)
            or sum(lc) == 0
        ):
            raise ModelFileError(f"{where}: bad length_counts {lc!r}")
        model.length_counts_ = np.array(lc, dtype=np.int64)
        if not isinstance(d["fitted"], dict):
            raise ModelFileError(f"{where}: fitted state must be a mapping")
        try:
            model._fitted_from_dict(d["fitted"], where)
        except ModelFileError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, RuntimeError) as err:
            raise ModelFileError(f"{where}: bad fitted state for {name}: {err}") from None
        model._finalize()
        return model

    def save(self, path: str | os.PathLike) -> None:
        """Write the fitted predictor to one model file (:func:`topotorch.io.save_component`)."""
        self._check_fitted()
        save_component(path, self)

    @classmethod
    def load(cls, path: str | os.PathLike) -> HighLevelPredictor:
        """Read a file written by :meth:`save`; ModelFileError names the file when it is bad."""
        return load_component(path, cls)
