"""Discover a scene (region and obstacles) from trajectories and write it as YAML.

    python -m topotorch.cli.discover gc --root DIR --out scene.yaml --plot scene.png
    python -m topotorch.cli.discover tracks.csv --out scene.yaml [--format atc]
    python -m topotorch.cli.discover toy --out toy.yaml

The algorithm is :func:`topotorch.topology.discover.discover_scene`; ``--help`` lists
every option.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

import numpy as np
import yaml

from topotorch._atomic import atomic_write, same_file, same_output
from topotorch.cli._guard import guarded, number
from topotorch.errors import ConfigError
from topotorch.topology import geometry as geo
from topotorch.topology.discover import discover_scene, occupancy_grid
from topotorch.topology.scene import Scene

# bounds on the work the grids take, checked before any is allocated: a grid array of
# MAX_CELLS cells is 80 MB (several are made), a segment sample some 70 bytes, and a
# structuring element of radius MAX_RADIUS cells makes each erosion 31,000 times a grid
MAX_CELLS = 10**7
MAX_SAMPLES = 2 * 10**7
MAX_RADIUS = 100

def _load_trajectories(args) -> list[np.ndarray]:
    if args.dataset == "gc":
        if not args.root:
            raise ConfigError("discover gc: --root (the Grand Central dataset folder) is required")
        from topotorch.data.gc import read_gc_annotations

        return [t.points for t in read_gc_annotations(args.root)]
    if args.dataset == "toy":
        from topotorch.data.toy import make_toy_trajectories

        return list(make_toy_trajectories(args.n_toy, seed=args.seed).trajectories)
    if args.format == "atc":
        from topotorch.data.atc import read_atc_csv

        return [t.points for t in read_atc_csv(args.dataset)]
    from topotorch.data.csv import read_csv_tracks

    return [t.points for t in read_csv_tracks(args.dataset)]


def main(argv: Sequence[str] | None = None) -> int:
    """Discover a scene from a dataset and write it as YAML (and a figure)."""
    p = argparse.ArgumentParser(prog="python -m topotorch.cli.discover",
                                description=main.__doc__)
    p.add_argument("dataset", help="'gc', 'toy', or a CSV file path")
    p.add_argument("--root", help="dataset folder (for gc)")
    p.add_argument("--format", choices=["csv", "atc"], default="csv",
                   help="format of a CSV path")
    p.add_argument("--out", required=True, help="scene YAML to write")
    p.add_argument("--plot", help="PNG figure of the occupancy and the scene")
    positive, at_least_0, count = number(float), number(float, 0, True), number(int, 1, True)
    p.add_argument("--cell", type=positive, default=0.25, help="obstacle grid cell (m)")
    p.add_argument("--region-cell", type=positive, default=None,
                   help="region grid cell (m), default twice --cell")
    p.add_argument("--min-area", type=positive, default=1.0, help="smallest obstacle (m^2)")
    p.add_argument("--min-count", type=count, default=1,
                   help="trajectories through a cell for it to count as walked")
    p.add_argument("--region-min-count", type=count, default=None,
                   help="trajectories through a cell for it to count as inside the region "
                        "(default: --min-count)")
    p.add_argument("--clearance", type=at_least_0, default=0.3,
                   help="distance people keep from an obstacle (m)")
    p.add_argument("--closing", type=at_least_0, default=1.0, help="region gaps to close (m)")
    p.add_argument("--shape", choices=["hull", "outline"], default="hull",
                   help="each obstacle: the convex hull of its hole, or its simplified outline")
    p.add_argument("--ray", type=number(float, -np.inf, True), nargs=2, default=(0.0, 1.0),
                   help="preferred ray direction")
    p.add_argument("--name", default=None, help="the scene's name (default: the dataset argument)")
    p.add_argument("--n-toy", type=count, default=1000, help="toy trajectories to draw (for toy)")
    p.add_argument("--seed", type=int, default=0, help="the toy data's seed (for toy)")
    args = p.parse_args(argv)
    if not any(args.ray):
        p.error(f"argument --ray: {args.ray[0]:g} {args.ray[1]:g} is no direction: give two "
                "numbers, not both 0")
    return guarded(_run, args, argv)


def _check_work(trajs: list[np.ndarray], args: argparse.Namespace) -> None:
    """A ConfigError naming the option, before any grid is made, when a grid, its segment
    samples or a structuring element would pass its bound (a MemoryError, or hours)."""
    points = np.concatenate([t for t in trajs if len(t)])
    extent = points.max(axis=0) - points.min(axis=0)
    length = sum(float(np.hypot(*np.diff(t, axis=0).T).sum()) for t in trajs if len(t) > 1)
    region_cell = args.region_cell or 2 * args.cell
    # the default region cell, twice --cell, makes a coarser grid than --cell's
    grids = [("--cell", args.cell)] + [("--region-cell", region_cell)] * bool(args.region_cell)
    for flag, cell in grids:
        cells = float(np.prod(np.ceil(extent / cell) + 5))
        samples = 3 * length / cell + len(points)
        if cells > MAX_CELLS or samples > MAX_SAMPLES:
            raise ConfigError(
                f"{flag} {cell:g}: the tracks span {extent[0]:.4g} x {extent[1]:.4g} m and "
                f"{length:.4g} m of path, a grid of {cells:.3g} cells and {samples:.3g} "
                f"samples; at most {MAX_CELLS:.0e} cells and {MAX_SAMPLES:.0e} samples: "
                f"give a larger {flag}")
    for flag, metres, cell, of in (("--clearance", args.clearance, args.cell, "--cell"),
                                   ("--closing", args.closing, region_cell, "--region-cell")):
        if metres / cell > MAX_RADIUS:
            raise ConfigError(
                f"{flag} {metres:g}: {metres / cell:.0f} cells of {of} {cell:g}; at most "
                f"{MAX_RADIUS} cells ({MAX_RADIUS * cell:g} m)")


def _run(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for key in ("out", "plot"):  # never write over the recording read
        how = args.dataset not in ("gc", "toy") and getattr(args, key) and same_file(
            getattr(args, key), args.dataset)
        if how:
            raise ConfigError(f"--{key} {getattr(args, key)} is the input recording "
                              f"{args.dataset} ({how}): give the {key} another file")
    if args.plot:
        from topotorch import plots

        how = same_output(args.plot, args.out)
        if how:  # the figure would replace the scene
            raise ConfigError(f"--plot {args.plot} is the scene file (--out {args.out}; "
                              f"{how}): give the figure another file")
        plots.figure_format(args.plot, f"--plot {args.plot}")  # before any work
    trajs = _load_trajectories(args)
    _check_work(trajs, args)
    scene = discover_scene(
        trajs, cell=args.cell, min_area=args.min_area, min_count=args.min_count,
        clearance=args.clearance, region_cell=args.region_cell,
        region_min_count=args.region_min_count, closing=args.closing, shape=args.shape,
        preferred_ray=args.ray, name=args.name if args.name is not None else args.dataset,
    )
    # record how the file was made, without the machine's data path
    given = list(argv if argv is not None else sys.argv[1:])
    shown = []
    for a in given:
        if shown and shown[-1] == "--plot":
            shown.pop()  # a figure path says nothing about the scene
            continue
        shown.append("<root>" if a == args.root else a)
    header = "# made by: python -m topotorch.cli.discover " + " ".join(shown) + "\n"
    with atomic_write(args.out, "w") as fh:  # complete, or the old file kept
        fh.write(header + yaml.safe_dump(scene.to_dict(), sort_keys=False))
    print(f"wrote {args.out}: region of {len(scene.boundary)} vertices, "
          f"{abs(geo.signed_area(scene.boundary)):.0f} m^2; {scene.n_obstacles} obstacles")
    for k, o in enumerate(scene.obstacles, 1):
        lo, hi = o.polygon.min(0), o.polygon.max(0)
        print(f"  obstacle {k}: centre {np.round(o.reference_point, 2).tolist()}, "
              f"box {np.round(lo, 2).tolist()}-{np.round(hi, 2).tolist()}, "
              f"area {abs(geo.signed_area(o.polygon)):.1f} m^2")
    print(f"  ray direction {np.round(scene.ray_direction, 4).tolist()}")
    if args.plot:
        _plot(trajs, scene, args.plot, args.cell)
        print(f"wrote {args.plot}")
    return 0


def _plot(trajs, scene: Scene, path: str, cell: float) -> None:
    from topotorch import plots

    plots.plot_occupancy(occupancy_grid(trajs, cell), cell, scene, path)


if __name__ == "__main__":
    sys.exit(main())
