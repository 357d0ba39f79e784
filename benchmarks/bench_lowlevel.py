"""All-horizon GMM conditioning and metrics vs a per-horizon dense solve.

30 classes x 3 components, T = 100 (200 dimensions), 1,000 test
trajectories, all 100 horizons. The fast path is the whole metric
computation (``horizon_metrics``); the reference conditions every query at
every horizon for every component with numpy.linalg.solve on the observed
block, then evaluates the same metric functions. The reference runs on a few
queries and is extrapolated linearly to all of them (the JSON says so).

The model is the paper's per-class mixture (3 full-covariance components per
class, scikit-learn's EM on each class's tracks, assembled with
``ClassGMM.from_components``): what is timed here is the conditioning, not the
library's fit and its choices on validation (``benchmarks.bench_fit`` times those).

Also measured in the same run: the added cost of coherent best-of-20
sampling at every horizon, ``factor_s`` (``future_scale_tril`` at all
horizons) and ``sample_s`` (``sample_mixture`` for all queries, 20 draws,
grouped by component), the conditional means coming from the same
``iter_posterior_grid`` the metrics use (its time is not counted). Their reference:
dense conditional covariances (numpy.linalg.solve + cholesky) at a few
horizons, and a per-draw loop on a few queries, both extrapolated.
Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import time

import numpy as np
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from topotorch.distributions import TrajectoryMixture, blas_threads, sample_mixture
from topotorch.evaluation.driver import BASE_METRICS as METRIC_NAMES
from topotorch.evaluation.driver import horizon_metrics, mixture_metrics
from topotorch.evaluation.metrics import kld
from topotorch.lowlevel.gmm import ClassGMM


def synthetic(n_classes: int, per_class: int, n_test: int, n_steps: int, seed: int):
    """Smooth random paths: a class mean (start to end through a via point) plus smooth noise."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_steps)[:, None]
    ends = rng.uniform(0.0, 20.0, size=(n_classes, 3, 2))
    mean = (1 - s) ** 2 * ends[:, None, 0] + 2 * s * (1 - s) * ends[:, None, 1]
    mean = mean + s**2 * ends[:, None, 2]  # (C, T, 2) quadratic Bezier
    basis = np.stack([np.sin(np.pi * (j + 1) * s[:, 0]) for j in range(4)], axis=1)  # (T, 4)

    def draw(labels):
        coef = rng.normal(scale=0.8, size=(len(labels), 4, 2)) / np.arange(1, 5)[None, :, None]
        x = mean[labels] + np.einsum("tj,njd->ntd", basis, coef)
        return x + rng.normal(scale=0.05, size=x.shape)

    train_labels = np.repeat(np.arange(n_classes), per_class)
    test_labels = rng.integers(0, n_classes, size=n_test)
    return draw(train_labels), train_labels, draw(test_labels)


def per_class_mixture(X: np.ndarray, labels: np.ndarray, n_components: int,
                      seed: int) -> ClassGMM:
    """The paper's per-class GMM: one EM (full covariances) per class, as a ClassGMM."""
    means, covs, comp_class, log_w = [], [], [], []
    classes = np.unique(labels)
    for c, label in enumerate(classes):
        flat = X[labels == label].reshape(int(np.sum(labels == label)), -1)
        gm = GaussianMixture(n_components, covariance_type="full", random_state=seed).fit(flat)
        means.append(gm.means_)
        covs.append(gm.covariances_)
        log_w.append(np.log(gm.weights_))
        comp_class += [c] * n_components
    counts = np.bincount(np.searchsorted(classes, labels))
    return ClassGMM.from_components(
        np.concatenate(means), np.concatenate(covs), np.array(comp_class),
        [(int(label) + 1,) for label in classes], np.concatenate(log_w), counts)


