"""topotorch.data: trajectory containers, the dataset factories and the splits."""

from topotorch.data.atc import make_atc_dataset
from topotorch.data.csv import make_csv_dataset, read_csv_tracks, read_recordings
from topotorch.data.eth_ucy import cut_windows, make_eth_ucy_dataset, read_frames, read_obsmat
from topotorch.data.filters import FilterChain, apply_filters, default_steps
from topotorch.data.from_tracks import build_dataset, load_scene
from topotorch.data.gc import make_gc_dataset
from topotorch.data.pillars import make_pillars_dataset
from topotorch.data.resampling import resample_fixed_rate, resample_normalized, resample_tracks
from topotorch.data.splits import (
    SplitSpec,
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
    "FilterChain",
    "SplitSpec",
    "Track",
    "TrajectorySet",
    "apply_filters",
    "build_dataset",
    "default_steps",
    "load_scene",
    "carve_validation",
    "cut_windows",
    "fold_splits",
    "make_atc_dataset",
    "make_csv_dataset",
    "make_eth_ucy_dataset",
    "make_gc_dataset",
    "make_pillars_dataset",
    "make_toy_dataset",
    "make_toy_trajectories",
    "read_csv_tracks",
    "read_frames",
    "read_obsmat",
    "read_recordings",
    "resample_fixed_rate",
    "resample_normalized",
    "resample_tracks",
    "split_per_class",
    "split_random",
    "stratified_folds",
]
