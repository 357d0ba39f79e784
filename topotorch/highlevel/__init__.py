"""High-level predictors: distributions over h-signatures and P(h | partial signature)."""

from topotorch.highlevel.base import HighLevelPredictor
from topotorch.highlevel.ngram import NGram
from topotorch.highlevel.prior import FrequencyPrior
from topotorch.highlevel.vomp import VOMP, PredictionSuffixTree, SuffixAutomaton

__all__ = [
    "VOMP",
    "AutoregressiveSignatureModel",
    "FrequencyPrior",
    "HighLevelPredictor",
    "NGram",
    "PredictionSuffixTree",
    "SuffixAutomaton",
]


def __getattr__(name: str):
    # the GRU model is torch's and stays unloaded until asked for (a model file names it)
    if name == "AutoregressiveSignatureModel":
        from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel

        return AutoregressiveSignatureModel
    raise AttributeError(f"module 'topotorch.highlevel' has no attribute {name!r}")
