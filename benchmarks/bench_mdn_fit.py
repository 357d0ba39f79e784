"""The conditional MDN's training on all of Grand Central, against the paper's GMM recipe.

    python -m benchmarks.bench_mdn_fit [--root PATH] [--threads 2]

One run, one machine, the same tracks (every training track of ``dataset=gc``: 4,984 to
train, 554 to validate, T = 100). Timed, once each:

- ``mdn``: ``python train.py dataset=gc lowlevel=mdn``'s expert, the defaults of
  :class:`~topotorch.lowlevel.mdn.ConditionalMDN` (frame chosen after a pilot of each,
  early stopping on the validation NLL, both frames trained), given VOMP's P(h | p) of
  every validation prefix and, from five folds' refits, of every training prefix, as
  :class:`~topotorch.predictor.TopologyInformedPredictor` fits it; the high level's fits
  and those class probabilities are timed apart (``highlevel_s``);
- ``paper``: the reference, the paper's per-class GMM (``lowlevel=gmm_paper``: three
  full-covariance components per class) on the same training tracks.

Target: the MDN's fit in at most 300 s of wall time on 2 CPU cores. Also reported: the
epochs run, the chosen epoch, and the validation NLL (nats per coordinate) before
training and at the chosen epoch. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch

from topotorch.data.gc import make_gc_dataset
from topotorch.data.splits import PAPER_SPLIT
from topotorch.highlevel import VOMP
from topotorch.lowlevel import ClassGMM
from topotorch.lowlevel.mdn import ConditionalMDN
from topotorch.predictor import TopologyInformedPredictor, fit_expert
from topotorch.selection import prediction_horizons


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("TOPOTORCH_GC_ROOT", "../shared/data/gc"))
    ap.add_argument("--threads", type=int, default=2, help="torch threads (2 cores)")
    args = ap.parse_args(argv)
    torch.set_num_threads(int(args.threads))
    data = make_gc_dataset(root=args.root, scene="gc", n_steps=100, time_base="normalized",
                           split=PAPER_SPLIT, seed=0)
    train, val = data.train, data.val
    mdn = ConditionalMDN(random_state=0)
    model = TopologyInformedPredictor(VOMP(), mdn)
    t0 = time.perf_counter()
    model.highlevel.fit(train.words, alphabet=train.scene.alphabet)
    model.scene_ = train.scene
    hs = prediction_horizons(train.n_steps)
    cuts = mdn.training_horizons(train.n_steps, hs)
    probs_val = model.horizon_class_probs(val, hs)
    probs_train = model.held_out_class_probs(train, cuts)  # as the predictor gives them
    t_high = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit_expert(mdn, train, val, probs_val, model.candidates_, hs, probs_train, cuts)
    t_mdn = time.perf_counter() - t0
    t0 = time.perf_counter()
    ClassGMM(n_components=3, allocation="fixed", covariance="full", basis="none",
             pooling="none", random_state=0).fit(train.trajectories, list(train.words))
    t_paper = time.perf_counter() - t0
    print(json.dumps({
        "benchmark": "mdn_fit_gc", "n_train": len(train), "n_val": len(val),
        "T": train.n_steps, "n_classes": len(mdn.classes_), "threads": int(args.threads),
        "highlevel_s": round(t_high, 2), "mdn_s": round(t_mdn, 2), "paper_s": round(t_paper, 2),
        "mdn_over_paper": round(t_mdn / t_paper, 2), "frame": mdn.frame_,
        "n_epochs": mdn.n_epochs_, "best_epoch": mdn.best_epoch_,
        "val_nll_start": round(mdn.initial_val_nll_, 4),
        "val_nll_chosen": round(mdn.best_val_nll_, 4),
        "target_met": bool(t_mdn <= 300.0 and mdn.best_val_nll_ < mdn.initial_val_nll_),
    }))


if __name__ == "__main__":
    main()
