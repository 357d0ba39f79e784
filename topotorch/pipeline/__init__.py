"""The application layer: Hydra configs in, run folders out. The only reader of config."""

from topotorch.pipeline.run import evaluate, train
from topotorch.pipeline.schema import register

__all__ = ["evaluate", "register", "train"]
