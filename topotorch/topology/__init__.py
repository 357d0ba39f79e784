"""topotorch.topology: scenes, h-signatures and word operations (no learning here).

The public face: :class:`Scene` and :class:`Obstacle` (with YAML I/O), the batch
signature functions and :class:`SignatureTracker` (one crossing kernel for both), and
the operations on words.
"""

from topotorch.topology.scene import Obstacle, Scene
from topotorch.topology.signature import (
    SignatureTracker,
    partial_signatures,
    signature,
    signatures,
)
from topotorch.topology.words import (
    Word,
    alphabet,
    compatible,
    compatible_mask,
    format_word,
    inverse,
    is_prefix,
    parse_word,
    push_reduced,
    reduce,
)

__all__ = [
    "Obstacle",
    "Scene",
    "SignatureTracker",
    "Word",
    "alphabet",
    "compatible",
    "compatible_mask",
    "format_word",
    "inverse",
    "is_prefix",
    "parse_word",
    "partial_signatures",
    "push_reduced",
    "reduce",
    "signature",
    "signatures",
]
