"""Containers for trajectory data: raw ragged tracks and resampled sets."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from topotorch.errors import DataError, SceneError
from topotorch.topology.scene import Scene
from topotorch.topology.words import Word

SPAN_OVERFLOW = "a time span too large to compute (not finite)"


def span_overflows(first, last) -> np.ndarray:
    """Where the time span ``last - first`` of finite times overflows (from -1e308 s to
    1e308 s), which resampling would turn into NaN points: the CSV reader and the online
    predictor refuse such a track, the message ending in :data:`SPAN_OVERFLOW`."""
    with np.errstate(over="ignore", invalid="ignore"):
        return ~np.isfinite(np.subtract(last, first))


@dataclass
class Track:
    """One agent's raw recording: times (n,) in seconds and positions (n, 2) in metres."""

    id: str
    times: np.ndarray
    points: np.ndarray
    source: str = ""  # file (and line) it came from, for error messages

    def __len__(self) -> int:
        return len(self.points)


@dataclass
class TrajectorySet:
    """N trajectories resampled to T points, with their full h-signatures.

    ``valid`` is an optional (N, T) bool mask of the real (observed) steps: False marks
    steps held at the exit point after a track ended (``time_base="fixed_rate"``); None
    means every step is real (read :attr:`valid_mask` for the array either way). N may
    be 0 (an empty validation set).

    ``groups`` is an optional list of N labels of what the trajectories are not
    independent within: the pedestrian of each ETH/UCY window, whose overlapping
    windows share most of their points. Paired bootstraps resample whole groups where
    it is given (:attr:`group_labels` reads it, each trajectory its own group when
    None).
    """

    trajectories: np.ndarray  # (N, T, 2) float64, metres
    words: list[Word]
    scene: Scene
    ids: list[str] = field(default_factory=list)
    durations: np.ndarray | None = None  # (N,) seconds, where known
    valid: np.ndarray | None = None  # (N, T) bool, None: all steps valid
    groups: list[str] | None = None  # (N,) labels: trajectories of one group are dependent

    def __post_init__(self) -> None:
        self.trajectories = np.asarray(self.trajectories, dtype=np.float64)
        if self.trajectories.ndim != 3 or self.trajectories.shape[-1] != 2:
            raise DataError(
                f"trajectories must have shape (N, T, 2), got {self.trajectories.shape}"
            )
        n = len(self.trajectories)
        self.words = list(self.words)
        if len(self.words) != n:
            raise DataError(f"{len(self.words)} words for {n} trajectories")
        self.ids = list(self.ids)
        if not self.ids:
            self.ids = [str(i) for i in range(n)]
        elif len(self.ids) != n:
            raise DataError(f"{len(self.ids)} ids for {n} trajectories")
        if self.durations is not None:
            self.durations = np.asarray(self.durations, dtype=np.float64)
            if self.durations.shape != (n,):
                raise DataError(
                    f"durations must have shape ({n},) (one per trajectory), "
                    f"got {self.durations.shape}"
                )
        if self.valid is not None:
            valid = np.asarray(self.valid)
            if valid.shape != self.trajectories.shape[:2]:
                raise DataError(
                    f"valid must have shape (N, T) = {self.trajectories.shape[:2]}, "
                    f"got {valid.shape}"
                )
            if valid.dtype != np.bool_:
                raise DataError(f"valid must be a bool mask, got dtype {valid.dtype}")
            self.valid = valid
        if self.groups is not None:
            self.groups = [str(g) for g in self.groups]
            if len(self.groups) != n:
                raise DataError(f"{len(self.groups)} groups for {n} trajectories")

    def __len__(self) -> int:
        return len(self.trajectories)

    @property
    def n_steps(self) -> int:
        return self.trajectories.shape[1]

    @property
    def valid_mask(self) -> np.ndarray:
        """The (N, T) bool mask of real steps (all True where :attr:`valid` is None)."""
        if self.valid is None:
            return np.ones(self.trajectories.shape[:2], dtype=bool)
        return self.valid

    @property
    def group_labels(self) -> list[str]:
        """The group of each trajectory: :attr:`groups`, or its id where there are none."""
        return list(self.ids) if self.groups is None else list(self.groups)

    def subset(self, index: Sequence[int] | np.ndarray) -> TrajectorySet:
        """The trajectories at ``index`` (in that order), with their ids, durations, mask."""
        index = np.asarray(index, dtype=int).reshape(-1)
        return TrajectorySet(
            trajectories=self.trajectories[index],
            words=[self.words[i] for i in index],
            scene=self.scene,
            ids=[self.ids[i] for i in index],
            durations=None if self.durations is None else self.durations[index],
            valid=None if self.valid is None else self.valid[index],
            groups=None if self.groups is None else [self.groups[i] for i in index],
        )

    @classmethod
    def concat(cls, sets: Sequence[TrajectorySet]) -> TrajectorySet:
        """One set of every trajectory of ``sets``, in order. They must share the scene
        (SceneError) and the number of steps (DataError); durations are kept where every
        set has them, the validity mask and the groups where any set has them (a set
        without groups gives each of its trajectories its id as its group)."""
        sets = list(sets)
        if not sets:
            raise DataError("concat needs at least one TrajectorySet, got none")
        first = sets[0]
        for k, s in enumerate(sets[1:], start=1):
            if s.scene is not first.scene and not s.scene.same_as(first.scene):
                raise SceneError(
                    f"concat: set {k} has scene {s.scene.name!r}, set 0 has "
                    f"{first.scene.name!r} (every set must share one scene)"
                )
            if s.n_steps != first.n_steps:
                raise DataError(
                    f"concat: set {k} has {s.n_steps} steps per trajectory, set 0 has "
                    f"{first.n_steps} (every set must have the same T)"
                )
        durations = None
        if all(s.durations is not None for s in sets):
            durations = np.concatenate([s.durations for s in sets])
        valid = None
        if any(s.valid is not None for s in sets):
            valid = np.concatenate([s.valid_mask for s in sets])
        groups = None
        if any(s.groups is not None for s in sets):
            groups = [g for s in sets for g in s.group_labels]
        return cls(
            trajectories=np.concatenate([s.trajectories for s in sets]),
            words=[w for s in sets for w in s.words],
            scene=first.scene,
            ids=[i for s in sets for i in s.ids],
            durations=durations,
            valid=valid,
            groups=groups,
        )

    def class_counts(self) -> dict[Word, int]:
        counts: dict[Word, int] = {}
        for w in self.words:
            counts[w] = counts.get(w, 0) + 1
        return dict(sorted(counts.items(), key=lambda kv: (-kv[1], len(kv[0]), kv[0])))


