"""The conditional mixture density network: p(future | observed prefix, h).

- :mod:`~topotorch.lowlevel.mdn.features`: the prefix in the agent's frame, and back;
- :mod:`~topotorch.lowlevel.mdn.network`: :class:`ConditionalMDNNetwork` (the nn.Module)
  and the exact log-density of a future;
- :mod:`~topotorch.lowlevel.mdn.system`: :class:`ConditionalMDNSystem` (the LightningModule);
- :mod:`~topotorch.lowlevel.mdn.data`: :class:`MDNDataModule` (windows of prefix and future);
- :mod:`~topotorch.lowlevel.mdn.estimator`: :class:`ConditionalMDN` and its naive twin
  :class:`NaiveMDN`, the scikit-learn style experts.
"""

from topotorch.lowlevel.mdn.estimator import (
    FORMAT,
    FORMAT_VERSION,
    FRAMES,
    ConditionalMDN,
    NaiveMDN,
)
from topotorch.lowlevel.mdn.network import OBJECTIVES, ConditionalMDNNetwork, future_log_prob

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "FRAMES",
    "OBJECTIVES",
    "ConditionalMDN",
    "ConditionalMDNNetwork",
    "ConditionalMDNSystem",
    "MDNDataModule",
    "NaiveMDN",
    "future_log_prob",
]


def __getattr__(name: str):
    # the Lightning parts (seconds to import), loaded when asked for: the experts, their
    # network and their constraints import without Lightning
    if name == "ConditionalMDNSystem":
        from topotorch.lowlevel.mdn.system import ConditionalMDNSystem

        return ConditionalMDNSystem
    if name == "MDNDataModule":
        from topotorch.lowlevel.mdn.data import MDNDataModule

        return MDNDataModule
    raise AttributeError(f"module 'topotorch.lowlevel.mdn' has no attribute {name!r}")
