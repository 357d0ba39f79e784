"""Fit time on all of Grand Central: the library's default expert against the paper's recipe.

    python -m benchmarks.bench_fit [--root PATH] [--repeats 2] [--auto] [--by-basis]

One run, one machine, the same tracks (every training track of ``dataset=gc``: 4,984
to train, 554 to validate), three fits timed (four with ``--auto``) (best of ``--repeats``):

- ``default``: what ``python train.py dataset=gc`` fits: VOMP with ``lowlevel=gmm``
  (the GMM family, ``AdaptedGMM``: the shared GMM choosing its basis, structure,
  components and pooling on the validation tracks, then the relevance factors of means
  and covariances), which also gives the naive baseline beside it (its shared fit);
- ``auto``: ``lowlevel=auto``, the default and the per-class GMM (``lowlevel=per_class``)
  each choosing on validation, and the choice between them by prediction (only with
  ``--auto``: it is the slowest fit);
- ``chosen_setting``: the default's expert refitted with every choice it made given
  (:meth:`~topotorch.lowlevel.AdaptedGMM.chosen_params`: relevances, K, the shared fit's
  basis, structure and pooling; no search, no held-out refits): what fitting the model
  the default ends with costs, choices apart, the floor under any search that ends
  there. ``chosen_setting_agrees`` is the largest difference between the two experts'
  validation log-likelihoods (0: the same model);
- ``paper``: the same predictor with the paper's low level (``lowlevel=gmm_paper``: 3
  full-covariance components per class, fixed, no pooling, no basis), fitted with the
  same validation tracks;
- ``paper_lowlevel``: that low level alone, ``ClassGMM.fit`` on the training tracks and
  their words (no high level): the like-for-like figure against ``authors``;
- ``authors``: the reference for the per-class GMM at the authors' settings: one
  scikit-learn ``GaussianMixture(3, covariance_type="full")`` per class on the same
  flattened 200-dimensional tracks and nothing else, as their code fits it.

``--by-basis`` times the default's shared fit once per trajectory basis candidate, that
basis fixed (what the search over bases spends on each). Targets: default <= 10 x
paper (it was 1.5 x before the default chose by prediction); the per-class GMM at the
authors' settings <= 1 x authors (``ClassGMM`` adds the conditioning tables to the same
EM; ``paper`` adds VOMP's fit too).
Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from sklearn.base import clone
from sklearn.mixture import GaussianMixture

from topotorch.data.gc import make_gc_dataset
from topotorch.data.splits import PAPER_SPLIT
from topotorch.highlevel import VOMP
from topotorch.lowlevel import AdaptedGMM, ClassGMM, NaiveGMM
from topotorch.lowlevel.basis import basis_candidates
from topotorch.lowlevel.covariance import forget_fits
from topotorch.predictor import TopologyInformedPredictor
from topotorch.selection import one_standard_error_choice


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        forget_fits()  # every timed fit runs its EM: none is served from an earlier one
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("TOPOTORCH_GC_ROOT", "../shared/data/gc"))
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--auto", action="store_true", help="time lowlevel=auto too")
    ap.add_argument("--by-basis", action="store_true",
                    help="time the default's shared fit with each trajectory basis fixed")
    args = ap.parse_args(argv)
    data = make_gc_dataset(root=args.root, scene="gc", n_steps=100, time_base="normalized",
                           split=PAPER_SPLIT, seed=0)
    train, val = data.train, data.val

    def fit(lowlevel):
        return TopologyInformedPredictor(VOMP(), lowlevel).fit(train, val)

    fitted = {}

    def default():
        fitted["adapted"] = fit(AdaptedGMM(shared=NaiveGMM(random_state=0)))

    def auto():
        fitted["auto_adapted"] = fit(AdaptedGMM(shared=NaiveGMM(random_state=0)))
        fitted["gmm"] = fit(ClassGMM(random_state=0))
        scores = {n: fitted[k].prediction_scores(val)
                  for n, k in (("adapted", "auto_adapted"), ("gmm", "gmm"))}
        fitted["chosen"] = one_standard_error_choice(scores, lambda n: n == "adapted")[0]

    paper = ClassGMM(n_components=3, allocation="fixed", covariance="full", basis="none",
                     pooling="none", random_state=0)
    flat = train.trajectories.reshape(len(train), -1)
    words = list(train.words)

    def authors():
        for w in sorted(set(words)):
            rows = [i for i, v in enumerate(words) if v == w]
            GaussianMixture(3, covariance_type="full", random_state=0).fit(flat[rows])

    t_default = _best(default, args.repeats)
    chosen = fitted["adapted"].lowlevel
    setting = clone(chosen).set_params(**chosen.chosen_params())

    def chosen_setting():
        fitted["chosen_setting"] = fit(clone(setting))

    t_setting = _best(chosen_setting, args.repeats)
    hs = [25, 50, 75]
    agrees = float(np.max(np.abs(
        fitted["chosen_setting"].lowlevel.future_log_likelihood(val.trajectories, hs)
        - chosen.future_log_likelihood(val.trajectories, hs))))
    t_auto = _best(auto, 1) if args.auto else None
    t_paper = _best(lambda: fit(paper), args.repeats)
    t_paper_low = _best(lambda: clone(paper).fit(train.trajectories, words), args.repeats)
    by_basis = {}
    if args.by_basis:
        shared = fitted["adapted"].lowlevel.shared_
        for b, nb in basis_candidates("auto", "auto", train.n_steps):
            label = "none" if nb is None else f"{b}-{nb}"
            one = clone(shared).set_params(basis=b, n_basis=nb or "auto")
            by_basis[label] = round(_best(lambda one=one: one.fit(
                train.trajectories, X_val=val.trajectories), 1), 3)
    t_authors = _best(authors, args.repeats)
    print(json.dumps({
        "benchmark": "fit_gc", "n_train": len(train), "n_val": len(val), "T": train.n_steps,
        "n_classes": len(set(words)),
        "default_s": round(t_default, 3),
        "auto_s": None if t_auto is None else round(t_auto, 3),
        "chosen_setting_s": round(t_setting, 3),
        "chosen_setting_agrees": agrees,
        "shared_fit_by_basis_s": by_basis or None,
        "paper_s": round(t_paper, 3),
        "authors_s": round(t_authors, 3),
        "default_over_paper": round(t_default / t_paper, 2),
        "chosen_setting_over_paper": round(t_setting / t_paper, 2),
        "paper_over_authors": round(t_paper / t_authors, 2),
        "paper_lowlevel_s": round(t_paper_low, 3),
        "paper_lowlevel_over_authors": round(t_paper_low / t_authors, 2),
        "auto_chosen": fitted.get("chosen"),
        "adapted_components": int(fitted["adapted"].lowlevel.n_components_),
        "adapted_relevance": [fitted["adapted"].lowlevel.relevance_,
                              fitted["adapted"].lowlevel.covariance_relevance_],
        "paper_components": int(paper.n_components_),
        "targets_met": bool(t_default <= 10 * t_paper and t_paper_low <= t_authors),
        "cpu_count": os.cpu_count(),
    }))


if __name__ == "__main__":
    main()
