"""Low-level experts: whole-trajectory mixtures per homotopy class, and baselines."""

from topotorch.lowlevel.adapted import AdaptedGMM
from topotorch.lowlevel.base import LowLevelExpert
from topotorch.lowlevel.constant_velocity import ConstantVelocity
from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
from topotorch.lowlevel.linear import LinearExtrapolation
from topotorch.lowlevel.mixture import GridPosterior, TrajectoryMixture, sample_mixture

__all__ = [
    "AdaptedGMM",
    "ClassConditionedMDN",
    "ClassGMM",
    "ConstantVelocity",
    "GridPosterior",
    "LinearExtrapolation",
    "LowLevelExpert",
    "NaiveGMM",
    "TrajectoryMixture",
    "sample_mixture",
]


def __getattr__(name: str):
    # the MDN pulls in Lightning: import it only when asked for
    if name == "ClassConditionedMDN":
        from topotorch.lowlevel.mdn import ClassConditionedMDN

        return ClassConditionedMDN
    raise AttributeError(f"module 'topotorch.lowlevel' has no attribute {name!r}")
