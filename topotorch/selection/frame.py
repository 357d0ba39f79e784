"""The agent-centric frame an expert fits in
(:class:`~topotorch.lowlevel.agent_centric.AgentCentric`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from topotorch.selection.search import choose_setting

__all__ = ["choose_frame"]


def choose_frame(owner: str, frames: Sequence[str], fit: Callable[[str], object],
                 score: Callable[[object, str], np.ndarray] | None, n_val: int = 0):
    """The frame, of ``frames`` (the simpler first), whose fitted model predicts best:
    :func:`~topotorch.selection.search.choose_setting` over the frames.

    ``fit(frame)`` fits a model in that frame; ``score(model, frame)`` gives its
    per-track validation scores (:func:`~topotorch.selection.prediction_scores`:
    higher is better), under which the one-SE rule keeps the earlier frame unless a
    later one is better by more than one standard error. With one frame, or no
    ``score`` (no validation tracks), the first frame is fitted alone.

    Returns ``(model, frame, {frame: mean score}, source)``, ``source`` being
    ``"validation"``, ``"given"`` (one frame) or ``"default"`` (nothing to score on).
    """
    (_, model), frame, scores, source = choose_setting(
        owner, "agent-centric frame", [(f, f) for f in frames],
        lambda frame: (frame, fit(frame)),
        None if score is None else lambda fitted: score(fitted[1], fitted[0]), n_val=n_val)
    return model, frame, dict(scores), source
