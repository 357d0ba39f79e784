"""topotorch: topology-informed trajectory prediction with homotopy classes."""

from topotorch._version import __version__

__all__ = ["NaivePredictor", "OnlinePredictor", "Prediction", "TopologyInformedPredictor",
           "__version__", "load"]


def load(path):
    """Restore a fitted model file written by ``train.py`` (see :mod:`topotorch.predictor`)."""
    from topotorch.predictor import load as _load

    return _load(path)


def __getattr__(name):
    # heavy submodules load on first use
    if name in ("TopologyInformedPredictor", "NaivePredictor"):
        from topotorch import predictor

        return getattr(predictor, name)
    if name in ("OnlinePredictor", "Prediction"):
        from topotorch import online

        return getattr(online, name)
    raise AttributeError(f"module 'topotorch' has no attribute {name!r}")