def reference_metrics(model: ClassGMM, Y: np.ndarray, horizons, k: int) -> dict:
    """Per query, per horizon, per component: a dense solve of the observed block."""
    n_steps, noise = model.n_steps_, float(model.obs_noise)
    means, covs = model.means_, model.covariances_
    n_comp, dim = means.shape
    prior = model._component_log_prior(None, None, (1,))[0]
    out = {name: np.empty((len(Y), len(horizons))) for name in METRIC_NAMES}
    for b, y in enumerate(Y.reshape(len(Y), -1)):

        def condition(t, y=y):
            o = 2 * t
            lw = np.empty(n_comp)
            mu = np.empty((n_comp, dim))
            blocks = np.empty((n_comp, n_steps, 2, 2))
            for c in range(n_comp):
                m, S = means[c], covs[c]
                A = S[:o, :o] + noise * np.eye(o)
                res = y[:o] - m[:o]
                sol = np.linalg.solve(A, np.column_stack([S[:o, :], res]))
                _, logdet = np.linalg.slogdet(A)
                lw[c] = prior[c] - 0.5 * (res @ sol[:, -1] + logdet + o * math.log(2 * math.pi))
                mu[c] = m + S[:, :o] @ sol[:, -1]
                post = S - S[:, :o] @ sol[:, :-1]
                idx = np.arange(n_steps)
                blocks[c] = post.reshape(n_steps, 2, n_steps, 2)[idx, :, idx, :]
            lw -= np.logaddexp.reduce(lw)
            return lw, mu.reshape(n_comp, n_steps, 2), blocks

        lw_full, _, _ = condition(n_steps)
        for j, t in enumerate(horizons):
            lw, mu, blocks = condition(int(t))
            mix = TrajectoryMixture(lw[None], mu[None], blocks[None], model.component_class_)
            res = mixture_metrics(Y[b : b + 1], None, None, int(t), mix, lw_full[None], k=k)
            res["kld"] = kld(lw_full[None], lw[None])
            for name in METRIC_NAMES:
                out[name][b, j] = res[name][0]
    return out


