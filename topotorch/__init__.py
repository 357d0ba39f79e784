"""topotorch: topology-informed trajectory prediction with homotopy classes."""

__version__ = "0.1.0"
