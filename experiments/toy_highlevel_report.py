"""Toy-dataset quality of each high-level predictor at 25%, 50% and 75% of the trajectory.

Fits VOMP, NGram and the autoregressive model (defaults) on the training words of
``make_toy_dataset(1000, seed=0)`` (its seeded 80/20 split), takes the partial
signatures of the test trajectories after the first t = floor(f * T) points, and
reports log-loss (nats) and top-1 accuracy of the true class under P(h | p_t), plus
Brier score and fallback rate. Prints one JSON line.
"""

from __future__ import annotations

import json
import time

from topotorch.data.toy import make_toy_dataset
from topotorch.evaluation.signature_metrics import signature_metrics
from topotorch.highlevel import VOMP, AutoregressiveSignatureModel, NGram
from topotorch.topology import partial_signatures
from topotorch.topology.words import alphabet

FRACTIONS = (0.25, 0.5, 0.75)


def main() -> None:
    data = make_toy_dataset(1000, seed=0)
    T = data.test.trajectories.shape[1]
    steps = [int(f * T) for f in FRACTIONS]
    partials_all = partial_signatures(data.test.trajectories, data.scene)
    partials = [[row[t - 1] for t in steps] for row in partials_all]
    letters = alphabet(len(data.scene.obstacles))
    out = {
        "report": "toy_highlevel",
        "n_train": len(data.train.words),
        "n_test": len(data.test.words),
        "T": T,
        "t": steps,
    }
    models = {
        "vomp": VOMP(),
        "ngram": NGram(),
        "autoregressive": AutoregressiveSignatureModel(),
    }
    for name, model in models.items():
        t0 = time.perf_counter()
        model.fit(data.train.words, alphabet=letters)
        fit_s = time.perf_counter() - t0
        m = signature_metrics(model, data.test.words, partials)
        out[name] = {
            "log_loss": [round(float(v), 4) for v in m["log_loss"]],
            "top1_accuracy": [round(float(v), 4) for v in m["top1_accuracy"]],
            "brier": [round(float(v), 4) for v in m["brier"]],
            "fallback_rate": [round(float(v), 4) for v in m["fallback_rate"]],
            "fit_s": round(fit_s, 3),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
