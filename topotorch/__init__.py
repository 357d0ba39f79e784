"""topotorch: topology-informed trajectory prediction with homotopy classes."""

from topotorch._version import __version__

__all__ = ["ModelBundle", "NaivePredictor", "OnlinePredictor", "Prediction",
           "TopologyInformedPredictor", "__version__", "load"]


def load(path):
    """Restore a model file written by ``train.py``: a :class:`~topotorch.io.ModelBundle`
    (``.model``, ``.baselines``, ``.time_base``, ``.dt``, ``.meta``)."""
    from topotorch.predictor import load as _load

    return _load(path)


def __getattr__(name):
    # heavy submodules load on first use
    if name in ("TopologyInformedPredictor", "NaivePredictor"):
        from topotorch import predictor

        return getattr(predictor, name)
    if name == "ModelBundle":
        from topotorch.io import ModelBundle

        return ModelBundle
    if name in ("OnlinePredictor", "Prediction"):
        from topotorch import online

        return getattr(online, name)
    raise AttributeError(f"module 'topotorch' has no attribute {name!r}")
