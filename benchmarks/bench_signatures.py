"""Full and partial h-signatures: topotorch against a per-segment, per-obstacle loop.

    python benchmarks/bench_signatures.py [--n 10000] [--ref-n 1000]

Prints one JSON line. The reference runs on the first ``--ref-n`` trajectories
and its time is extrapolated linearly to ``n`` (the line says so).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

from benchmarks.scenes import atc_like_scene, random_boundary_trajectories
from topotorch.topology import partial_signatures, signatures


def reference_letters(path, scene):
    """Straightforward loop: each segment, each obstacle, half-open crossing test."""
    d, nrm = scene.ray_direction, scene.ray_normal
    letters = []
    for i in range(len(path) - 1):
        a, b = path[i], path[i + 1]
        hits = []
        for k, obs in enumerate(scene.obstacles):
            r = obs.reference_point
            va, vb = float(np.dot(a - r, nrm)), float(np.dot(b - r, nrm))
            if (va >= 0) == (vb >= 0):
                continue
            lam = va / (va - vb)
            ua, ub = float(np.dot(a - r, d)), float(np.dot(b - r, d))
            u = ua + lam * (ub - ua)
            if 0 <= u < scene.ray_lengths[k]:
                hits.append((lam, -(k + 1) if va >= 0 else k + 1))
        letters.append([a for _, a in sorted(hits)])
    return letters


def reference_full(path, scene):
    stack = []
    for seg in reference_letters(path, scene):
        for a in seg:
            if stack and stack[-1] == -a:
                stack.pop()
            else:
                stack.append(a)
    return tuple(stack)


def reference_partial(path, scene):
    stack, out = [], [()]
    for seg in reference_letters(path, scene):
        for a in seg:
            if stack and stack[-1] == -a:
                stack.pop()
            else:
                stack.append(a)
        out.append(tuple(stack))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000)
    parser.add_argument("--ref-n", type=int, default=1_000)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    scene = atc_like_scene()
    trajs = random_boundary_trajectories(scene, args.n, args.steps, args.seed)
    warnings.simplefilter("ignore")  # random paths may cut through pillars

    def best_of(fn, repeats=3):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
        return min(times), out

    full_s, full = best_of(lambda: signatures(trajs, scene))
    partial_s, partial = best_of(lambda: partial_signatures(trajs, scene))
    m = min(args.ref_n, args.n)
    t0 = time.perf_counter()
    ref_full = [reference_full(p, scene) for p in trajs[:m]]
    ref_full_s = (time.perf_counter() - t0) * args.n / m
    t0 = time.perf_counter()
    ref_partial = [reference_partial(p, scene) for p in trajs[:m]]
    ref_partial_s = (time.perf_counter() - t0) * args.n / m
    agree = full[:m] == ref_full and partial[:m] == ref_partial
    assert all(p[-1] == f for p, f in zip(partial, full, strict=True))
    print(json.dumps({
        "n": args.n,
        "steps": args.steps,
        "full_s": round(full_s, 4),
        "partial_s": round(partial_s, 4),
        "ref_full_s": round(ref_full_s, 3),
        "ref_partial_s": round(ref_partial_s, 3),
        "speedup_full": round(ref_full_s / full_s, 1),
        "speedup_partial": round(ref_partial_s / partial_s, 1),
        "reference_on": m,
        "reference_extrapolated": m < args.n,
        "agree": agree,
        "distinct_words": len(set(full)),
    }))
    if not agree:
        raise SystemExit("topotorch and the reference disagree")


if __name__ == "__main__":
    main()
