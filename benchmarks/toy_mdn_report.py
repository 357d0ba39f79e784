"""ClassConditionedMDN on the toy dataset: fit time, metrics at 25/50/75% of T, grid speed.

Fits the MDN with default settings on ``make_toy_dataset(1000, seed=0)`` (its
seeded 80/20 split), then, with the true (one-hot) class probabilities:

- medians of ADE, AMD (the paper's squared form) and KLD at t = 25%, 50%, 75%
  of T, from :func:`topotorch.evaluation.horizons.horizon_metrics` (the all-horizon path);
- the same numbers from a straightforward reference: one ``posterior`` call
  per horizon and the metrics written out directly (dense 2x2 solves); the
  two must agree;
- the time of a 20-horizon evaluation of all test trajectories;
- with uniform class probabilities, how well each ``prefix_evidence`` mode
  recovers the true class (accuracy of the top class, mean log P(true class)).

Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from topotorch.data.toy import make_toy_dataset
from topotorch.evaluation.horizons import horizon_metrics
from topotorch.lowlevel.mdn import EVIDENCE, ClassConditionedMDN

FRACTIONS = (0.25, 0.5, 0.75)


def one_hot(classes, words) -> np.ndarray:
    index = {w: i for i, w in enumerate(classes)}
    out = np.zeros((len(words), len(classes)))
    out[np.arange(len(words)), [index[w] for w in words]] = 1.0
    return out


def reference_metrics(model, Y, horizons, probs) -> dict[str, np.ndarray]:
    """ADE, AMD and KLD per query and horizon, one posterior call per horizon."""
    n = len(Y)
    full = model.posterior(Y, model.n_steps_, probs).log_weights
    out = {name: np.empty((n, len(horizons))) for name in ("ade", "amd", "kld")}
    for j, t in enumerate(horizons):
        mix = model.posterior(Y, int(t), probs)
        w = np.exp(mix.log_weights)
        top = mix.means[np.arange(n), np.argmax(mix.log_weights, axis=1)]
        out["ade"][:, j] = np.linalg.norm(Y - top, axis=-1).mean(axis=1)
        theta = Y[:, None] - mix.means  # (B, K, T, 2)
        maha = np.einsum(
            "bkti,bkti->bkt", theta, np.linalg.solve(mix.covs, theta[..., None])[..., 0]
        )
        out["amd"][:, j] = (w * maha.mean(axis=-1)).sum(axis=1)
        wf = np.exp(full)
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(wf > 0, wf * (full - mix.log_weights), 0.0)
        out["kld"][:, j] = np.maximum(terms.sum(axis=1), 0.0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    data = make_toy_dataset(args.n, seed=args.seed)
    train, test = data.train, data.test
    n_steps = train.n_steps
    t0 = time.perf_counter()
    model = ClassConditionedMDN(seed=args.seed).fit(train.trajectories, train.words)
    fit_s = time.perf_counter() - t0

    Y = test.trajectories
    hs = [int(math.floor(f * n_steps + 0.5)) for f in FRACTIONS]
    probs = one_hot(model.classes_, test.words)
    grid_probs = np.repeat(probs[:, None], len(hs), axis=1)

    t0 = time.perf_counter()
    fast = horizon_metrics(model, Y, hs, grid_probs, model.classes_, probs)
    fast_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = reference_metrics(model, Y, hs, probs)
    ref_s = time.perf_counter() - t0
    agree = all(np.allclose(fast[m], ref[m], rtol=1e-7, atol=1e-9) for m in ref)

    h20 = np.linspace(0, n_steps, 20).round().astype(int).tolist()
    t0 = time.perf_counter()
    grid = horizon_metrics(
        model, Y, h20, np.repeat(probs[:, None], 20, axis=1), model.classes_, probs
    )
    grid_s = time.perf_counter() - t0
    finite = all(np.isfinite(v).all() for v in grid.values())

    truth = np.array([model.classes_.index(w) for w in test.words])
    rows = np.arange(len(test))
    uniform = np.full((len(test), len(hs), len(model.classes_)), 1.0 / len(model.classes_))
    evidence = {}
    for mode in EVIDENCE:
        model.prefix_evidence = mode
        mixes = model.posterior_grid(Y, hs, uniform)
        lp = [m.class_log_probs() for m in mixes]
        evidence[mode] = {
            "class_accuracy": [round(float((p.argmax(1) == truth).mean()), 3) for p in lp],
            "mean_log_p_true": [round(float(p[rows, truth].mean()), 3) for p in lp],
        }
    model.prefix_evidence = "sequential"

    def medians(metric):
        return [round(float(np.median(fast[metric][:, j])), 4) for j in range(len(hs))]

    print(
        json.dumps(
            {
                "benchmark": "toy_mdn_report",
                "n_train": len(train),
                "n_test": len(test),
                "T": n_steps,
                "classes": [list(w) for w in model.classes_],
                "num_threads": model.num_threads,
                "fit_s": round(fit_s, 2),
                "epochs": model.n_epochs_,
                "best_epoch": model.best_epoch_,
                "horizons": hs,
                "class_probs": "true (one-hot)",
                "median_ade_m": medians("ade"),
                "median_amd": medians("amd"),
                "median_kld": medians("kld"),
                "metrics_s": round(fast_s, 3),
                "reference_s": round(ref_s, 3),
                "agree": bool(agree),
                "grid_20_horizons_s": round(grid_s, 3),
                "grid_finite": bool(finite),
                "uniform_probs_evidence": evidence,
            }
        )
    )


if __name__ == "__main__":
    main()
