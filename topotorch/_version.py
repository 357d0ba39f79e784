"""The package version, in a module of its own so that any module can read it without
importing the package's public face (and what that face imports)."""

__version__ = "0.1.0"
