"""Shared bookkeeping of the data steps: count records and class tables."""

from __future__ import annotations

import logging
from collections.abc import Sequence

from topotorch.topology.words import Word, format_word

log = logging.getLogger("topotorch.data.filters")


# the config override that relaxes each filter step, for the messages that name it
RELAX = {
    "crop": "dataset.crop=null",
    "max_gap": "dataset.max_gap=null (or a larger gap, seconds)",
    "boundary_to_boundary": "dataset.boundary_eps=null (or a larger distance, metres)",
    "min_displacement": "dataset.min_displacement=null (or a smaller distance, metres)",
    "min_path_length": "dataset.min_path_length=null (or a smaller length, metres)",
    "monotone": "dataset.monotone=false",
    "avoid_obstacles": "dataset.avoid_obstacles=false",
    "drop_empty": "dataset.drop_empty=false",
    "min_peds": "dataset.min_peds=1",
}


def relax_hint(step: str) -> str:
    """``"; relax it with <override>"`` for a filter step with a config key, else ``""``."""
    return f"; relax it with {RELAX[step]}" if step in RELAX else ""


def record(step: str, removed: int, total: int, reason: str) -> dict:
    """Log ``"<step>: removed X of Y (<reason>)"`` and return it as an ``info["steps"]`` entry.

    A filter step that removes more than half of its tracks is a warning that names
    the override relaxing it (a recording the filter was not made for).
    """
    log.info("%s: removed %d of %d (%s)", step, removed, total, reason)
    if step in RELAX and total and removed > total / 2:
        log.warning("%s removed %d of %d tracks (%s)%s", step, removed, total, reason,
                    relax_hint(step))
    return {"step": step, "removed": int(removed), "kept": int(total - removed), "reason": reason}


def class_table(words: Sequence[Word]) -> dict[str, int]:
    """``{formatted word: count}``, most frequent first (ties: shorter, then smaller word)."""
    counts: dict[Word, int] = {}
    for w in words:
        counts[w] = counts.get(w, 0) + 1
    order = sorted(counts.items(), key=lambda kv: (-kv[1], len(kv[0]), kv[0]))
    return {format_word(w): c for w, c in order}
