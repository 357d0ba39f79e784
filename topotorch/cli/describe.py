"""Describe a dataset before training it, with the same config as ``train.py``.

    python -m topotorch.cli.describe dataset=csv dataset.path=tracks.csv dataset.scene=scene.yaml

Prints the filter funnel, the classes with their train / validation / test split, track
lengths and durations, each ray's crossings and the warnings, and writes them with a
figure of the scene and the tracks (coloured by class) to the run folder. The report
itself is :func:`topotorch.data.report.describe_dataset`'s.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from topotorch import plots
from topotorch.cli._guard import guard_hydra_writes, guarded
from topotorch.data.report import describe_dataset, format_report
from topotorch.pipeline import register
from topotorch.pipeline.build import build_data
from topotorch.pipeline.checks import check_split_overrides
from topotorch.pipeline.outputs import write_json, write_text
from topotorch.pipeline.run import output_folder
from topotorch.resources import config_dir

register()
guard_hydra_writes()


def describe(cfg: DictConfig, output_dir=None) -> dict:
    """Build ``cfg.dataset`` as ``train`` would, print its report and write ``describe.txt``,
    ``describe.json`` and ``describe.png`` (the scene, its rays, the tracks by class) to
    ``output_dir`` (default: the run folder). ``cfg.t_obs`` sets the observed points of
    the report's constant-velocity line."""
    out = output_folder(output_dir)
    data = build_data(cfg.dataset)
    report = describe_dataset(data, t_obs=cfg.get("t_obs"))
    text = format_report(report)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "describe.txt", text + "\n")
    write_json(out / "describe.json", report)
    plots.plot_dataset(data.pooled(), out / "describe.png",
                       title=f"{report['n_tracks']} tracks, {report['n_classes']} classes",
                       max_per_class=int(cfg.max_per_class))
    print(text)
    print(f"written: {out / 'describe.txt'}, {out / 'describe.json'}, {out / 'describe.png'}")
    return report


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="describe")
def run(cfg: DictConfig) -> None:
    guarded(describe, cfg)


def main() -> None:
    guarded(check_split_overrides, sys.argv[1:])  # an old flat split key: its new name
    run()


if __name__ == "__main__":
    main()
