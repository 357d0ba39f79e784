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


def __getattr__(name: str):
    # the Lightning parts (seconds to import), loaded when asked for: the predictor, its
    # network and its constraints import without Lightning
    if name == "AutoregressiveSystem":
        from topotorch.highlevel.autoregressive.system import AutoregressiveSystem

        return AutoregressiveSystem
    if name == "WordDataModule":
        from topotorch.highlevel.autoregressive.data import WordDataModule

        return WordDataModule
    raise AttributeError(f"module 'topotorch.highlevel.autoregressive' has no attribute {name!r}")
