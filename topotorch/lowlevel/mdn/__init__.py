"""The class-conditioned mixture density network.

One network maps a homotopy class (an embedding) to K Gaussian components over
the whole trajectory, with a low-rank-plus-diagonal covariance whose modes are
smooth in time; queries are conditioned on their observed points exactly.

- :mod:`~topotorch.lowlevel.mdn.network`: :class:`MDNNetwork` (the nn.Module)
  and the exact low-rank Gaussian log-density;
- :mod:`~topotorch.lowlevel.mdn.system`: :class:`MDNSystem` (the LightningModule);
- :mod:`~topotorch.lowlevel.mdn.data`: :class:`MDNDataModule`;
- :mod:`~topotorch.lowlevel.mdn.estimator`: :class:`ClassConditionedMDN`, the
  scikit-learn style expert.
"""

from topotorch.lowlevel.mdn.data import MDNDataModule
from topotorch.lowlevel.mdn.estimator import FORMAT, FORMAT_VERSION, ClassConditionedMDN
from topotorch.lowlevel.mdn.network import (
    MDNNetwork,
    conditional_log_prob,
    lowrank_log_prob,
    masked_lowrank_log_prob,
    mixture_log_prob,
)
from topotorch.lowlevel.mdn.system import OBJECTIVES, MDNSystem

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "OBJECTIVES",
    "ClassConditionedMDN",
    "MDNDataModule",
    "MDNNetwork",
    "MDNSystem",
    "conditional_log_prob",
    "lowrank_log_prob",
    "masked_lowrank_log_prob",
    "mixture_log_prob",
]
