"""High-level predictors: distributions over h-signatures and P(h | partial signature)."""

from topotorch.errors import ModelFileError
from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel
from topotorch.highlevel.base import HighLevelPredictor
from topotorch.highlevel.evaluation import signature_metrics
from topotorch.highlevel.ngram import NGram
from topotorch.highlevel.vomp import VOMP, PredictionSuffixTree, SuffixAutomaton

__all__ = [
    "VOMP",
    "AutoregressiveSignatureModel",
    "HighLevelPredictor",
    "ModelFileError",
    "NGram",
    "PredictionSuffixTree",
    "SuffixAutomaton",
    "signature_metrics",
]
