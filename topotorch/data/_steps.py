"""Shared bookkeeping of the data steps: count records and class tables."""

from __future__ import annotations

import logging
from collections.abc import Sequence

from topotorch.topology.words import Word, format_word

log = logging.getLogger("topotorch.data.filters")


def record(step: str, removed: int, total: int, reason: str) -> dict:
    """Log ``"<step>: removed X of Y (<reason>)"`` and return it as an ``info["steps"]`` entry."""
    log.info("%s: removed %d of %d (%s)", step, removed, total, reason)
    return {"step": step, "removed": int(removed), "kept": int(total - removed), "reason": reason}


def class_table(words: Sequence[Word]) -> dict[str, int]:
    """``{formatted word: count}``, most frequent first (ties: shorter, then smaller word)."""
    counts: dict[Word, int] = {}
    for w in words:
        counts[w] = counts.get(w, 0) + 1
    order = sorted(counts.items(), key=lambda kv: (-kv[1], len(kv[0]), kv[0]))
    return {format_word(w): c for w, c in order}
