"""The errors topotorch raises on bad input. All derive from TopotorchError.

Each also derives from ValueError, so callers that catch ValueError keep working.
Messages name the file, line or trajectory and say what was expected.
"""

from __future__ import annotations


class TopotorchError(ValueError):
    """Base of every error topotorch raises deliberately."""


class DataError(TopotorchError):
    """A trajectory file or array is malformed (names the file, line or trajectory id)."""


class SceneError(TopotorchError):
    """A scene (region, obstacles, rays) is invalid (names the file and the obstacle)."""


class ModelFileError(TopotorchError):
    """A model file is truncated, from another format or version, or not a model file."""


class ConfigError(TopotorchError):
    """A configuration is inconsistent in a way the schema cannot catch."""
