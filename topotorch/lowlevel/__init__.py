"""Low-level experts: whole-trajectory mixtures per homotopy class, the conditional MDN, and
baselines."""

from topotorch.distributions import GridPosterior, TrajectoryMixture, sample_mixture
from topotorch.lowlevel.adapted import AdaptedGMM
from topotorch.lowlevel.agent_centric import AgentCentric
from topotorch.lowlevel.base import LowLevelExpert
from topotorch.lowlevel.constant_velocity import ConstantVelocity
from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
from topotorch.lowlevel.linear import LinearExtrapolation
from topotorch.lowlevel.mdn import ConditionalMDN, NaiveMDN

__all__ = [
    "AdaptedGMM",
    "AgentCentric",
    "ClassGMM",
    "ConditionalMDN",
    "ConstantVelocity",
    "GridPosterior",
    "LinearExtrapolation",
    "LowLevelExpert",
    "NaiveGMM",
    "NaiveMDN",
    "TrajectoryMixture",
    "sample_mixture",
]
