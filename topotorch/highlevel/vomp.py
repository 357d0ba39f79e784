"""Variable-order Markov process over letters: a prediction suffix tree and its automaton.

Semantics (the paper's Algorithm 1 after Ron, Singer & Tishby):

- A word h = (h1..hm) has P(h) = prod_i P(h_i | s_i), where s_i is the longest
  suffix of (^, h1, ..., h_{i-1}) that is a node of the tree; ``^`` marks the
  start, so the ``(^,)`` context is estimated from the first letters of all
  training words, and the empty context counts every position. There is no end
  marker: summed over all letter sequences of one fixed length, P is 1.
- Counts are Laplace-smoothed: P(a | s) = (F(a|s) + 1) / (sum_b F(b|s) + |A|).
- P(s), the weight in the growth test, is the fraction of the training positions
  (letters) whose context ends with s: F(s) / N. Contexts s with 1 <= |s| <= L and
  P(s) >= epsilon are examined (``^`` counts as one symbol of a context); s joins
  the tree, with every suffix of it, when P(s) * KL(P(.|s) || P(.|suffix(s))) >=
  epsilon, suffix(s) being s without its oldest symbol.
- The grown tree is then closed under dropping the newest symbol (and the oldest),
  so that its nodes are the states of a complete automaton: from state s, letter a
  leads to the longest suffix of s·a that is a state. An added node predicts with
  the distribution of its longest suffix in the grown tree, so P(h) is the same
  through the tree and through the automaton.

Word-level back-off (``word_concentration`` beta, finite): P(h) is a Dirichlet-process
estimate over whole words with the VOMP as its base measure,

    P(h) = (c(h) + beta * B(h)) / (N + beta),   B(h) = P_VOMP(h) * P(|h|),

c(h) being the training tracks of word h out of N and P(|h|) the training length
histogram. A frequent word keeps its own frequency (which no Markov model of bounded
order reproduces), and beta / (N + beta) of the mass goes to words by the sequence
model, seen or not. beta = inf is the paper's VOMP (P(h) = P_VOMP(h), the length prior
applied by the common ``length_prior``); beta = 0 is the frequency prior. ``"auto"``
chooses beta from :data:`WORD_CONCENTRATION_GRID` by the log-loss of held-out words
given their own prefixes, -log P(h | h[:k]), the high level's prediction task: the
validation words under this fit, and every training word under a refit without its
fold (``word_concentration_folds``), all prefixes weighted alike. The rule is every
choice's (:class:`~topotorch.selection.PredictiveSearch`): the best mean, unless a
larger beta is within one standard error of it (per prefix); the larger beta is the
simpler, the nearer to the sequence model alone.

Contexts are tuples in time order (oldest first); ``START`` (0) stands for ``^``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Integral, Real
from typing import ClassVar

import numpy as np
from scipy.special import logsumexp
from sklearn.base import clone
from sklearn.model_selection import KFold
from sklearn.utils._param_validation import Interval, StrOptions

from topotorch._params import SEED, is_integer, satisfies
from topotorch.errors import ModelFileError
from topotorch.highlevel.base import HighLevelPredictor
from topotorch.highlevel.tracking import AutomatonTracker, WordTracker
from topotorch.selection import PredictiveSearch
from topotorch.topology.words import Word

__all__ = ["START", "VOMP", "WORD_CONCENTRATION_GRID", "PredictionSuffixTree",
           "SuffixAutomaton"]

log = logging.getLogger(__name__)

START = 0  # the start marker ^ inside contexts; 0 is never a letter
# word_concentration="auto" chooses from these (0: the frequency prior, inf: the paper's)
WORD_CONCENTRATION_GRID = (0.0, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, math.inf)
# what a given word_concentration may be: a number >= 0, inf included
_BETA = Interval(Real, 0, None, closed="both")


@dataclass
class PredictionSuffixTree:
    """The grown tree: node contexts, next-letter counts and smoothed log-probabilities."""

    contexts: list[tuple[int, ...]]  # () is the root; suffix-closed
    counts: np.ndarray  # (n_nodes, |A|) int64 next-letter counts F(a | s)
    log_probs: np.ndarray  # (n_nodes, |A|) float64 Laplace-smoothed log P(a | s)
    alphabet: tuple[int, ...]

    def __post_init__(self):
        self.index = {c: i for i, c in enumerate(self.contexts)}
        self._letter = {a: i for i, a in enumerate(self.alphabet)}
        self.depth = max(len(c) for c in self.contexts)

    def node(self, history: Sequence[int]) -> int:
        """The deepest node matching the end of (^, *history), found by walking down."""
        full = (START, *history)
        node = self.index[()]
        for d in range(1, min(self.depth, len(full)) + 1):
            child = self.index.get(tuple(full[-d:]))
            if child is None:
                break  # suffix-closed: no deeper node can match either
            node = child
        return node

    def log_prob(self, letters: Sequence[int]) -> float:
        """log P of a letter sequence (taken as given, not reduced), by tree walks."""
        letters = tuple(letters)
        return float(
            sum(self.log_probs[self.node(letters[:i]), self._letter[a]] for i, a in
                enumerate(letters))
        )


@dataclass
class SuffixAutomaton:
    """States (contexts), the state x letter -> state table and per-state log P(a | state)."""

    states: list[tuple[int, ...]]
    transitions: np.ndarray  # (n_states, |A|) int64
    log_probs: np.ndarray  # (n_states, |A|) float64
    start: int
    alphabet: tuple[int, ...]

    def __post_init__(self):
        self._letter = {a: i for i, a in enumerate(self.alphabet)}

    def log_prob(self, letters: Sequence[int]) -> float:
        """log P of a letter sequence (taken as given, not reduced), one lookup per letter."""
        s, total = self.start, 0.0
        for a in letters:
            j = self._letter[a]
            total += self.log_probs[s, j]
            s = self.transitions[s, j]
        return float(total)


class _Codes:
    """Contexts as base-B integers: newest symbol least significant, symbols 1..|A|+1."""

    def __init__(self, alphabet: tuple[int, ...], max_context: int):
        self.n = len(alphabet)
        self.base = self.n + 2
        self.start_sym = self.n + 1
        if self.base ** (max_context + 1) >= 2**62:
            raise ValueError(
                f"max_context={max_context} is too long for an alphabet of {self.n} letters"
            )
        self.alphabet = alphabet
        self.sym = {a: i + 1 for i, a in enumerate(alphabet)}
        self.sym[START] = self.start_sym

    def decode(self, code: int) -> tuple[int, ...]:
        out = []
        while code:
            s = code % self.base
            out.append(START if s == self.start_sym else self.alphabet[s - 1])
            code //= self.base
        return tuple(reversed(out))

    def encode(self, context: Sequence[int]) -> int:
        code = 0
        for a in context:
            code = code * self.base + self.sym[a]
        return code

    @staticmethod
    def length(code: int, base: int) -> int:
        k = 0
        while code:
            code //= base
            k += 1
        return k


def _smoothed_log(counts: np.ndarray) -> np.ndarray:
    counts = np.asarray(counts, dtype=np.float64)
    n = counts.shape[-1]
    if n == 0:  # no letters (a scene without obstacles): nothing to smooth
        return counts.copy()
    return np.log(counts + 1.0) - np.log(counts.sum(-1, keepdims=True) + n)


class VOMP(HighLevelPredictor):
    """Variable-order Markov process (prediction suffix tree + suffix automaton).

    Parameters: ``epsilon`` (growth threshold on P(s) * KL), ``max_context`` (the
    maximum context length L, the start marker counting as one symbol),
    ``word_concentration`` (beta of the word-level back-off, a float >= 0, ``inf`` for
    the paper's VOMP, or ``"auto"``; see the module notes), ``word_concentration_folds``
    (default 5: ``"auto"`` also scores every training word, held out of one of that many
    refits; 0 or too few words: the validation words alone), ``random_state`` (the seed
    of those folds), plus the common ones of :class:`HighLevelPredictor`.

    ``fit(words, alphabet=None, validation_words=None)``: with
    ``word_concentration="auto"`` the validation words and the folds' held-out training
    words choose beta; without either, beta is inf (the paper's).

    Learned: ``tree_`` (:class:`PredictionSuffixTree`, the grown tree),
    ``automaton_`` (:class:`SuffixAutomaton`, the completed one), ``n_positions_``,
    ``word_counts_`` (training tracks per word), ``word_concentration_`` (beta in use),
    ``word_concentration_scores_`` (each candidate beta's held-out log-loss, nats),
    ``word_concentration_folds_`` (the refits that scored it, 0 for none) and
    ``word_concentration_source_`` (what chose it).
    """

    _uses_validation_words = True

    def __init__(
        self,
        epsilon: float = 0.001,
        max_context: int = 2,
        word_concentration: float | str = "auto",
        word_concentration_folds: int = 5,
        random_state: int = 0,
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
        self.epsilon = epsilon
        self.max_context = max_context
        self.word_concentration = word_concentration
        self.word_concentration_folds = word_concentration_folds
        self.random_state = random_state

    _parameter_constraints: ClassVar[dict] = {
        **HighLevelPredictor._parameter_constraints,
        "epsilon": [Interval(Real, 0, None, closed="left")],
        "max_context": [Interval(Integral, 0, None, closed="left")],
        "word_concentration": [StrOptions({"auto"}), _BETA],
        "word_concentration_folds": [Interval(Integral, 0, None, closed="left")],
        "random_state": [SEED],
    }

    # ------------------------------------------------------------------ fitting
    def _fit(self, words: list[Word], validation_words: list[Word] | None = None) -> None:
        self._fit_sequence_model(words)
        counts: dict[Word, int] = {}
        for w in words:
            counts[w] = counts.get(w, 0) + 1
        self.word_counts_ = counts
        self._choose_word_concentration(words, validation_words)

    def _fit_sequence_model(self, words: list[Word]) -> None:
        L = int(self.max_context)
        codes = _Codes(self.alphabet_, L)
        B, nA = codes.base, codes.n
        lengths = np.array([len(w) for w in words], dtype=np.int64)
        M = int(lengths.max())
        self.n_positions_ = int(lengths.sum())
        # Symbols: column 0 is ^, then the letters; L leading zero columns mean "before ^".
        S = np.zeros((len(words), L + M + 1), dtype=np.int64)
        S[:, L] = codes.start_sym
        for i, w in enumerate(words):
            S[i, L + 1 : L + 1 + len(w)] = [codes.sym[a] for a in w]
        t = np.arange(1, M + 1)
        valid = t[None, :] <= lengths[:, None]  # position t holds a letter
        target = S[:, L + 1 :] - 1
        all_codes, all_targets = [], []
        code = np.zeros((len(words), M), dtype=np.int64)
        for k in range(L + 1):
            if k > 0:
                sym = S[:, L + 1 - k : L + 1 - k + M]  # symbol k steps before position t
                code = code + sym * B ** (k - 1)
                valid = valid & (sym > 0)
            all_codes.append(code[valid])
            all_targets.append(target[valid])
        ctx = np.concatenate(all_codes)
        tgt = np.concatenate(all_targets)
        uniq, inv = np.unique(ctx, return_inverse=True)
        counts = np.bincount(inv * nA + tgt, minlength=len(uniq) * nA).reshape(len(uniq), nA)
        if self.n_positions_ == 0:
            grown = {0: np.zeros(nA, dtype=np.int64)}
        else:
            grown = self._grow(uniq, counts, codes)
        self._build(grown, codes)

    def _grow(self, uniq: np.ndarray, counts: np.ndarray, codes: _Codes) -> dict[int, np.ndarray]:
        """Grown tree as {context code: counts}, by the P(s) * KL >= epsilon test."""
        B = codes.base
        eps = float(self.epsilon)
        klen = np.zeros(len(uniq), dtype=np.int64)
        c = uniq.copy()
        while (c > 0).any():
            klen += c > 0
            c //= B
        total = counts.sum(1)
        p_s = total / self.n_positions_
        logp = _smoothed_log(counts)
        parent_code = uniq % (B ** np.maximum(klen - 1, 0))
        parent = np.searchsorted(uniq, parent_code)  # a context's suffix occurs whenever it does
        kl = (np.exp(logp) * (logp - logp[parent])).sum(1)
        examined = (klen >= 1) & (p_s >= eps)
        keep = examined & (p_s * kl >= eps)
        row = {int(u): i for i, u in enumerate(uniq)}
        nodes = {0}
        for u, k in zip(uniq[keep].tolist(), klen[keep].tolist(), strict=True):
            for j in range(1, k + 1):  # the path to s: every suffix of it
                nodes.add(u % B**j)
        return {u: counts[row[u]] for u in sorted(nodes)}

    def _build(self, grown: dict[int, np.ndarray], codes: _Codes) -> None:
        """Tree from grown nodes; complete it and build the automaton table."""
        B, nA = codes.base, codes.n
        order = sorted(grown, key=lambda u: (_Codes.length(u, B), codes.decode(u)))
        tree_counts = np.array([grown[u] for u in order], dtype=np.int64).reshape(len(order), nA)
        self.tree_ = PredictionSuffixTree(
            contexts=[codes.decode(u) for u in order],
            counts=tree_counts,
            log_probs=_smoothed_log(tree_counts),
            alphabet=self.alphabet_,
        )
        # Close under dropping the newest symbol (u // B) and the oldest (u % B^(k-1)).
        states = set(order)
        work = list(order)
        while work:
            u = work.pop()
            k = _Codes.length(u, B)
            for v in (u // B, u % B ** max(k - 1, 0)):
                if v not in states:
                    states.add(v)
                    work.append(v)
        st = sorted(states, key=lambda u: (_Codes.length(u, B), codes.decode(u)))
        st_codes = np.array(st, dtype=np.int64)
        st_len = np.array([_Codes.length(u, B) for u in st], dtype=np.int64)
        sorted_idx = np.argsort(st_codes)
        sorted_codes = st_codes[sorted_idx]

        def lookup(q: np.ndarray) -> np.ndarray:
            pos = np.clip(np.searchsorted(sorted_codes, q), 0, len(sorted_codes) - 1)
            return np.where(sorted_codes[pos] == q, sorted_idx[pos], -1)

        L = int(st_len.max())
        # An added state predicts like its longest suffix in the grown tree.
        tree_pos = {u: i for i, u in enumerate(order)}
        log_probs = np.empty((len(st), nA))
        for i, u in enumerate(st):
            v, k = u, int(st_len[i])
            while v not in tree_pos:
                k -= 1
                v = v % B**k
            log_probs[i] = self.tree_.log_probs[tree_pos[v]]
        # Transition: the longest suffix of s·a that is a state.
        full = st_codes[:, None] * B + np.arange(1, nA + 1)[None, :]
        full_len = np.broadcast_to(st_len[:, None] + 1, full.shape)
        trans = np.full(full.shape, -1, dtype=np.int64)
        for d in range(L, -1, -1):
            todo = (trans < 0) & (full_len >= d)
            if not todo.any():
                break
            hit = lookup(full[todo] % B**d)
            sub = trans[todo]
            sub[hit >= 0] = hit[hit >= 0]
            trans[todo] = sub
        start_code = codes.start_sym
        start = int(lookup(np.array([start_code]))[0])
        if start < 0:
            start = int(lookup(np.array([0]))[0])
        self.automaton_ = SuffixAutomaton(
            states=[codes.decode(u) for u in st],
            transitions=trans,
            log_probs=log_probs,
            start=start,
            alphabet=self.alphabet_,
        )
        self._codes = codes

    # ------------------------------------------------------------------ word back-off
    def _choose_word_concentration(self, words: list[Word],
                                   validation_words: list[Word] | None) -> None:
        beta = self.word_concentration
        self.word_concentration_scores_ = {}
        self.word_concentration_folds_ = 0
        if beta != "auto":
            self.word_concentration_, self.word_concentration_source_ = float(beta), "fixed"
            return
        # the validation words scored by this fit, then each training word by a refit
        # without its fold: every word scores beta as a validation word does
        parts = [self._backoff_losses(validation_words or [])]
        folds = self._held_out_folds(words)
        parts += [fold._backoff_losses(out) for fold, out in folds]
        n_queries = sum(len(p[math.inf]) for p in parts)
        if n_queries == 0:
            self.word_concentration_ = math.inf
            self.word_concentration_source_ = "default (no validation word among the candidates)"
            return
        n_val = len(parts[0][math.inf])
        where = [f"{n_val} prefixes of validation words"] if n_val else []
        if folds:
            where.append(f"{n_queries - n_val} prefixes of training words, each held out of "
                         f"one of {len(folds)} refits")
        # scored per prefix by log P(h | h[:k]) (higher is better), one-SE rule: the larger
        # beta is the simpler, the nearer to the paper's sequence model (inf: no word's own
        # count weighs in); a beta that gives a held-out word no mass cannot be chosen
        found = PredictiveSearch(
            "highlevel", "word_concentration", WORD_CONCENTRATION_GRID, prefer=lambda b: b,
            where=" and ".join(where), unit="log P(h | prefix), nats").choose(
            {b: -np.concatenate([p[b] for p in parts]) for b in WORD_CONCENTRATION_GRID})
        self.word_concentration_ = float(found.chosen_)
        # recorded as the held-out log-loss of each beta, as the model file has it
        self.word_concentration_scores_ = {b: -v for b, v in found.scores_.items()}
        self.word_concentration_folds_ = len(folds)
        self.word_concentration_source_ = (
            ("validation" if n_val else "folds") + ": log-loss of " + " and ".join(where))

    def _held_out_folds(self, words: list[Word]) -> list[tuple[VOMP, list[Word]]]:
        """``(model, held_out_words)`` per fold of ``word_concentration_folds``: this model
        refitted (sequence model, word counts, candidates) without the fold's words.
        Empty when the folds are off or there are fewer than two words per fold."""
        n_folds = int(self.word_concentration_folds)
        if n_folds < 2 or len(words) < 2 * n_folds:
            return []
        split = KFold(n_folds, shuffle=True, random_state=int(self.random_state))
        folds = []
        for fit_idx, out_idx in split.split(np.arange(len(words))):
            fold = clone(self).set_params(word_concentration=math.inf,
                                          word_concentration_folds=0)
            fold.fit([words[i] for i in fit_idx], alphabet=self.alphabet_)
            folds.append((fold, [words[i] for i in out_idx]))
        return folds

    def _backoff_losses(self, words: list[Word]) -> dict[float, np.ndarray]:
        """-log P(h | h[:k]) for every prefix h[:k] (k = 0..|h|) of each word h that is a
        candidate, under each beta of :data:`WORD_CONCENTRATION_GRID`: the high level's
        prediction task, with the counts and sequence model of this fit."""
        index = {h: i for i, h in enumerate(self.candidates_)}
        queries = [(index[w], w[:k]) for w in words if w in index for k in range(len(w) + 1)]
        if not queries:
            return {b: np.zeros(0) for b in WORD_CONCENTRATION_GRID}
        wanted = {p for _, p in queries}
        groups: dict[Word, list[int]] = {p: [] for p in wanted}
        for i, h in enumerate(self.candidates_):
            for k in range(len(h) + 1):
                if h[:k] in wanted:
                    groups[h[:k]].append(i)
        losses = {}
        cands = list(self.candidates_)
        walked = self._walk(cands)[1]
        base = self._base_log_prob(cands, walked)
        for b in WORD_CONCENTRATION_GRID:
            # the weights P(h | p) renormalises: the paper's P(h) takes the length prior
            logw = (base if math.isinf(b) and self.length_prior
                    else self._word_log_prob(cands, b, walked, base))
            with np.errstate(invalid="ignore"):
                norm = {p: logsumexp(logw[ix]) for p, ix in groups.items()}
                losses[b] = np.array([norm[p] - logw[i] for i, p in queries])
        return losses

    def _base_log_prob(self, words: list[Word], walked: np.ndarray | None = None
                       ) -> np.ndarray:
        """log B(h) = log P_VOMP(h) + log P(|h|), the back-off's base measure
        (``walked``: log P_VOMP of ``words``, when at hand)."""
        lengths = np.array([len(w) for w in words], dtype=np.int64)
        lc = self.length_counts_
        share = np.where(lengths < len(lc), lc[np.minimum(lengths, len(lc) - 1)], 0) / lc.sum()
        if walked is None:
            walked = self._walk(words)[1]
        with np.errstate(divide="ignore"):
            return walked + np.log(share)

    def _word_log_prob(self, words: list[Word], beta: float, walked: np.ndarray | None = None,
                       base: np.ndarray | None = None) -> np.ndarray:
        """log P(h) under word-level back-off with concentration beta (inf: P_VOMP(h));
        ``walked`` (log P_VOMP) and ``base`` (:meth:`_base_log_prob`) of ``words`` when at
        hand, so that a search over beta walks the automaton once."""
        if math.isinf(beta):
            return self._walk(words)[1] if walked is None else walked
        counts = np.array([self.word_counts_.get(w, 0) for w in words], dtype=np.float64)
        n = float(sum(self.word_counts_.values()))
        with np.errstate(divide="ignore"):
            own = np.log(counts)
            if beta == 0:
                return own - math.log(n)
            if base is None:
                base = self._base_log_prob(words, walked)
            return np.logaddexp(own, math.log(beta) + base) - math.log(n + beta)

    def _applies_length_prior(self) -> bool:
        # with a finite beta, P(h) already holds the lengths (counts and base measure)
        return bool(self.length_prior) and math.isinf(self.word_concentration_)

    # ------------------------------------------------------------------ inference
    def _letter_matrix(self, words: list[Word]) -> tuple[np.ndarray, np.ndarray]:
        m = max((len(w) for w in words), default=0)
        X = np.zeros((len(words), m), dtype=np.int64)
        mask = np.zeros((len(words), m), dtype=bool)
        li = self._letter_index
        for i, w in enumerate(words):
            X[i, : len(w)] = [li[a] for a in w]
            mask[i, : len(w)] = True
        return X, mask

    def _walk(self, words: list[Word]) -> tuple[np.ndarray, np.ndarray]:
        """Final automaton state and summed log P of each word, vectorised over words."""
        A = self.automaton_
        X, mask = self._letter_matrix(words)
        state = np.full(len(words), A.start, dtype=np.int64)
        total = np.zeros(len(words))
        for t in range(X.shape[1]):
            m, a = mask[:, t], X[:, t]
            total += np.where(m, A.log_probs[state, a], 0.0)
            state = np.where(m, A.transitions[state, a], state)
        return state, total

    def _log_prob_reduced(self, words: list[Word]) -> np.ndarray:
        return self._word_log_prob(words, self.word_concentration_)

    def _next_letter_log_proba(self, prefixes: list[Word]) -> np.ndarray:
        state, walked = self._walk(prefixes)
        rows = self.automaton_.log_probs[state]
        beta = self.word_concentration_
        if math.isinf(beta):
            return rows
        # mass of the words extending p: the tracks' counts plus beta times the base
        # measure's, P_VOMP(p) P(|h| >= |p|) (the VOMP's continuations sum to one)
        lc = self.length_counts_
        tail = np.concatenate([np.cumsum(lc[::-1])[::-1], [0]]) / lc.sum()  # P(|h| >= n)
        n_letters = len(self.alphabet_)
        out = np.empty((len(prefixes), n_letters))
        with np.errstate(divide="ignore"):
            for i, p in enumerate(prefixes):
                n = len(p)
                ext, total = np.zeros(n_letters), 0.0
                for h, c in self.word_counts_.items():
                    if len(h) >= n and h[:n] == p:
                        total += c
                        if len(h) > n:
                            ext[self._letter_index[h[n]]] += c
                log_next, log_total = np.log(ext), math.log(total) if total else -math.inf
                if beta > 0:
                    here = math.log(beta) + walked[i]
                    log_next = np.logaddexp(log_next, here + rows[i] + np.log(tail[min(
                        n + 1, len(tail) - 1)]))
                    log_total = np.logaddexp(log_total, here + np.log(tail[min(
                        n, len(tail) - 1)]))
                out[i] = log_next - log_total if np.isfinite(log_total) \
                    else -math.log(n_letters)
        return out

    # ------------------------------------------------------------------ online use
    def tracker(self) -> WordTracker:
        """The automaton's incremental state: one table lookup per letter (with word
        back-off, the generic tracker: next letters then depend on the word counts)."""
        self._check_fitted()
        if not math.isinf(self.word_concentration_):
            return WordTracker(self)
        return AutomatonTracker(self)

    def initial_state(self) -> int:
        """The automaton state before any letter (the context ``(^,)`` if it is a state)."""
        self._check_fitted()
        return int(self.automaton_.start)

    def advance(self, state: int, letter: int) -> int:
        """The state after ``letter``: one table lookup.

        Letters are taken as given; to follow a reduced partial online, keep the
        stack of states and pop it when a letter cancels the previous one.
        """
        self._check_fitted()
        n = len(self.automaton_.states)
        if not 0 <= state < n:
            raise ValueError(f"state {state} is not one of the {n} automaton states")
        j = self._letter_index.get(letter)
        if j is None:
            raise ValueError(f"letter {letter!r} is outside the alphabet {self.alphabet_}")
        return int(self.automaton_.transitions[state, j])

    def state_next_letter_proba(self, state: int) -> np.ndarray:
        """P(next letter | state), in ``alphabet_`` order."""
        self._check_fitted()
        n = len(self.automaton_.states)
        if not 0 <= state < n:
            raise ValueError(f"state {state} is not one of the {n} automaton states")
        return np.exp(self.automaton_.log_probs[state])

    # ------------------------------------------------------------------ persistence
    def _fitted_to_dict(self) -> dict:
        words = sorted(self.word_counts_, key=lambda w: (len(w), w))
        return {
            "tree_contexts": [list(c) for c in self.tree_.contexts],
            "tree_counts": self.tree_.counts.tolist(),
            "n_positions": self.n_positions_,
            "word_concentration": self.word_concentration_,
            "words": [list(w) for w in words],
            "word_counts": [int(self.word_counts_[w]) for w in words],
        }

    def _fitted_from_dict(self, d: dict, where: str) -> None:
        codes = _Codes(self.alphabet_, int(self.max_context))
        ctxs, counts = d["tree_contexts"], d["tree_counts"]
        self.n_positions_ = int(d["n_positions"])
        if not isinstance(ctxs, list) or not isinstance(counts, list) or len(ctxs) != len(counts):
            raise ModelFileError(f"{where}: tree contexts and counts do not match")
        grown: dict[int, np.ndarray] = {}
        for c, row in zip(ctxs, counts, strict=True):
            ok = (
                isinstance(c, list)
                and len(c) <= self.max_context
                and all(isinstance(a, int) and (a in self._letter_index) for a in c[1:])
                and (not c or c[0] == START or c[0] in self._letter_index)
                and isinstance(row, list)
                and len(row) == len(self.alphabet_)
                and all(isinstance(x, int) and x >= 0 for x in row)
            )
            if not ok:
                raise ModelFileError(f"{where}: bad tree node {c!r}: {row!r}")
            grown[codes.encode(c)] = np.array(row, dtype=np.int64)
        B = codes.base
        if 0 not in grown or any(
            u % B ** (_Codes.length(u, B) - 1) not in grown for u in grown if u
        ):
            raise ModelFileError(f"{where}: the tree has no root or is not suffix-closed")
        self._build(grown, codes)
        beta, words, wc = d["word_concentration"], d["words"], d["word_counts"]
        if not satisfies(beta, _BETA) or not isinstance(words, list) \
                or not isinstance(wc, list) or len(words) != len(wc):
            raise ModelFileError(f"{where}: bad word back-off state ({beta!r}, "
                                 f"{len(words) if isinstance(words, list) else words!r} words)")
        counts = {}
        for w, c in zip(words, wc, strict=True):
            if not isinstance(w, list) or not all(a in self._letter_index for a in w) \
                    or not is_integer(c, 1):
                raise ModelFileError(f"{where}: bad word count {w!r}: {c!r}")
            counts[tuple(w)] = c
        if not math.isinf(beta) and not counts:
            raise ModelFileError(f"{where}: word back-off with beta={beta} but no word counts")
        self.word_counts_ = counts
        self.word_concentration_ = float(beta)
        self.word_concentration_scores_ = {}
        self.word_concentration_folds_ = 0
        self.word_concentration_source_ = "model file"
