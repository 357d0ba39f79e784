"""Online updates against recomputing the posterior from scratch at every step.

    python -m benchmarks.bench_online [--tracks 100] [--ref-tracks 20] [--expert gmm|mdn]

A Grand Central-sized model (30 classes x 3 components, T = 100, on an ATC-like
scene with five pillars; seeded synthetic data) streams ``--tracks`` test tracks
point by point through :class:`topotorch.OnlinePredictor` (timestamps every dt,
so each update completes one step). The reference calls
``TopologyInformedPredictor.posterior`` on the whole prefix after every point of
the first ``--ref-tracks`` tracks (20 by default: a few milliseconds a step, one direct
conditioning of the prefix); both must agree to 1e-9 on every step (weights, means,
covariance blocks). The speed-up compares the two on the same steps. The targets: a
median update of at most 1 ms, and that agreement. Prints one JSON line.

``--expert mdn``: the conditional MDN (:class:`topotorch.lowlevel.mdn.ConditionalMDN`,
trained for a few epochs on the same 4000 paths, one torch thread) in place of the GMM.
Its online update is one network call on the prefix; its target is a median of at most
2 ms, and the batch posterior on the same prefix is the agreement reference.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections import Counter

import numpy as np

from benchmarks.scenes import atc_like_scene, random_boundary_trajectories
from topotorch.highlevel.vomp import VOMP
from topotorch.lowlevel.gmm import ClassGMM
from topotorch.online import OnlinePredictor
from topotorch.predictor import TopologyInformedPredictor
from topotorch.topology import signatures

N_CLASSES, N_PER_CLASS, T, DT = 30, 3, 100, 0.5
AGREEMENT = 1e-9  # the largest difference from the batch posterior allowed


def build_model(seed: int):
    """VOMP on the words of 4000 synthetic paths; a ClassGMM of the 30 commonest classes."""
    scene = atc_like_scene()
    X = random_boundary_trajectories(scene, 4000, T, seed)
    words = signatures(X, scene)
    classes = [w for w, _ in Counter(words).most_common(N_CLASSES)]
    tt = np.arange(T)
    means, covs, comp_class = [], [], []
    for c, w in enumerate(classes):
        members = X[[i for i, v in enumerate(words) if v == w]]
        # three components: the class split in thirds by where it is halfway through
        order = np.argsort(members[:, T // 2, 0] + members[:, T // 2, 1])
        for j, part in enumerate(np.array_split(members[order], N_PER_CLASS)):
            mu = part.mean(0)
            var = np.maximum(((part - mu) ** 2).mean((0, 1)), 0.05)
            scale = 5.0 + 10.0 * j  # smooth correlated deviations, one time scale each
            kt = np.exp(-0.5 * ((tt[:, None] - tt[None]) / scale) ** 2)
            covs.append(np.kron(kt, np.diag(var)) + 1e-3 * np.eye(2 * T))
            means.append(mu)
            comp_class.append(c)
    gmm = ClassGMM.from_components(
        np.array(means), np.array(covs), np.array(comp_class), classes, obs_noise=0.1
    )
    high = VOMP().fit(words, alphabet=scene.alphabet)
    model = TopologyInformedPredictor(high, gmm)
    model.scene_, model.n_steps_ = scene, T
    return model


def build_mdn_model(seed: int):
    """VOMP and a ConditionalMDN (3 components per class, one thread) on 4000 paths."""
    from topotorch.data.trajectories import TrajectorySet
    from topotorch.lowlevel.mdn import ConditionalMDN

    scene = atc_like_scene()
    X = random_boundary_trajectories(scene, 4000, T, seed)
    data = TrajectorySet(X, signatures(X, scene), scene)
    mdn = ConditionalMDN(frame="heading", max_epochs=3, windows_per_epoch=5000,
                         train_step=0.1, num_threads=1, random_state=seed)
    return TopologyInformedPredictor(VOMP(), mdn).fit(data)


def max_diff(a, b) -> float:
    return max(
        float(np.abs(a.weights - b.weights).max()),
        float(np.abs(a.means - b.means).max()),
        float(np.abs(a.covs - b.covs).max()),
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", type=int, default=100)
    parser.add_argument("--ref-tracks", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--expert", choices=("gmm", "mdn"), default="gmm")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")  # random paths may cut through pillars: flagged, not shown
    model = build_model(args.seed) if args.expert == "gmm" else build_mdn_model(args.seed)
    tracks = random_boundary_trajectories(model.scene_, args.tracks, T, args.seed + 1)
    online = OnlinePredictor(model, dt=DT)
    n_ref = min(args.ref_tracks, args.tracks)
    online_s, ref_s, worst = [], [], 0.0
    for i, track in enumerate(tracks):
        online.reset()
        for k in range(T):
            t0 = time.perf_counter()
            pred = online.update(track[k], t=k * DT)
            online_s.append(time.perf_counter() - t0)
            if i < n_ref:
                t0 = time.perf_counter()
                batch = model.posterior(track[None, : k + 1], k + 1)
                ref_s.append(time.perf_counter() - t0)
                worst = max(worst, max_diff(pred.mixture, batch))
    on, ref = np.array(online_s) * 1e3, np.array(ref_s) * 1e3
    on_ref = on[: len(ref)]
    speedup = float(np.median(ref) / np.median(on_ref))
    mdn = args.expert == "mdn"
    out = {
        "benchmark": "online_update",
        "expert": type(model.lowlevel).__name__,
        "n_tracks": args.tracks,
        "n_ref_tracks": n_ref,
        "T": T,
        "n_classes": len(model.lowlevel.classes_),
        "n_components": int(model.lowlevel.n_components_),
        "online_median_ms": round(float(np.median(on)), 4),
        "online_p99_ms": round(float(np.percentile(on, 99)), 4),
        "recompute_median_ms": round(float(np.median(ref)), 4),
        "recompute_p99_ms": round(float(np.percentile(ref, 99)), 4),
        "speedup_median": round(speedup, 1),
        "speedup_total": round(float(ref.sum() / on_ref.sum()), 1),
        "max_abs_diff": float(worst),
        "agree": bool(worst <= AGREEMENT),
        "targets_met": bool(np.median(on) <= (2.0 if mdn else 1.0) and worst <= AGREEMENT),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
