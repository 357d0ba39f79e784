"""CSV / ATC reading: the vectorised parser against the line-by-line one, same file, same run.

    python -m benchmarks.bench_readers [--rows 200000] [--repeats 3]

Writes ``--rows`` rows in the raw ATC layout (time s, person id, x mm, y mm, z mm,
velocity, angle of motion, facing angle; comma separated, no header) for people of 500
rows each, then reads it with :func:`topotorch.data.atc.read_atc_csv` (the fast path) and
with ``read_csv_tracks(..., fast=False)`` (the line-numbered reference). Both must give
the same tracks (ids, times and points, exactly). Prints one JSON line with the best of
``--repeats`` wall times; the target is 0.2 s for 200,000 rows on the 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from topotorch.data.atc import read_atc_csv
from topotorch.data.csv import read_csv_tracks


def write_atc_rows(path: Path, n_rows: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    i = np.arange(n_rows)
    person = 10_000 + i // 500
    t = 1351065600.0 + 0.1 * (i % 500) + 60.0 * (i // 500)
    x = -30000 + 40.0 * (i % 500) + rng.normal(0, 5, n_rows)
    y = -9000 + 25.0 * (i % 500) + rng.normal(0, 5, n_rows)
    lines = [f"{a:.3f},{p},{b:.0f},{c:.0f},1700,1200,0.5,0.4"
             for a, p, b, c in zip(t, person, x, y, strict=True)]
    path.write_text("\n".join(lines) + "\n")


def _best(fn, repeats: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "atc.csv"
        write_atc_rows(path, args.rows)
        fast_s, fast = _best(lambda: read_atc_csv(path), args.repeats)
        slow_s, slow = _best(lambda: read_csv_tracks(
            path, time=0, agent=1, x=2, y=3, delimiter=",", header=False, scale=1e-3,
            fast=False), args.repeats)
    same = len(fast) == len(slow) and all(
        a.id == b.id and np.array_equal(a.times, b.times) and np.array_equal(a.points, b.points)
        for a, b in zip(fast, slow, strict=True))
    print(json.dumps({"benchmark": "read_atc_csv", "rows": args.rows, "tracks": len(fast),
                      "fast_s": round(fast_s, 3), "line_by_line_s": round(slow_s, 3),
                      "speedup": round(slow_s / fast_s, 1), "same_tracks": same,
                      "target_met": bool(same and fast_s <= 0.2 * args.rows / 200_000)}))


if __name__ == "__main__":
    main()
