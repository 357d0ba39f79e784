"""Toy dataset: medians of ADE, AMD and KLD at 25/50/75% of T for the GMM experts.

ClassGMM with the true class (one-hot on the true word) and with uniform
class probabilities, and the NaiveGMM with as many components. KLD's
reference is the weights given the whole trajectory with the true class.
Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from topotorch.data.toy import make_toy_dataset
from topotorch.evaluation.driver import horizon_metrics
from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    data = make_toy_dataset(args.n, seed=args.seed)
    train, test = data.train, data.test
    n_steps = train.n_steps
    horizons = [int(f * n_steps) for f in (0.25, 0.5, 0.75)]
    # the paper's structure (fixed counts, full covariances, no basis)
    model = ClassGMM(allocation="fixed", covariance="full", basis="none",
                     random_state=args.seed).fit(train.trajectories, train.words)
    naive = NaiveGMM.matching(model).fit(train.trajectories)
    keep = [i for i, w in enumerate(test.words) if w in model.classes_]
    Y = test.trajectories[keep]
    truth = np.array([model.classes_.index(test.words[i]) for i in keep])
    onehot = np.eye(len(model.classes_))[truth]  # (N, C)
    uniform = np.full_like(onehot, 1.0 / len(model.classes_))
    h = len(horizons)
    rows = {
        "ClassGMM (true class)": horizon_metrics(
            model, Y, horizons, np.repeat(onehot[:, None], h, 1), full_class_probs=onehot
        ),
        "ClassGMM (uniform)": horizon_metrics(
            model, Y, horizons, np.repeat(uniform[:, None], h, 1), full_class_probs=onehot
        ),
        "NaiveGMM": horizon_metrics(naive, Y, horizons),
    }
    out = {
        "dataset": f"toy n={args.n} seed={args.seed}",
        "T": n_steps,
        "horizons": horizons,
        "test_trajectories": len(Y),
        "components": int(model.n_components_),
        "medians": {
            name: {
                m: [float(f"{v:.4g}") for v in np.median(res[m], axis=0)]
                for m in ("ade", "amd", "kld")
            }
            for name, res in rows.items()
        },
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
