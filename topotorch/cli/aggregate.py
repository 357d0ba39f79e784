"""Summarise a sweep folder: results.md / .csv / .png, runs.csv, and the learning curve.

    python -m topotorch.cli.aggregate <sweep folder> [--at 50%] [--no-figure]

The tables are :func:`topotorch.pipeline.aggregate.aggregate`'s; ``--help`` lists the options.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from topotorch.cli._guard import guarded
from topotorch.pipeline.aggregate import aggregate


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m topotorch.cli.aggregate",
                                     description="Summarise a topotorch sweep folder.")
    parser.add_argument("sweep_dir", help="the multirun folder (one subfolder per run)")
    parser.add_argument("--at", default=None,
                        help="horizon label of the table, e.g. 50%% or t=8 (default: the "
                             "label nearest 50%% of T)")
    parser.add_argument("--no-figure", action="store_true", help="skip results.png")
    args = parser.parse_args(argv)
    rows = guarded(aggregate, args.sweep_dir, at=args.at, figure=not args.no_figure)
    print((Path(args.sweep_dir) / "results.md").read_text())
    print(f"{len(rows)} runs")


if __name__ == "__main__":
    main()
