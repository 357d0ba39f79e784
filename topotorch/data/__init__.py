"""topotorch.data: trajectory containers, the dataset factories and the splits."""

from topotorch.data.atc import make_atc_dataset
from topotorch.data.csv import make_csv_dataset
from topotorch.data.gc import make_gc_dataset
from topotorch.data.splits import (
    carve_validation,
    fold_splits,
    split_per_class,
    split_random,
    stratified_folds,
)
from topotorch.data.toy import make_toy_dataset, make_toy_trajectories
from topotorch.data.trajectories import DatasetSplits, Track, TrajectorySet

__all__ = [
    "DatasetSplits",
    "Track",
    "TrajectorySet",
    "carve_validation",
    "fold_splits",
    "make_atc_dataset",
    "make_csv_dataset",
    "make_gc_dataset",
    "make_toy_dataset",
    "make_toy_trajectories",
    "split_per_class",
    "split_random",
    "stratified_folds",
]
