"""Where AMD is lost: the highest-weight component against the weight on the others.

    python -m experiments.amd_parts [--out FILE] OVERRIDE [OVERRIDE ...]

Trains one run of ``python train.py OVERRIDE ...`` in a temporary folder, loads its
model file (ours and the naive GMM beside it), and scores the test tracks at 25 / 50 /
75% of T under the run's protocol; with ``evaluation.cv_folds=K``, each fold's model
scores that fold's test tracks, so every track is scored once. The paper's AMD is a
weighted sum over components, sum_k w_k d_k, with d_k the mean squared Mahalanobis
distance of the truth to component k; it splits into

- ``top``: d_k of the highest-weight component alone (where the best mode is, and how
  well its covariance fits the truth);
- ``rest``: sum over the other components of w_k d_k (how much weight is spread, and
  how far the truth is from where it went).

Beside them: the effective number of components 1 / sum_k w_k^2 and the NLL (a proper
score, which AMD is not). Each cell is the median over the test tracks, ours / naive,
and (but for ``rest`` and n_eff) the paired improvement (naive - ours) / naive of the
medians with its 95% bootstrap interval (NLL: the difference in nats). Prints a
markdown table and one JSON line; ``--out`` writes the table with the command that made
it.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir

import topotorch
from topotorch._atomic import atomic_write
from topotorch.distributions import TrajectoryMixture
from topotorch.evaluation import metrics
from topotorch.evaluation.stats import paired_bootstrap
from topotorch.pipeline import register, train
from topotorch.pipeline.build import build_data, cv_fold_splits
from topotorch.resources import config_dir

FRACTIONS = (0.25, 0.5, 0.75)
QUANTITIES = ("amd", "top", "rest", "n_eff", "nll")
# near 0 or near 1 for a decisive mixture: a relative change of their medians says nothing
MEDIANS_ONLY = ("rest", "n_eff")


def parts(truth: np.ndarray, mixture: TrajectoryMixture, steps) -> dict[str, np.ndarray]:
    """Per track: AMD, its top-component and rest parts, n_eff and NLL."""
    lw = np.asarray(mixture.log_weights, dtype=np.float64)
    top = np.argmax(lw, axis=-1)
    b = np.arange(len(lw))
    alone = TrajectoryMixture(log_weights=np.zeros((len(lw), 1)),
                              means=np.asarray(mixture.means)[b, top][:, None],
                              covs=np.broadcast_to(mixture.covs, mixture.means.shape + (2,))
                              [b, top][:, None],
                              component_class=np.full(1, -1), t_obs=mixture.t_obs)
    amd = metrics.amd(truth, mixture, steps)
    d_top = metrics.amd(truth, alone, steps)
    w = np.exp(lw)
    return {"amd": amd, "top": d_top, "rest": amd - w[b, top] * d_top,
            "n_eff": 1.0 / np.sum(w**2, axis=-1), "nll": metrics.nll(truth, mixture, steps)}


def _scored_sets(cfg, folder: Path) -> list[tuple[object, object]]:
    """(bundle, test tracks) of the run: one pair, or one per fold with
    ``evaluation.cv_folds`` (each fold's tracks split as the run split them, and checked
    against the sizes it recorded)."""
    data = build_data(cfg.dataset)
    if not cfg.evaluation.get("cv_folds"):
        return [(topotorch.load(folder / "model.pt"), data.test)]
    folds = cv_fold_splits(cfg, data)
    recorded = json.loads((folder / "metrics.json").read_text())["folds"]
    rebuilt = [{"train": len(f.train), "val": len(f.val), "test": len(f.test)} for f in folds]
    if rebuilt != recorded:
        raise RuntimeError(f"the folds rebuilt here {rebuilt} are not the run's {recorded}")
    return [(topotorch.load(folder / "folds" / str(i) / "model.pt"), f.test)
            for i, f in enumerate(folds)]


def measure(overrides: list[str], folder: Path) -> dict:
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3",
                               job_name="amd_parts"):
        cfg = compose("train", overrides=["name=amd_parts", *overrides, "save_model=true",
                                          "evaluation.figures=false",
                                          "evaluation.progress=false"])
    train(cfg, output_dir=folder)
    scored = _scored_sets(cfg, folder)
    out = {}
    for f in FRACTIONS:
        ours, naive = [], []
        for bundle, test in scored:
            y, n_steps = test.trajectories, test.n_steps
            t = int(round(f * n_steps))
            steps = metrics.step_mask(n_steps, t, test.valid,
                                      future_only=cfg.evaluation.protocol == "future")
            ours.append(parts(y, bundle.model.posterior(y, t), steps))
            naive.append(parts(y, bundle.baselines["naive"].posterior(y, t), steps))
        ours = {q: np.concatenate([o[q] for o in ours]) for q in QUANTITIES}
        naive = {q: np.concatenate([o[q] for o in naive]) for q in QUANTITIES}
        out[f"{round(100 * f)}%"] = {
            q: {"ours": float(np.median(ours[q])), "naive": float(np.median(naive[q])),
                "paired": paired_bootstrap(naive[q], ours[q], seed=int(cfg.seed),
                                           relative=q != "nll")}
            for q in QUANTITIES}
    return out


def _cell(q: str, c: dict) -> str:
    if q in MEDIANS_ONLY:
        return f"{c['ours']:.3g} / {c['naive']:.3g}"
    p = c["paired"]
    lo, hi = p.ci
    if q == "nll":
        change = f"{p.improvement:+.3f} [{lo:+.3f}, {hi:+.3f}]"
    else:
        change = f"{100 * p.improvement:+.1f}% [{100 * lo:+.0f}, {100 * hi:+.0f}]"
    return f"{c['ours']:.3g} / {c['naive']:.3g}, {change}"


def table(result: dict) -> str:
    head = ["horizon", "AMD", "top component", "rest of the weight", "n_eff", "NLL"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for h, cells in result.items():
        rows.append("| " + " | ".join([h, *(_cell(q, cells[q]) for q in QUANTITIES)]) + " |")
    return "\n".join(rows)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("overrides", nargs="+")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        result = measure(args.overrides, Path(tmp) / "run")
    text = table(result)
    print(text)
    print(json.dumps({"benchmark": "amd_parts", "overrides": args.overrides,
                      "result": {h: {q: {"ours": c["ours"], "naive": c["naive"],
                                         "improvement": c["paired"].improvement,
                                         "ci": list(c["paired"].ci)}
                                     for q, c in cells.items()}
                                 for h, cells in result.items()}}))
    if args.out is not None:
        command = "python -m experiments.amd_parts " + " ".join(map(shlex.quote,
                                                                    args.overrides))
        with atomic_write(args.out) as fh:
            fh.write(f"Made by `{command}`.\n\n{text}\n")


if __name__ == "__main__":
    main(sys.argv[1:])
