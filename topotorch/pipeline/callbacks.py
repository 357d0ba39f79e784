"""Hydra callback: summarise a multirun into results.csv, results.md and a figure."""

from __future__ import annotations

import logging
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from topotorch.errors import DataError
from topotorch.pipeline.sweep import aggregate

log = logging.getLogger("topotorch")


class SweepSummary(Callback):
    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = config.hydra.sweep.dir
        try:
            table = aggregate(sweep_dir)
        except DataError as err:
            log.warning("no sweep summary: %s", err)
            return
        log.info("sweep summary (%d runs) written to %s/results.md", len(table), sweep_dir)
