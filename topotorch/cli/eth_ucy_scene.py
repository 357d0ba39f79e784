"""Turn an ETH/UCY obstacle file (``l`` segments, ``c`` circles, bounds after ``-``) into
a scene YAML, with comments saying what each line became.

    python -m topotorch.cli.eth_ucy_scene <obstacles>/biwi_hotel.txt --out hotel.yaml \
        --name hotel --ray -1 0 --source "..." --comment "why the ray points there"

The conversion is :func:`topotorch.data.eth_ucy_obstacles.scene_from_obstacles`; the
YAML's first line names the command that made it (the input folder as ``<obstacles>``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from topotorch._atomic import atomic_write, same_file
from topotorch.cli._guard import guarded, number
from topotorch.data.eth_ucy_obstacles import scene_from_obstacles, scene_text
from topotorch.errors import ConfigError


def main(argv: Sequence[str] | None = None) -> int:
    """Convert an ETH/UCY obstacle file into a scene YAML."""
    p = argparse.ArgumentParser(prog="python -m topotorch.cli.eth_ucy_scene",
                                description=main.__doc__)
    p.add_argument("obstacles", help="the obstacle file (l / c lines, '-', bound lines)")
    p.add_argument("--out", required=True, help="scene YAML to write")
    p.add_argument("--name", default="", help="the scene's name")
    p.add_argument("--ray", type=number(float, -np.inf, True), nargs=2, default=(0.0, 1.0),
                   help="every obstacle's ray direction")
    p.add_argument("--circle-vertices", type=number(int, 3, True), default=16,
                   help="vertices of the polygon circumscribed about each circle")
    p.add_argument("--source", default="", help="where the obstacle file comes from (a comment)")
    p.add_argument("--comment", action="append", default=[],
                   help="a comment line for the YAML's header (repeatable)")
    args = p.parse_args(argv)
    if not any(args.ray):
        p.error("argument --ray: give a direction, not 0 0")
    return guarded(_run, args, argv)


def _run(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    if same_file(args.out, args.obstacles):
        raise ConfigError(f"--out {args.out} is the obstacle file: give the scene another file")
    converted = scene_from_obstacles(args.obstacles, args.ray, args.name,
                                     args.circle_vertices)
    given = list(argv if argv is not None else sys.argv[1:])
    shown = [f"<obstacles>/{Path(a).name}" if a == args.obstacles else a for a in given]
    header = ["made by: python -m topotorch.cli.eth_ucy_scene " + shlex.join(shown)]
    if args.source:
        header.append(f"source: {args.source}")
    header += args.comment
    with atomic_write(args.out, "w") as fh:  # complete, or the old file kept
        fh.write(scene_text(converted, header))
    scene = converted.scene
    print(f"wrote {args.out}: {scene.n_obstacles} obstacles, {len(converted.walls)} walls "
          f"left out, region of {len(scene.boundary)} vertices")
    for note in converted.notes:
        print(f"  {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
