"""Two finished runs on the same data, scored on their shared test split and paired per track.

    python -m experiments.compare_runs RUN_A RUN_B [--fractions 0.25 0.5 0.75] [--protocol future]

Each run folder holds its ``model.pt``; the test split is rebuilt from the dataset that
RUN_A's file records (RUN_B's record must be the same, or the command refuses), read as
data by :func:`topotorch.pipeline.schema.recorded_dataset` (an allowlisted factory with
checked arguments: nothing in a folder is instantiated by name). Every method of
both files (ours, and each stored baseline, named ``<run>:<method>``) is scored at the
given fractions of T under RUN_A's protocol (or ``--protocol``: ``future`` scores the
unobserved points alone, the same models), by the library's own metrics
(:func:`topotorch.evaluation.driver.horizon_metrics`); RUN_B's ours is then compared with
each of RUN_A's methods, paired per track with a 95% bootstrap interval: the median ADE's
relative improvement (the paper's) and the difference of the mean NLL of the scored
points. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import topotorch
from topotorch.evaluation.driver import horizon_metrics
from topotorch.evaluation.stats import paired_bootstrap, paired_mean_difference
from topotorch.pipeline.schema import recorded_dataset


def _scores(model, baselines, test, hs, protocol) -> dict[str, dict[str, np.ndarray]]:
    out = {"ours": horizon_metrics(model.lowlevel, test.trajectories, hs,
                                   model.horizon_class_probs(test, hs), model.candidates_,
                                   protocol=protocol, valid=test.valid)}
    for name, b in baselines.items():
        out[name] = horizon_metrics(b.expert, test.trajectories, hs, protocol=protocol,
                                    valid=test.valid)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--fractions", type=float, nargs="+", default=[0.25, 0.5, 0.75])
    parser.add_argument("--protocol", choices=("paper", "future"), default=None,
                        help="the steps scored (default: RUN_A's evaluation.protocol)")
    args = parser.parse_args(argv)
    bundles = [topotorch.load(r / "model.pt") for r in (args.run_a, args.run_b)]
    records = [b.meta.get("config", {}) if isinstance(b.meta, dict) else {} for b in bundles]
    if any("dataset" not in r for r in records):
        sys.exit("error: a model file does not record its dataset")
    if records[0]["dataset"] != records[1]["dataset"] \
            or records[0].get("seed") != records[1].get("seed"):
        sys.exit("error: the two runs were not made on the same data (dataset and seed)")
    factory, kwargs = recorded_dataset(records[0]["dataset"], str(args.run_a / "model.pt"))
    test = factory(**kwargs).test
    hs = sorted({max(1, min(test.n_steps - 1, round(f * test.n_steps))) for f in args.fractions})
    recorded = (records[0].get("evaluation") or {}).get("protocol", "paper")
    protocol = args.protocol or ("future" if recorded == "future" else "paper")
    scored = {}
    for run, bundle in zip((args.run_a, args.run_b), bundles, strict=True):
        for name, values in _scores(bundle.model, bundle.baselines, test, hs, protocol).items():
            scored[f"{run.name}:{name}"] = values
    ours_b = scored[f"{args.run_b.name}:ours"]
    labels = [f"{100 * t / test.n_steps:.0f}%" for t in hs]
    print(f"{args.run_b.name}:ours against each method, {len(test)} test tracks, protocol "
          f"{protocol}, paired "
          f"per track (95% bootstrap CI; ADE: median improvement, NLL: mean difference, "
          f"nats per point, positive favours {args.run_b.name}:ours)\n")
    print("| method | " + " | ".join(f"ADE {x}" for x in labels) + " | "
          + " | ".join(f"NLL {x}" for x in labels) + " |")
    print("|---" * (1 + 2 * len(hs)) + "|")
    for name, values in scored.items():
        if name == f"{args.run_b.name}:ours":
            continue
        ade = [paired_bootstrap(values["ade"][:, j], ours_b["ade"][:, j], seed=j)
               for j in range(len(hs))]
        nll = [paired_mean_difference(values["nll"][:, j], ours_b["nll"][:, j], seed=j)
               for j in range(len(hs))]
        cells = [f"{100 * c.improvement:+.1f}% [{100 * c.ci[0]:+.1f}, {100 * c.ci[1]:+.1f}]"
                 f"{' tie' if c.tie else ''} ({c.baseline_median:.3g} vs {c.ours_median:.3g})"
                 for c in ade]
        cells += [f"{d.difference:+.3f} [{d.ci[0]:+.3f}, {d.ci[1]:+.3f}]" for d in nll]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
