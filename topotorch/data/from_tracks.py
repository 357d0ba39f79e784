"""Datasets from raw tracks: filtered, resampled, labelled and split.

:func:`build_dataset` filters raw tracks (:mod:`topotorch.data.filters`), resamples
them (:mod:`topotorch.data.resampling`), labels them with the reduced h-signatures of
the resampled paths, optionally drops the empty word (:func:`drop_empty`, a step over
a :class:`~topotorch.data.trajectories.TrajectorySet`) and splits them by a
:class:`~topotorch.data.splits.SplitSpec`; :func:`load_scene` reads the scene the
dataset factories take.
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np

from topotorch.data._steps import class_table, record, relax_hint
from topotorch.data.filters import TrackStep, apply_filters
from topotorch.data.resampling import resample_tracks
from topotorch.data.splits import SplitSpec, as_split
from topotorch.data.trajectories import DatasetSplits, Track, TrajectorySet
from topotorch.errors import DataError, SceneError
from topotorch.resources import packaged_scenes, scene_path
from topotorch.topology.scene import Scene
from topotorch.topology.signature import signatures

__all__ = ["build_dataset", "drop_empty", "load_scene"]

log = logging.getLogger(__name__)


def load_scene(scene: Scene | str | os.PathLike) -> Scene:
    """A Scene as given, read from a YAML path, or a packaged scene by name (``gc``)."""
    if isinstance(scene, Scene):
        return scene
    path = scene_path(scene)
    if not path.is_file():
        raise SceneError(f"{path}: no scene file (expected a scene YAML, or a packaged "
                         f"scene: {', '.join(packaged_scenes())})")
    return Scene.from_yaml(path)


def drop_empty(data: TrajectorySet, info: dict | None = None) -> TrajectorySet:
    """Remove trajectories with the empty signature () (the authors do)."""
    keep = [i for i, w in enumerate(data.words) if len(w) > 0]
    rec = record("drop_empty", len(data) - len(keep), len(data), "empty signature ()")
    if info is not None:
        info.setdefault("steps", []).append(rec)
    return data.subset(keep)


_drop_empty_step = drop_empty  # build_dataset's flag of the same name shadows it


def build_dataset(
    tracks: Sequence[Track],
    scene: Scene,
    steps: Sequence[TrackStep],
    *,
    n_steps: int = 100,
    time_base: str = "normalized",
    dt: float = 0.8,
    drop_empty: bool = False,
    split: SplitSpec | str | Mapping = SplitSpec(),
    seed: int = 0,
) -> DatasetSplits:
    """Filter raw tracks, resample them to ``n_steps`` points, label them with their
    reduced h-signatures (of the resampled path, the one models see), optionally drop
    the empty word, and split them by ``split`` seeded by ``seed``
    (:meth:`topotorch.data.splits.SplitSpec.apply`: train and test by its method, then
    the validation set carved out of the training part, so the test split does not
    depend on it). ``split`` may also be a method's name or a mapping of SplitSpec
    fields (:func:`~topotorch.data.splits.as_split`).

    ``info`` holds ``steps`` (each step's removed/kept counts), ``n_read``, ``classes``
    (after filtering), ``train_classes``, ``val_classes``, ``test_classes``, ``n_val``,
    ``n_collisions`` (resampled trajectories with a point inside an obstacle). With
    ``time_base="fixed_rate"`` each set's ``valid`` mask marks the observed steps.
    """
    spec = as_split(split, SplitSpec())
    info: dict = {
        "n_read": len(tracks),
        "n_steps": n_steps,
        "time_base": time_base,
        "split": spec.method,
        "seed": seed,
        "val_fraction": spec.val_fraction,
    }
    kept = apply_filters(tracks, steps, info)
    if not kept:
        worst = max(info["steps"], key=lambda r: r["removed"]) if info["steps"] else None
        raise DataError(
            f"no track passed the filters ({len(tracks)} read); counts: "
            + ", ".join(f"{r['step']} -{r['removed']}" for r in info["steps"])
            + (f"; {worst['step']} removed the most ({worst['reason']})"
               f"{relax_hint(worst['step'])}" if worst and worst["removed"] else "")
        )
    X, valid = resample_tracks(kept, n_steps, time_base, dt)
    words = signatures(X, scene, on_collision="ignore")
    collide = scene.in_obstacle(X).any(axis=1) if scene.n_obstacles else np.zeros(len(X), bool)
    info["n_collisions"] = int(collide.sum())
    if collide.any():
        log.info(
            "%d of %d resampled trajectories have a point inside an obstacle (kept; "
            "AvoidObstacles drops them)", int(collide.sum()), len(X)
        )
    ids = [t.id for t in kept]
    if len(set(ids)) != len(ids):
        dup = next(i for i, c in Counter(ids).items() if c > 1)
        sources = [t.source for t in kept if t.id == dup]
        raise DataError(
            f"track id {dup!r} occurs more than once (from {', '.join(sources)}); "
            "ids must be unique"
        )
    durations = np.array([t.times[-1] - t.times[0] for t in kept])
    data = TrajectorySet(
        X, words, scene, ids=ids, durations=durations,
        valid=valid if time_base == "fixed_rate" else None,
    )
    info["classes"] = class_table(data.words)
    if drop_empty:
        data = _drop_empty_step(data, info)
    return spec.apply(data, seed, info)
