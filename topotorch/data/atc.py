"""The ATC shopping-centre recordings (raw CSV) and the paper's ATC preprocessing.

Columns, no header: time (s), person id, x (mm), y (mm), z (mm), velocity (mm/s), angle of
motion (rad), facing angle (rad). Only time, id, x and y are used; positions become metres.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from topotorch.data.csv import make_csv_dataset, read_csv_tracks
from topotorch.data.splits import PAPER_SPLIT, SplitSpec, as_split
from topotorch.data.trajectories import DatasetSplits, Track
from topotorch.resources import config_dir
from topotorch.topology.scene import Scene

__all__ = ["ATC_COLUMNS", "default_atc_scene_path", "make_atc_dataset", "read_atc_csv"]

ATC_COLUMNS = ("time", "person_id", "x_mm", "y_mm", "z_mm", "velocity", "motion_angle",
               "facing_angle")


def default_atc_scene_path() -> Path:
    """The packaged ``atc`` scene (``conf/scenes/atc.yaml``)."""
    return config_dir() / "scenes" / "atc.yaml"


def read_atc_csv(path: str | os.PathLike, id_prefix: str = "") -> list[Track]:
    """Per-person tracks in metres from one raw ATC CSV file."""
    return read_csv_tracks(
        path, time=0, agent=1, x=2, y=3, delimiter=",", header=False, scale=1e-3,
        id_prefix=id_prefix,
    )


def make_atc_dataset(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    scene: Scene | str | os.PathLike | None = None,
    *,
    n_steps: int = 100,
    time_base: str = "normalized",
    boundary_eps: float | None = 2.0,
    min_displacement: float | None = 10.0,
    min_path_length: float | None = 10.0,
    monotone: bool | float = True,
    drop_empty: bool = False,
    split: SplitSpec | str | Mapping = PAPER_SPLIT,
    seed: int = 0,
    **kwargs,
) -> DatasetSplits:
    """The paper's ATC data: days of raw CSV (the paper used 2012-10-24 and 2012-10-28)
    cropped to its region, start and end within 2 m of the boundary, displacement and
    path length over 10 m, no step against the start-to-end direction; split by
    ``split`` (:data:`~topotorch.data.splits.PAPER_SPLIT`, random 5,538 / 1,000, then
    the validation set out of the training part; ``split="per_class"`` with
    ``drop_empty=True`` is the authors' code). Other keyword arguments go to
    :func:`topotorch.data.csv.make_csv_dataset`."""
    return make_csv_dataset(
        paths, scene if scene is not None else default_atc_scene_path(),
        time=0, agent=1, x=2, y=3, delimiter=",", header=False, scale=1e-3,
        n_steps=n_steps, time_base=time_base, boundary_eps=boundary_eps,
        min_displacement=min_displacement, min_path_length=min_path_length,
        monotone=monotone, drop_empty=drop_empty, split=as_split(split, PAPER_SPLIT),
        seed=seed, **kwargs,
    )
