"""Per-horizon quality of P(h | p_t): log-loss, top-1 accuracy, Brier score, fallback rate."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from topotorch.highlevel.base import HighLevelPredictor, _as_word

__all__ = ["FLOOR_PROBABILITY", "signature_metrics"]

# Probability given to a true word the predictor cannot name (outside candidates_, or
# incompatible with the partial): the smallest positive normal float64, so its
# log-loss is large (about 708 nats) but finite.
FLOOR_PROBABILITY = float(np.finfo(np.float64).tiny)


def signature_metrics(
    predictor: HighLevelPredictor,
    true_words: Sequence[Sequence[int]],
    partials: Sequence[Sequence[Sequence[int]]],
) -> dict:
    """Score P(h | p) at each horizon. ``partials[i][j]``: partial word of query i at horizon j.

    Returns a dict of (H,) float64 arrays ``log_loss`` (mean -log P(true | p), nats),
    ``top1_accuracy``, ``brier`` (sum over the candidates and, for a true word outside
    them, its own category, of (p - y)^2, averaged over queries), ``fallback_rate``,
    ``outside_candidates`` (count of true words not in ``candidates_``),
    ``zero_probability`` (count of queries whose true word got probability 0, floored
    at ``FLOOR_PROBABILITY``), plus ``log_loss_per_query`` (N, H) and the floor used.
    """
    n = len(true_words)
    if len(partials) != n:
        raise ValueError(
            f"partials has {len(partials)} rows but there are {n} true words: one row per word"
        )
    if n == 0:
        raise ValueError("signature_metrics needs at least one test word")
    horizons = {len(row) for row in partials}
    if len(horizons) != 1:
        raise ValueError(
            f"every row of partials must have the same number of horizons, got {sorted(horizons)}"
        )
    H = horizons.pop()
    index = {h: k for k, h in enumerate(predictor.candidates_)}
    truth = [_as_word(w, f"true word {i}") for i, w in enumerate(true_words)]
    true_idx = np.array([index.get(w, -1) for w in truth], dtype=np.int64)
    inside = true_idx >= 0
    rows_n = np.arange(n)
    per_query = np.zeros((n, H))
    top1, brier, fallback, zero = (np.zeros(H) for _ in range(4))
    for j in range(H):
        before = predictor.n_fallbacks_
        proba = predictor.predict_proba([partials[i][j] for i in range(n)])
        fallback[j] = (predictor.n_fallbacks_ - before) / n
        p_true = np.where(inside, proba[rows_n, np.maximum(true_idx, 0)], 0.0)
        zero[j] = int((p_true <= 0).sum())
        per_query[:, j] = -np.log(np.maximum(p_true, FLOOR_PROBABILITY))
        top1[j] = float(np.mean(inside & (proba.argmax(1) == true_idx)))
        sq = (proba**2).sum(1) - 2 * p_true + 1.0  # sum_k (p_k - y_k)^2, true class included
        brier[j] = float(sq.mean())
    return {
        "log_loss": per_query.mean(0),
        "top1_accuracy": top1,
        "brier": brier,
        "fallback_rate": fallback,
        "outside_candidates": np.full(H, int((~inside).sum())),
        "zero_probability": zero,
        "log_loss_per_query": per_query,
        "floor_probability": FLOOR_PROBABILITY,
    }
