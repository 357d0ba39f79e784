"""The one line a run ends with: the verdict at half way against each baseline, and where
its results are."""

from __future__ import annotations

import json
import logging
import math
import sys
from pathlib import Path

from topotorch.evaluation.driver import METHOD_NAMES
from topotorch.evaluation.stats import format_number

__all__ = ["announce", "read_metrics", "verdict_line"]

log = logging.getLogger("topotorch")

METRIC = "ade"  # the paper's headline error, in metres
HALF_WAY = 0.5


def read_metrics(folder: str | Path) -> dict:
    """A run folder's metrics.json ({} where there is none to read)."""
    try:
        return json.loads((Path(folder) / "metrics.json").read_text())
    except (OSError, ValueError):
        return {}


def _half_way(summary: dict) -> str | None:
    """The label of the evaluated horizon nearest half of T (the first of two as near)."""
    horizons, n_steps = summary.get("horizons") or {}, summary.get("n_steps")
    if not horizons or not n_steps:
        return None
    return min(horizons, key=lambda k: abs(horizons[k] / n_steps - HALF_WAY))


def _verdict(c: dict) -> str:
    if c.get("tie", True):
        return "a tie"
    return "better" if c["improvement"] > 0 else "worse"


def _percent(f: float) -> str:
    return f"{100.0 * f:+.0f}" if abs(f) >= 0.095 else f"{100.0 * f:+.1f}"


def verdict_line(summary: dict, folder: str | Path, where: str = "run folder") -> str:
    """``ADE at 50% (test, 24 tracks): ours 1.23 m vs naive GMM 1.40 m, +12% [CI +5, +18%],
    better; vs ...; run folder <folder>`` from a metrics.json's content."""
    label = _half_way(summary)
    place = f"{where} {folder}"
    paired = summary.get("paired") or {}
    if label is None or not paired:
        return f"{METRIC.upper()}: no baseline to compare with; {place}"
    ours = summary["methods"]["ours"][METRIC].get(label)
    parts = []
    for base, per_metric in paired.items():
        c = (per_metric.get(METRIC) or {}).get(label)
        name = METHOD_NAMES.get(base, base)
        if not c or not c.get("n"):
            parts.append(f"{name}: no tracks to compare")
            continue
        lo, hi = c["ci"]
        finite = all(math.isfinite(v) for v in (c["improvement"], lo, hi))
        change = (f"{_percent(c['improvement'])}% [CI {_percent(lo)}, {_percent(hi)}%]"
                  if finite else "no finite change")
        parts.append(f"{name} {format_number(c['baseline_median'])} m, {change}, {_verdict(c)}")
    n = max((((p.get(METRIC) or {}).get(label) or {}).get("n", 0) for p in paired.values()),
            default=0)
    head = (f"{METRIC.upper()} at {label} ({summary.get('scored_on', 'test')}, {n} tracks): "
            f"ours {format_number(ours)} m vs ")
    return head + "; vs ".join(parts) + f"; {place}"


def _on_console(logger: logging.Logger) -> bool:
    """Whether an INFO record of ``logger`` already reaches the terminal (Hydra's console
    handler does; a library caller's logging may not)."""
    if not logger.isEnabledFor(logging.INFO):
        return False
    node: logging.Logger | None = logger
    while node is not None:
        for h in node.handlers:
            if (isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler)
                    and h.level <= logging.INFO
                    and h.stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__)):
                return True
        node = node.parent if node.propagate else None
    return False


def announce(line: str) -> None:
    """Log ``line`` at INFO, and print it where the log does not reach the terminal."""
    shown = _on_console(log)
    log.info(line)
    if not shown:
        print(line, flush=True)
