"""Grand Central: the bulk reader against a plain np.loadtxt loop, and the whole builder.

Usage: python benchmarks/bench_gc_load.py [GC_ROOT]  (default $TOPOTORCH_GC_ROOT or
../shared/data/gc next to the repository). Prints one JSON line.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from topotorch.data.gc import (
    FPS,
    apply_homography,
    load_homography,
    make_gc_dataset,
    read_gc_annotations,
)


def reference_read(root: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    H = load_homography(root)
    out = []
    for name in sorted(os.listdir(root / "Annotation")):
        rows = np.loadtxt(root / "Annotation" / name).reshape(-1, 3)
        out.append((rows[:, 2] / FPS, apply_homography(H, rows[:, [1, 0]])))
    return out


def main() -> None:
    default = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gc"
    root = Path(sys.argv[1] if len(sys.argv) > 1 else os.environ.get("TOPOTORCH_GC_ROOT",
                                                                      default))
    t0 = time.perf_counter()
    tracks = read_gc_annotations(root)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = reference_read(root)
    t_ref = time.perf_counter() - t0
    agree = len(ref) == len(tracks) and all(
        np.array_equal(t.times, rt) and np.allclose(t.points, rp, rtol=0, atol=1e-12)
        for t, (rt, rp) in zip(tracks, ref, strict=True)
    )
    t0 = time.perf_counter()
    splits = make_gc_dataset(root)
    t_build = time.perf_counter() - t0
    print(json.dumps({
        "bench": "gc_load", "n_files": len(tracks), "read_s": round(t_read, 3),
        "loadtxt_reference_s": round(t_ref, 3), "speedup": round(t_ref / t_read, 2),
        "agree": bool(agree), "make_gc_dataset_s": round(t_build, 3),
        "n_train": len(splits.train), "n_val": len(splits.val), "n_test": len(splits.test),
    }))


if __name__ == "__main__":
    main()
