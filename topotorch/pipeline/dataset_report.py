"""report_dataset(cfg): what a dataset config yields, before any training."""

from __future__ import annotations

import logging

from omegaconf import DictConfig

from topotorch import plots
from topotorch.data.report import describe_dataset, format_report
from topotorch.pipeline.outputs import write_json, write_text
from topotorch.pipeline.run import build_data, output_folder

__all__ = ["report_dataset"]

log = logging.getLogger("topotorch")


def report_dataset(cfg: DictConfig, output_dir=None) -> dict:
    """Build ``cfg.dataset`` as ``train`` would, print its report and write ``describe.txt``,
    ``describe.json`` and ``describe.png`` (the scene, its rays, the tracks by class).
    ``cfg.t_obs`` sets the observed points of the report's constant-velocity line."""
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