def sampling_cost(model: ClassGMM, Y: np.ndarray, horizons, n_samples: int, seed: int) -> dict:
    """Seconds for the factors and the coherent samples at every horizon (means excluded)."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    log_w, _, per_horizon = model.iter_posterior_grid(Y, horizons)
    factor_s = sample_s = 0.0
    finite = True
    for j, means, _ in per_horizon:
        t = int(horizons[j])
        t0 = time.perf_counter()
        fac = model.future_scale_tril(t)
        factor_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        s = sample_mixture(log_w[:, j], means, fac[None], None, t, n_samples, generator=gen)
        sample_s += time.perf_counter() - t0
        finite = finite and bool(np.isfinite(s).all())
    return {"factor_s": factor_s, "sample_s": sample_s, "finite": finite}


def reference_sampling(model: ClassGMM, Y, horizons, n_samples, n_queries, ref_horizons, seed):
    """Dense factors at ``ref_horizons`` (max rel diff, seconds) and a per-draw sampling loop."""
    noise = float(model.obs_noise)
    covs = model.covariances_
    factor_s, diff = 0.0, 0.0
    for t in ref_horizons:
        o = 2 * int(t)
        t0 = time.perf_counter()
        dense = []
        for c in range(len(covs)):
            S = covs[c]
            gain = np.linalg.solve(S[:o, :o] + noise * np.eye(o), S[:o, o:])
            dense.append(np.linalg.cholesky(S[o:, o:] - S[o:, :o] @ gain))
        factor_s += time.perf_counter() - t0
        fast = model.future_scale_tril(int(t))
        for c, L in enumerate(dense):
            diff = max(diff, float(np.max(np.abs(fast[c] - L)) / np.max(np.abs(L))))
    rng = np.random.default_rng(seed)
    grid = model.posterior_grid(Y[:n_queries], horizons)
    t0 = time.perf_counter()
    for j, t in enumerate(horizons):
        fac = model.future_scale_tril(int(t))
        w = np.exp(grid.log_weights[:, j])
        for b in range(n_queries):
            for _ in range(n_samples):
                c = rng.choice(len(w[b]), p=w[b] / w[b].sum())
                x = grid.means[b, j, c].copy()
                x[int(t):] += (fac[c] @ rng.standard_normal(fac.shape[-1])).reshape(-1, 2)
    loop_s = time.perf_counter() - t0
    return {"factor_s": factor_s, "factor_rel_diff": diff, "loop_s": loop_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--classes", type=int, default=30)
    parser.add_argument("--per-class", type=int, default=60)
    parser.add_argument("--test", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--ref-queries", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--ref-horizons", type=int, default=5)
    args = parser.parse_args()

    X, labels, Y = synthetic(args.classes, args.per_class, args.test, args.steps, args.seed)
    t0 = time.perf_counter()
    with threadpool_limits(1):  # small EMs: on a busy machine a second thread waits for a core
        model = per_class_mixture(X, labels, 3, args.seed)
    fit_s = time.perf_counter() - t0
    horizons = np.arange(1, args.steps + 1)

    t0 = time.perf_counter()
    fast = horizon_metrics(model, Y, horizons, k=5)
    eval_s = time.perf_counter() - t0
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB

    n_ref = min(args.ref_queries, args.test)
    t0 = time.perf_counter()
    # one BLAS thread, as the fast path's solves use: both see the same machine
    with blas_threads(1):
        ref = reference_metrics(model, Y[:n_ref], horizons, k=5)
    ref_s = time.perf_counter() - t0
    ref_full_s = ref_s * args.test / n_ref
    diffs = {
        name: float(np.max(np.abs(fast[name][:n_ref] - ref[name]) / (1.0 + np.abs(ref[name]))))
        for name in METRIC_NAMES
    }
    max_diff = max(diffs.values())

    samp = sampling_cost(model, Y, horizons, args.samples, args.seed)
    ref_h = np.unique(np.linspace(1, args.steps - 1, args.ref_horizons).astype(int))
    with blas_threads(1):
        ref_samp = reference_sampling(model, Y, horizons, args.samples, n_ref, ref_h, args.seed)
    ref_factor_full = ref_samp["factor_s"] * len(horizons) / len(ref_h)
    ref_sample_full = ref_samp["loop_s"] * args.test / n_ref
    # every metric at every horizon that leaves a future point (at t = T coverage has none)
    before_end = horizons < args.steps
    finite = all(np.isfinite(v[:, before_end]).all() for v in fast.values())
    speedup = ref_full_s / eval_s
    print(
        json.dumps(
            {
                "benchmark": "lowlevel_all_horizon_metrics",
                "classes": args.classes,
                "components": int(model.n_components_),
                "T": args.steps,
                "dims": 2 * args.steps,
                "test_trajectories": args.test,
                "horizons": len(horizons),
                "fit_s": round(fit_s, 2),
                "eval_s": round(eval_s, 2),
                "reference": "per query x horizon x component numpy.linalg.solve + same metrics",
                "reference_queries_run": n_ref,
                "reference_s_measured": round(ref_s, 2),
                "reference_s_extrapolated": round(ref_full_s, 1),
                "reference_extrapolated": n_ref < args.test,
                "speedup": round(speedup, 1),
                "peak_rss_gib": round(peak_gb, 2),
                "max_rel_diff_vs_reference": max_diff,
                "agree": bool(max_diff < 1e-6 and finite),
                "targets_met": bool(eval_s <= 30 and speedup >= 20 and peak_gb <= 4),
                "samples_per_query": args.samples,
                "factor_s": round(samp["factor_s"], 2),
                "sample_s": round(samp["sample_s"], 2),
                "sampling_added_s": round(samp["factor_s"] + samp["sample_s"], 2),
                "samples_finite": samp["finite"],
                "sampling_reference": "dense solve + cholesky per component (factors), "
                "per-draw matmul loop (samples)",
                "reference_factor_s_extrapolated": round(ref_factor_full, 1),
                "reference_sample_s_extrapolated": round(ref_sample_full, 1),
                "factor_max_rel_diff_vs_reference": ref_samp["factor_rel_diff"],
            }
        )
    )


if __name__ == "__main__":
    main()
