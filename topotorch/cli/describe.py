"""Describe a dataset before training it, with the same config as ``train.py``.

    python -m topotorch.cli.describe dataset=csv dataset.path=tracks.csv dataset.scene=scene.yaml

Prints the filter funnel, the classes with their train / validation / test split, track
lengths and durations, each ray's crossings and the warnings, and writes them with a
figure of the scene and the tracks (coloured by class) to the run folder.
"""

import hydra
from omegaconf import DictConfig

from topotorch.cli._guard import guard_hydra_writes, guarded
from topotorch.pipeline import register
from topotorch.pipeline.dataset_report import report_dataset
from topotorch.resources import config_dir

register()
guard_hydra_writes()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="describe")
def main(cfg: DictConfig) -> None:
    guarded(report_dataset, cfg)


if __name__ == "__main__":
    main()
