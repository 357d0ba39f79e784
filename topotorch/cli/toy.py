"""Draw the toy scene and a seeded toy dataset (coloured by class) to a PNG.

    python -m topotorch.cli.toy [--n 300] [--seed 0] [--out toy.png]
"""

from __future__ import annotations

import argparse

from topotorch.cli._guard import guarded, number
from topotorch.data.toy import make_toy_trajectories


def main(argv=None) -> None:
    """Draw the toy scene and its trajectories, coloured by class."""
    guarded(_run, _parser().parse_args(argv))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m topotorch.cli.toy", description=main.__doc__)
    parser.add_argument("--n", type=number(int, 1, True), default=300, help="trajectories to draw")
    parser.add_argument("--seed", type=int, default=0, help="the toy data's seed")
    parser.add_argument("--out", default="toy.png",
                        help="the figure to write (its extension gives the format)")
    return parser


def _run(args: argparse.Namespace) -> None:
    from topotorch.plots import figure_format, plot_dataset

    figure_format(args.out, f"--out {args.out}")  # before any work
    data = make_toy_trajectories(args.n, seed=args.seed)
    plot_dataset(data, path=args.out, title=f"toy dataset: {args.n} trajectories")
    counts = data.class_counts()
    print(f"wrote {args.out}; classes: " + ", ".join(f"{w}: {c}" for w, c in counts.items()))


if __name__ == "__main__":
    main()
