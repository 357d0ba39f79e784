"""Words over the signed obstacle alphabet: h-signatures as tuples of ints.

A letter ``+k`` records a left-to-right crossing of obstacle k's ray, ``-k`` a
right-to-left one (obstacles numbered from 1). Words are always tuples of
ints; the text form ``"1 -2 3"`` exists only for files and logs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

Word = tuple[int, ...]

__all__ = [
    "Word",
    "alphabet",
    "compatible",
    "compatible_mask",
    "format_word",
    "inverse",
    "is_prefix",
    "parse_word",
    "push_reduced",
    "reduce",
]


def push_reduced(stack: list[int], letter: int) -> bool:
    """Append ``letter`` to the reduced word ``stack`` in place, cancelling it against the
    last letter when that is its inverse; True when it cancelled (the stack shrank)."""
    if stack and stack[-1] == -letter:
        stack.pop()
        return True
    stack.append(letter)
    return False


def reduce(word: Iterable[int]) -> Word:
    """Cancel adjacent ``k, -k`` pairs, in linear time with a stack."""
    stack: list[int] = []
    for letter in word:
        letter = int(letter)
        if letter == 0:
            raise ValueError("0 is not a letter: obstacles are numbered from 1")
        push_reduced(stack, letter)
    return tuple(stack)


def inverse(word: Sequence[int]) -> Word:
    """The word of the reversed path: reversed order, negated letters."""
    return tuple(-int(a) for a in reversed(word))


def is_prefix(prefix: Sequence[int], word: Sequence[int]) -> bool:
    """True when ``word`` starts with ``prefix``."""
    n = len(prefix)
    return n <= len(word) and tuple(word[:n]) == tuple(prefix)


def compatible(candidates: Sequence[Word], partial: Sequence[int]) -> list[Word]:
    """The candidates whose prefix is ``partial`` (the paper's H(p))."""
    return [h for h in candidates if is_prefix(partial, h)]


def compatible_mask(candidates: Sequence[Word], partial: Sequence[int]) -> list[bool]:
    """Boolean mask over ``candidates``: which are compatible with ``partial``."""
    return [is_prefix(partial, h) for h in candidates]


def alphabet(n_obstacles: int) -> Word:
    """The letters of a scene with ``n_obstacles`` obstacles: ``1..n, -1..-n``."""
    if n_obstacles < 0:
        raise ValueError(f"n_obstacles must be >= 0, got {n_obstacles}")
    return tuple(range(1, n_obstacles + 1)) + tuple(-k for k in range(1, n_obstacles + 1))


def format_word(word: Sequence[int]) -> str:
    """Stable text form: letters separated by single spaces, ``""`` for ()."""
    return " ".join(str(int(a)) for a in word)


def parse_word(text: str) -> Word:
    """Inverse of :func:`format_word`; also accepts ``()``, ``(1, -2)`` and commas."""
    cleaned = text.strip().strip("()[]").replace(",", " ")
    if not cleaned:
        return ()
    letters = []
    for token in cleaned.split():
        try:
            letter = int(token)
        except ValueError:
            raise ValueError(
                f"cannot parse word {text!r}: {token!r} is not an integer letter"
            ) from None
        if letter == 0:
            raise ValueError(f"cannot parse word {text!r}: 0 is not a letter")
        letters.append(letter)
    return tuple(letters)
