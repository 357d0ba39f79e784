"""The high levels' log-loss of the true class on the pillars hall, paired per test track.

    python -m experiments.highlevel_logloss [--seeds 0 1 2 3 4] [--n-train 200] [--out FILE]

The hall and the split of ``experiment=pillars_learning_curve`` (3,500 walkers, one
test set of 1,000, ``seed`` drawing the training tracks and their 10% validation).
Each high level is fitted on the training words (the validation words choose what
it chooses), and scored by :func:`topotorch.evaluation.signature_metrics`, the
evaluation's own code: -log P(true class | p) at 10 / 25 / 50% of T, a true class
the predictor cannot name floored at ``FLOOR_PROBABILITY`` (about 708 nats).

Two candidate sets:

- ``observed`` (the default): P(h | p) over the training words. A test track of a
  class never seen in training gets the floor from every high level alike.
- ``all``: every reduced word up to the longest training length, so that a
  sequence model can give an unseen class mass. The frequency prior then needs its
  add-k pseudo-count, chosen here on the validation tracks' log-loss at 25%.

Each row against the frequency prior of the same candidate set: the mean paired
difference (prior - model, nats; positive = the model better) with its 95% bootstrap
interval. Prints a markdown table, then one JSON line; ``--out`` also writes the table
(with the command that made it) to a markdown file.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from topotorch._atomic import atomic_write
from topotorch.data.pillars import make_pillars_dataset
from topotorch.data.splits import SplitSpec
from topotorch.evaluation.driver import CLASS_LOSS_FRACTIONS
from topotorch.evaluation.signature_metrics import signature_metrics
from topotorch.evaluation.stats import paired_mean_difference
from topotorch.highlevel import VOMP, FrequencyPrior, NGram
from topotorch.topology import partial_signatures

PRIOR_K_GRID = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2)


def _queries(split):
    T = split.n_steps
    ts = [max(1, min(T, int(round(f * T)))) for f in CLASS_LOSS_FRACTIONS]
    return [[p[t - 1] for t in ts] for p in partial_signatures(split.trajectories, split.scene)]


def _losses(model, split, queries):
    return signature_metrics(model, list(split.words), queries)["log_loss_per_query"]


def _models(candidates: str, train, val, val_queries, seed: int) -> dict:
    words, val_words = list(train.words), list(val.words)
    if candidates == "observed":
        prior = FrequencyPrior().fit(words)
    else:
        fits = [FrequencyPrior(k=k, candidates="all").fit(words) for k in PRIOR_K_GRID]
        at25 = CLASS_LOSS_FRACTIONS.index(0.25)
        prior = min(fits, key=lambda m: _losses(m, val, val_queries)[:, at25].mean())
    return {
        "prior": prior,
        "vomp (paper)": VOMP(word_concentration=math.inf, candidates=candidates).fit(words),
        # the folds of beta's choice drawn by the run's seed, as train.py does
        "vomp": VOMP(candidates=candidates, random_state=seed).fit(
            words, validation_words=val_words),
        "ngram": NGram(candidates=candidates).fit(words),
    }


def run(seeds, n_train: int) -> list[dict]:
    rows = []
    for seed in seeds:
        data = make_pillars_dataset(n=3500, data_seed=0, seed=seed, split=SplitSpec(
            n_train=n_train, n_test=1000, test_seed=0))
        test_q, val_q = _queries(data.test), _queries(data.val)
        for candidates in ("observed", "all"):
            models = _models(candidates, data.train, data.val, val_q, seed)
            losses = {name: _losses(m, data.test, test_q) for name, m in models.items()}
            named = np.array([w in set(models["prior"].candidates_) for w in data.test.words])
            for name, loss in losses.items():
                diffs = [paired_mean_difference(losses["prior"][:, j], loss[:, j], seed=seed)
                         for j in range(len(CLASS_LOSS_FRACTIONS))]
                m = models[name]
                rows.append({
                    "seed": seed, "candidates": candidates, "model": name,
                    "setting": (f"k={m.k:g}" if name == "prior" else
                                f"beta={m.word_concentration_:g}"
                                if hasattr(m, "word_concentration_") else ""),
                    "log_loss": [float(v) for v in loss.mean(0)],
                    "unnamed_test_tracks": int((~named).sum()),
                    "vs_prior": [float(d.difference) for d in diffs],
                    "vs_prior_ci": [list(d.ci) for d in diffs],
                })
    return rows


def markdown(rows) -> str:
    pct = " / ".join(f"{round(100 * f)}" for f in CLASS_LOSS_FRACTIONS)
    lines = [f"| seed | candidates | high level | chosen | log-loss at {pct}% of T | "
             f"prior - it at 25% [95% CI] | unnamed test tracks |",
             "|---|---|---|---|---|---|---|"]
    j = CLASS_LOSS_FRACTIONS.index(0.25)
    for r in rows:
        lo, hi = r["vs_prior_ci"][j]
        lines.append(
            f"| {r['seed']} | {r['candidates']} | {r['model']} | {r['setting']} | "
            + " / ".join(f"{v:.3f}" for v in r["log_loss"])
            + (" | (reference)" if r["model"] == "prior" else
               f" | {r['vs_prior'][j]:+.3f} [{lo:+.3f}, {hi:+.3f}]")
            + f" | {r['unnamed_test_tracks']} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--n-train", type=int, default=200)
    parser.add_argument("--out", default=None, help="also write the table to this file")
    args = parser.parse_args(argv)
    rows = run(args.seeds, args.n_train)
    table = markdown(rows)
    print(table)
    if args.out:
        seeds = " ".join(str(s) for s in args.seeds)
        with atomic_write(args.out) as f:
            f.write(f"Made by `python -m experiments.highlevel_logloss --seeds {seeds} "
                    f"--n-train {args.n_train}`.\n\n{table}\n")
    print(json.dumps({"n_train": args.n_train, "rows": rows}))


if __name__ == "__main__":
    main()
