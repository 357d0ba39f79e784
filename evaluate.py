"""Re-evaluate a saved run or model file, optionally on another dataset.

    python evaluate.py run_dir=<a run folder>
    python evaluate.py model_path=<file> dataset=toy dataset.seed=7
"""

import hydra
from omegaconf import DictConfig

from topotorch.pipeline import evaluate, register
from topotorch.pipeline.cli import guarded

register()


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
def main(cfg: DictConfig) -> float:
    return guarded(evaluate, cfg)


if __name__ == "__main__":
    main()
