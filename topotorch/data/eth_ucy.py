"""ETH / UCY pedestrians in the BIWI ``obsmat.txt`` layout (also OpenTraj's copies of it).

Each row is ``frame, id, x, z, y, vx, vz, vy`` (whitespace separated, metres; the
positions are columns 2 and 4, from 0), one row per pedestrian and annotated frame, at
2.5 annotations a second (every 0.4 s). Frame numbers count video frames, so an
annotation step is several of them (10 on ETH, 6 on Hotel): ``frame_step="auto"`` takes
the most common step between a pedestrian's consecutive rows, and times are
``frame / frame_step / fps`` seconds. The scene (region, obstacles, rays) is a YAML as for
``dataset=csv``.

The field's protocol, 8 observed steps (3.2 s) and 12 predicted (4.8 s), is
``experiment=eth_ucy_8_12``: a fixed-rate time base of dt = 0.4 s, T = 20 steps (each
track's first 8 s; shorter tracks are scored on the steps they have), scored under the
future protocol at t_obs = 8.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from topotorch.data.building import load_scene
from topotorch.data.csv import dataset_from_tracks, read_csv_tracks
from topotorch.data.splits import check_validation_settings
from topotorch.data.trajectories import DatasetSplits, Track
from topotorch.errors import ConfigError, DataError
from topotorch.topology.scene import Scene

__all__ = ["make_eth_ucy_dataset", "read_obsmat"]

log = logging.getLogger(__name__)


def read_obsmat(path: str | os.PathLike, fps: float = 2.5, frame_step: float | str = "auto",
                id_prefix: str = "") -> list[Track]:
    """Per-pedestrian tracks (times in seconds, points in metres) of one ``obsmat.txt``."""
    if not float(fps) > 0:
        raise ConfigError(f"dataset.fps (annotations a second) must be > 0, got {fps}")
    tracks = read_csv_tracks(path, time=0, agent=1, x=2, y=4, delimiter=None, header=False)
    if frame_step == "auto":
        steps = np.concatenate([np.diff(t.times) for t in tracks if len(t) > 1] or [[1.0]])
        values, counts = np.unique(np.round(steps, 6), return_counts=True)
        step = float(values[np.argmax(counts)])
        log.info("%s: one annotation every %g frames (the most common step)", path, step)
    else:
        step = float(frame_step)
    if not step > 0:
        raise DataError(f"{path}: frame step {step} must be > 0 (pass dataset.frame_step)")
    out = []
    for t in tracks:
        # the layout writes ids as floats ("1.0000000e+00"): one number, one pedestrian
        raw = t.id
        try:
            value = float(raw)
            label = str(int(value)) if value.is_integer() else raw
        except ValueError:
            label = raw
        out.append(Track(f"{id_prefix}{label}", t.times / step / float(fps), t.points,
                         source=t.source))
    return out


def make_eth_ucy_dataset(
    path: str | os.PathLike | Sequence[str | os.PathLike],
    scene: Scene | str | os.PathLike,
    *,
    fps: float = 2.5,
    frame_step: float | str = "auto",
    filters: str = "none",
    n_steps: int = 20,
    time_base: str = "fixed_rate",
    dt: float = 0.4,
    split: str = "random",
    n_train: int | None = None,
    n_test: int | None = None,
    test_fraction: float = 0.2,
    val_fraction: float = 0.1,
    n_val: int | None = None,
    seed: int = 0,
    test_seed: int | None = None,
    drop_empty: bool = False,
) -> DatasetSplits:
    """One or more ``obsmat.txt`` files (ids prefixed by their folder when several) and a
    scene, through the ``filters`` preset (default ``"none"``: the field keeps every
    pedestrian with two annotations or more), resampled every ``dt`` s to
    ``n_steps`` steps, labelled and split as :func:`topotorch.data.csv.make_csv_dataset`."""
    check_validation_settings(val_fraction, n_val)
    paths = [path] if isinstance(path, (str, os.PathLike)) else list(path)
    scene_obj = load_scene(scene)
    tracks: list[Track] = []
    for p in paths:
        prefix = f"{Path(p).parent.name}/" if len(paths) > 1 else ""
        tracks += read_obsmat(p, fps, frame_step, id_prefix=prefix)
    return dataset_from_tracks(
        tracks, scene_obj, [str(p) for p in paths], filters=filters, n_steps=n_steps,
        time_base=time_base, dt=dt, drop_empty=drop_empty, split=split, n_train=n_train,
        n_test=n_test, test_fraction=test_fraction, val_fraction=val_fraction, n_val=n_val,
        seed=seed, test_seed=test_seed,
    )
