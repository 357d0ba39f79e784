"""Incremental state of a high level over a growing partial h-signature.

:meth:`HighLevelPredictor.tracker` returns a :class:`WordTracker`: the reduced partial
as a stack of letters (one :func:`~topotorch.topology.words.push_reduced` per crossing,
so a cancelling pair pops), with P(next letter | partial) asked of the model and cached
per partial. VOMP overrides it with its automaton (:class:`AutomatonTracker`): one
table lookup per letter, and the state's next-letter row without a search.
"""

from __future__ import annotations

import numpy as np

from topotorch.topology.words import Word, push_reduced

__all__ = ["AutomatonTracker", "WordTracker"]

_CACHE_WORDS = 4096  # partials whose next-letter row is kept


class WordTracker:
    """The reduced partial of one trajectory as letters arrive; ``reset`` between tracks.

    Parameters
    ----------
    highlevel : HighLevelPredictor
        A fitted predictor; its ``next_letter_proba`` gives :meth:`next_letter_proba`.
    """

    def __init__(self, highlevel):
        self.highlevel = highlevel
        self._rows: dict[Word, np.ndarray] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the current partial (a new trajectory starts)."""
        self.letters: list[int] = []
        self.word: Word = ()

    def push(self, letter: int) -> bool:
        """Append one crossing's letter; True when it cancelled the last one."""
        cancelled = push_reduced(self.letters, letter)
        self.word = tuple(self.letters)
        return cancelled

    @property
    def state(self) -> int | None:
        """The model's own state for the partial (None: the partial is the state)."""
        return None

    def next_letter_proba(self) -> np.ndarray:
        """P(next letter | partial) over the model's ``alphabet_`` (a copy)."""
        row = self._rows.get(self.word)
        if row is None:
            if len(self._rows) >= _CACHE_WORDS:
                self._rows.clear()
            row = np.asarray(self.highlevel.next_letter_proba([self.word])[0], dtype=np.float64)
            self._rows[self.word] = row
        return row.copy()


class AutomatonTracker(WordTracker):
    """A :class:`WordTracker` that also follows the model's automaton.

    The model provides ``initial_state()``, ``advance(state, letter)`` and
    ``state_next_letter_proba(state)``. The state after each kept letter is stacked,
    so a cancelling letter returns to the state before the cancelled one.
    """

    def reset(self) -> None:
        super().reset()
        self.states: list[int] = [self.highlevel.initial_state()]

    def push(self, letter: int) -> bool:
        cancelled = super().push(letter)
        if cancelled:
            self.states.pop()
        else:
            self.states.append(self.highlevel.advance(self.states[-1], letter))
        return cancelled

    @property
    def state(self) -> int:
        return self.states[-1]

    def next_letter_proba(self) -> np.ndarray:
        return np.array(self.highlevel.state_next_letter_proba(self.states[-1]))
