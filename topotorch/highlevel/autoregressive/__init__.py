"""The autoregressive high-level predictor: a tiny GRU over letters, trained with Lightning.

- :mod:`~topotorch.highlevel.autoregressive.network`: :class:`SignatureGRU` (the nn.Module);
- :mod:`~topotorch.highlevel.autoregressive.system`: :class:`AutoregressiveSystem`
  (the LightningModule);
- :mod:`~topotorch.highlevel.autoregressive.data`: :class:`WordDataModule` and the
  padding of token batches;
- :mod:`~topotorch.highlevel.autoregressive.estimator`:
  :class:`AutoregressiveSignatureModel`, the scikit-learn style predictor.
"""

from topotorch.highlevel.autoregressive.estimator import AutoregressiveSignatureModel
from topotorch.highlevel.autoregressive.network import SignatureGRU

__all__ = ["AutoregressiveSignatureModel", "AutoregressiveSystem", "SignatureGRU", "WordDataModule"]

# the Lightning parts (seconds to import), loaded when asked for: the predictor, its
# network and its constraints import without Lightning
_LIGHTNING = {"AutoregressiveSystem": "topotorch.highlevel.autoregressive.system",
              "WordDataModule": "topotorch.highlevel.autoregressive.data"}


def __getattr__(name: str):
    if name in _LIGHTNING:
        import importlib

        return getattr(importlib.import_module(_LIGHTNING[name]), name)
    raise AttributeError(f"module 'topotorch.highlevel.autoregressive' has no attribute {name!r}")
