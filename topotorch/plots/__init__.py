"""topotorch.plots: every figure topotorch draws, and the only module that imports matplotlib.

Matplotlib runs on the Agg backend and every figure is written atomically as a PNG
(:func:`save`). The commands and the pipeline call these functions; they hand over
their data (a scene, a dataset, an evaluation result, a sweep's cells) and draw nothing
themselves.

- :mod:`~topotorch.plots.scenes`: a scene with its rays, a dataset by class, occupancy;
- :mod:`~topotorch.plots.trajectories`: predicted futures, offline snapshots and one
  online track;
- :mod:`~topotorch.plots.curves`: metrics over the horizons, class probabilities, a
  sweep's improvements and a learning curve.
"""

from topotorch.plots._canvas import class_colors, figure_format, save, word_label
from topotorch.plots.curves import (
    plot_class_probabilities,
    plot_horizon_metrics,
    plot_learning_curve,
    plot_sweep,
    plot_training_curves,
)
from topotorch.plots.scenes import plot_dataset, plot_occupancy, plot_scene
from topotorch.plots.trajectories import plot_online_track, plot_snapshots

__all__ = [
    "class_colors",
    "figure_format",
    "plot_class_probabilities",
    "plot_dataset",
    "plot_horizon_metrics",
    "plot_learning_curve",
    "plot_training_curves",
    "plot_occupancy",
    "plot_online_track",
    "plot_scene",
    "plot_snapshots",
    "plot_sweep",
    "save",
    "word_label",
]