@dataclass(kw_only=True)
class DatasetSplits:
    """What every dataset builder returns: train, validation and test sets over one scene.

    Everything a run chooses is chosen on ``val``; ``test`` is scored once. Construct it
    by keyword: ``DatasetSplits(train=..., val=..., test=..., info=...)``.
    """

    train: TrajectorySet
    val: TrajectorySet
    test: TrajectorySet
    info: dict = field(default_factory=dict)  # counts removed by each filter, sources

    def __post_init__(self) -> None:
        for name in ("val", "test"):
            other = getattr(self, name)
            if other.scene is not self.train.scene and not other.scene.same_as(self.train.scene):
                raise SceneError(f"DatasetSplits: {name} and train have different scenes")

    @property
    def scene(self) -> Scene:
        return self.train.scene

    @property
    def sizes(self) -> dict[str, int]:
        """``{"train": n, "val": n, "test": n}``."""
        return {"train": len(self.train), "val": len(self.val), "test": len(self.test)}

    def pooled(self) -> TrajectorySet:
        """Every track of train, val and test in one set, sorted by id (for k-fold CV)."""
        data = TrajectorySet.concat([self.train, self.val, self.test])
        if len(set(data.ids)) != len(data.ids):
            dup = next(i for i, c in Counter(data.ids).items() if c > 1)
            raise DataError(f"pooled: track id {dup!r} is in more than one split")
        return data.subset(np.argsort(np.array(data.ids, dtype=object), kind="stable"))
