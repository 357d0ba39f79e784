"""Re-evaluate a saved run or model file, optionally on another dataset.

    topotorch-evaluate run_dir=<a run folder>            # or: python evaluate.py ...
    topotorch-evaluate model_path=<file> dataset=toy dataset.seed=7
"""

import hydra
from omegaconf import DictConfig

from topotorch.cli._guard import guard_hydra_writes, guarded
from topotorch.pipeline import evaluate, register
from topotorch.resources import config_dir

register()
guard_hydra_writes()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="evaluate")
def main(cfg: DictConfig) -> float:
    return guarded(evaluate, cfg)


if __name__ == "__main__":
    main()
