"""Grand Central screen, chosen on validation and scored on test once.

    python -m experiments.gc_validation_screen [--out outputs/gc_screen] [--seeds 0 1 2]
        [--screen-seed 0] [--settings paper shrunk_prop18_down ...]

Step 1 (the screen) runs every setting on ``--screen-seed`` and ranks them by the
sweepers' objective, ``optimized_metric`` (validation median ADE of ours at half way);
the test split plays no part in the ranking. Step 2 runs the validation winner and the
paper's recipe on every seed of ``--seeds``. Each run is an ordinary run folder
(``train.py``'s outputs; a finished one is not rerun). Prints Markdown tables: the
screen with its validation numbers and, beside them, the test numbers of the same
runs (reported, not used), then the seed check with the paired 95% CIs on test.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hydra import compose, initialize_config_dir

from experiments.tables import seed_table, share_table
from topotorch.evaluation.stats import format_number, format_percent
from topotorch.pipeline import register, train
from topotorch.resources import config_dir

ROOT = Path(__file__).resolve().parents[1]
QUIET = ["evaluation.progress=false", "save_model=false"]
_BEST = ["experiment=gc_best", "lowlevel.allocation=proportional",
         "lowlevel.total_components=18", "lowlevel.covariance=shrunk", "obs_noise=0.01"]
SETTINGS = {
    "paper": ["experiment=gc_paper"],
    "proportional9": ["experiment=gc_paper", "lowlevel.allocation=proportional",
                      "lowlevel.total_components=9"],
    "shrunk3": ["experiment=gc_paper", "lowlevel.covariance=shrunk"],
    # gc_best's settings with the ray, budget, structure or noise changed; spelled out,
    # so the screen does not depend on what gc_best became
    "shrunk_prop18_up": [*_BEST, "dataset.scene=gc"],
    "shrunk_prop18_west": [*_BEST, "dataset.scene=gc_left"],
    "shrunk_prop18_down": [*_BEST, "dataset.scene=gc_down"],
    "shrunk_prop27_down": [*_BEST, "dataset.scene=gc_down",
                           "lowlevel.total_components=27"],
    "full_prop18_down": [*_BEST, "dataset.scene=gc_down",
                         "lowlevel.covariance=full"],
    "shrunk_prop18_down_noise0.1": [*_BEST, "dataset.scene=gc_down",
                                    "obs_noise=0.1"],
}
LABELS = ("25%", "50%", "75%")


def _run(name: str, overrides: list[str], seed: int, out: Path) -> dict:
    run_dir = out / name / f"seed{seed}"
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3",
                               job_name="gc_screen"):
        cfg = compose("train", overrides=[*overrides, f"seed={seed}", f"name={name}", *QUIET])
    train(cfg, output_dir=run_dir)
    return json.loads((run_dir / "metrics.json").read_text())


def _imp(section: dict, metric: str, label: str, baseline: str = "naive") -> str:
    c = section["paired"][baseline][metric][label]
    tie = " tie" if c["tie"] else ""
    lo, hi = c["ci"]
    return f"{format_percent(c['improvement'])} [{100 * lo:+.0f}, {100 * hi:+.0f}]{tie}"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="outputs/gc_screen")
    parser.add_argument("--screen-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    parser.add_argument("--settings", nargs="*", default=list(SETTINGS))
    args = parser.parse_args(argv)
    out = Path(args.out)
    screen = {name: _run(name, SETTINGS[name], args.screen_seed, out) for name in args.settings}
    objective = {n: m["validation"]["methods"]["ours"]["ade"]["50%"] for n, m in screen.items()}
    ranked = sorted(screen, key=objective.get)
    print(f"## Screen (seed {args.screen_seed}), ranked by validation median ADE at 50%\n")
    print("| setting | val ADE 50% ours / naive | val ADE improvement 25 / 50 / 75% | "
          "test ADE 50% ours / naive | test ADE improvement 25 / 50 / 75% |")
    print("|---|---|---|---|---|")
    for n in ranked:
        v, t = screen[n]["validation"], screen[n]
        print(f"| {n} | {format_number(v['methods']['ours']['ade']['50%'])} / "
              f"{format_number(v['methods']['naive']['ade']['50%'])} | "
              + " / ".join(_imp(v, "ade", lb) for lb in LABELS) + " | "
              f"{format_number(t['methods']['ours']['ade']['50%'])} / "
              f"{format_number(t['methods']['naive']['ade']['50%'])} | "
              + " / ".join(_imp(t, "ade", lb) for lb in LABELS) + " |")
    winner = ranked[0]
    print(f"\nvalidation winner: {winner}\n")
    for name in dict.fromkeys([winner, "paper"]):
        runs = [_run(name, SETTINGS[name], s, out) for s in args.seeds]
        print(f"## {name}, seeds {args.seeds} (test split)\n")
        print(seed_table(runs, ("ade", "fde", "amd", "nll", "min_ade_n")))
        print()
        print(share_table(runs))
        print()


if __name__ == "__main__":
    main()
