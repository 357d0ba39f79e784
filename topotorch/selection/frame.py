"""The agent-centric frame an expert fits in
(:class:`~topotorch.lowlevel.agent_centric.AgentCentric`)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np

from topotorch.selection.search import PredictiveSearch

__all__ = ["choose_frame"]

log = logging.getLogger(__name__)


def choose_frame(owner: str, frames: Sequence[str], fit: Callable[[str], object],
                 score: Callable[[object, str], np.ndarray] | None, n_val: int = 0):
    """The frame, of ``frames`` (the simpler first), whose fitted model predicts best.

    ``fit(frame)`` fits a model in that frame; ``score(model, frame)`` gives its
    per-track validation scores (:func:`~topotorch.selection.prediction_scores`:
    higher is better), under which the one-SE rule keeps the earlier frame unless a
    later one is better by more than one standard error. With one frame, or no
    ``score`` (no validation tracks), the first frame is fitted alone.

    Returns ``(model, frame, {frame: mean score}, source)``, ``source`` being
    ``"validation"``, ``"given"`` (one frame) or ``"default"`` (nothing to score on).
    """
    frames = list(frames)
    if len(frames) == 1 or score is None:
        if score is None and len(frames) > 1:
            log.info("%s: no validation tracks to choose the frame on; using %s", owner,
                     frames[0])
        return fit(frames[0]), frames[0], {}, "given" if len(frames) == 1 else "default"
    found = PredictiveSearch(owner, "agent-centric frame", frames,
                             where=f"{n_val} validation tracks").fit(
        lambda frame: (frame, fit(frame)), lambda pair: score(pair[1], pair[0]))
    return found.best_model_[1], found.chosen_, dict(found.scores_), "validation"
