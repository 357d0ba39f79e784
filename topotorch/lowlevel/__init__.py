"""Low-level experts: whole-trajectory mixtures per homotopy class."""

from topotorch.lowlevel.base import LowLevelExpert
from topotorch.lowlevel.gmm import ClassGMM, GridPosterior, NaiveGMM
from topotorch.lowlevel.mixture import TrajectoryMixture

__all__ = [
    "ClassConditionedMDN",
    "ClassGMM",
    "GridPosterior",
    "LowLevelExpert",
    "NaiveGMM",
    "TrajectoryMixture",
]


def __getattr__(name: str):
    # the MDN pulls in Lightning: import it only when asked for
    if name == "ClassConditionedMDN":
        from topotorch.lowlevel.mdn import ClassConditionedMDN

        return ClassConditionedMDN
    raise AttributeError(f"module 'topotorch.lowlevel' has no attribute {name!r}")
