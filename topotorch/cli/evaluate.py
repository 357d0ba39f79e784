"""Re-evaluate a saved run or model file, optionally on another dataset.

    topotorch-evaluate run_dir=<a run folder>            # or: python evaluate.py ...
    topotorch-evaluate model_path=<file> dataset=toy dataset.seed=7
"""

import sys

import hydra
from omegaconf import DictConfig

from topotorch.cli._guard import (
    FAILED_JOBS,
    exit_if_jobs_failed,
    guard_hydra_writes,
    guarded,
    quote_path_values,
)
from topotorch.pipeline import evaluate, register
from topotorch.pipeline.checks import check_split_overrides
from topotorch.resources import config_dir

register()
guard_hydra_writes()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="evaluate")
def run(cfg: DictConfig) -> float:
    return guarded(evaluate, cfg)


def main() -> None:
    guarded(check_split_overrides, sys.argv[1:])  # an old flat split key: its new name
    sys.argv[1:] = quote_path_values(sys.argv[1:])  # Hydra's sweep folders hold '='
    FAILED_JOBS.clear()  # this command's jobs only
    run()
    exit_if_jobs_failed()


if __name__ == "__main__":
    main()
