"""Containers for trajectory data: raw ragged tracks and resampled sets."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from topotorch.errors import DataError
from topotorch.topology.scene import Scene
from topotorch.topology.words import Word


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
    """N trajectories resampled to T points, with their full h-signatures."""

    trajectories: np.ndarray  # (N, T, 2) float64, metres
    words: list[Word]
    scene: Scene
    ids: list[str] = field(default_factory=list)
    durations: np.ndarray | None = None  # (N,) seconds, where known

    def __post_init__(self) -> None:
        self.trajectories = np.asarray(self.trajectories, dtype=np.float64)
        if self.trajectories.ndim != 3 or self.trajectories.shape[-1] != 2:
            raise DataError(
                f"trajectories must have shape (N, T, 2), got {self.trajectories.shape}"
            )
        n = len(self.trajectories)
        if len(self.words) != n:
            raise DataError(f"{len(self.words)} words for {n} trajectories")
        if not self.ids:
            self.ids = [str(i) for i in range(n)]
        elif len(self.ids) != n:
            raise DataError(f"{len(self.ids)} ids for {n} trajectories")

    def __len__(self) -> int:
        return len(self.trajectories)

    @property
    def n_steps(self) -> int:
        return self.trajectories.shape[1]

    def subset(self, index: Sequence[int] | np.ndarray) -> TrajectorySet:
        index = np.asarray(index, dtype=int)
        return TrajectorySet(
            trajectories=self.trajectories[index],
            words=[self.words[i] for i in index],
            scene=self.scene,
            ids=[self.ids[i] for i in index],
            durations=None if self.durations is None else self.durations[index],
        )

    def class_counts(self) -> dict[Word, int]:
        counts: dict[Word, int] = {}
        for w in self.words:
            counts[w] = counts.get(w, 0) + 1
        return dict(sorted(counts.items(), key=lambda kv: (-kv[1], len(kv[0]), kv[0])))


@dataclass
class DatasetSplits:
    """What every dataset builder returns: a train and a test set over one scene."""

    train: TrajectorySet
    test: TrajectorySet
    info: dict = field(default_factory=dict)  # counts removed by each filter, sources

    @property
    def scene(self) -> Scene:
        return self.train.scene
