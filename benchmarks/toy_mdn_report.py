"""ClassConditionedMDN beside ClassGMM on the toy dataset: fit time, metrics per horizon.

Fits both experts with default settings on ``make_toy_dataset(1000, seed=0)``
(its seeded train / validation / test split; the validation tracks stop the
MDN's training), then, with the true (one-hot) class probabilities:

- medians of ADE, AMD (the paper's squared form) and KLD at t = 10, 25, 50,
  75 and 90% of T, from :func:`topotorch.evaluation.driver.horizon_metrics`
  (the all-horizon path), for both experts;
- the MDN's numbers again from a straightforward reference: one
  ``posterior`` call per horizon and the metrics written out directly (dense
  2x2 solves); the two must agree;
- how far the MDN's posterior means at the observed steps are from the
  observations (median, metres), beside sigma;
- the time of a 20-horizon evaluation of all test trajectories;
- with uniform class probabilities, how well each ``class_weighting`` recovers
  the true class (accuracy of the top class, mean log P(true class)).

Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from topotorch.data.toy import make_toy_dataset
from topotorch.evaluation.driver import horizon_metrics
from topotorch.lowlevel.gmm import ClassGMM
from topotorch.lowlevel.mdn import ClassConditionedMDN
from topotorch.lowlevel.weighting import CLASS_WEIGHTINGS

FRACTIONS = (0.1, 0.25, 0.5, 0.75, 0.9)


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
    train, val, test = data.train, data.val, data.test
    n_steps = train.n_steps
    fit_s, models = {}, {}
    for name, model in (("mdn", ClassConditionedMDN(random_state=args.seed)),
                        ("gmm", ClassGMM(allocation="fixed", covariance="full", basis="none",
                                         random_state=args.seed))):  # the paper's structure
        t0 = time.perf_counter()
        models[name] = model.fit(train.trajectories, train.words, X_val=val.trajectories,
                                 words_val=val.words)
        fit_s[name] = round(time.perf_counter() - t0, 2)
    model = models["mdn"]

    Y = test.trajectories
    hs = [int(math.floor(f * n_steps + 0.5)) for f in FRACTIONS]
    probs = one_hot(model.classes_, test.words)
    grid_probs = np.repeat(probs[:, None], len(hs), axis=1)
    fast = {name: horizon_metrics(m, Y, hs, grid_probs, model.classes_, probs)
            for name, m in models.items()}
    t0 = time.perf_counter()
    horizon_metrics(model, Y, hs, grid_probs, model.classes_, probs)
    fast_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = reference_metrics(model, Y, hs, probs)
    ref_s = time.perf_counter() - t0
    agree = all(np.allclose(fast["mdn"][m], ref[m], rtol=1e-7, atol=1e-9) for m in ref)

    observed = []
    for t in hs:
        mix = model.posterior(Y, t, probs)
        top = mix.means[np.arange(len(Y)), mix.top_component()]
        observed.append(round(float(np.median(np.linalg.norm(top[:, :t] - Y[:, :t], axis=-1))), 4))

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
    for mode in CLASS_WEIGHTINGS:
        model.class_weighting = mode
        model.tau_ = 0.5 if mode == "tempered" else 1.0
        by_horizon = model.posterior_grid(Y, hs, uniform)
        lp = [by_horizon.mixture(j).class_log_probs() for j in range(len(hs))]
        evidence[mode] = {
            "class_accuracy": [round(float((p.argmax(1) == truth).mean()), 3) for p in lp],
            "mean_log_p_true": [round(float(p[rows, truth].mean()), 3) for p in lp],
        }
    model.class_weighting, model.tau_ = "joint", 1.0

    def medians(name, metric):
        return [round(float(np.median(fast[name][metric][:, j])), 4) for j in range(len(hs))]

    print(
        json.dumps(
            {
                "benchmark": "toy_mdn_report",
                "n_train": len(train),
                "n_val": len(val),
                "n_test": len(test),
                "T": n_steps,
                "classes": [list(w) for w in model.classes_],
                "num_threads": model.num_threads,
                "fit_s": fit_s,
                "epochs": model.n_epochs_,
                "best_epoch": model.best_epoch_,
                "horizons": hs,
                "class_probs": "true (one-hot)",
                "median_ade_m": {n: medians(n, "ade") for n in models},
                "median_amd": {n: medians(n, "amd") for n in models},
                "median_kld": {n: medians(n, "kld") for n in models},
                "mdn_observed_step_error_m": observed,
                "sigma_m": round(math.sqrt(model.obs_noise), 4),
                "metrics_s": round(fast_s, 3),
                "reference_s": round(ref_s, 3),
                "agree": bool(agree),
                "grid_20_horizons_s": round(grid_s, 3),
                "grid_finite": bool(finite),
                "uniform_probs_class_weighting": evidence,
            }
        )
    )


if __name__ == "__main__":
    main()
