"""Describe a dataset before training it, with the same config as ``train.py``.

    python -m topotorch.describe dataset=csv dataset.path=tracks.csv dataset.scene=scene.yaml

Prints the filter funnel, the classes with their train / validation / test split, track
lengths and durations, each ray's crossings and the warnings, and writes them with a
figure of the scene and the tracks (coloured by class) to the run folder.
"""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from topotorch.pipeline import register
from topotorch.pipeline.cli import guarded
from topotorch.pipeline.describe import describe

register()

# the repository's conf/ (an absolute path: a module run with -m has no file-relative one)
CONF = str(Path(__file__).resolve().parents[2] / "conf")


@hydra.main(version_base="1.3", config_path=CONF, config_name="describe")
def main(cfg: DictConfig) -> None:
    guarded(describe, cfg)


if __name__ == "__main__":
    main()
