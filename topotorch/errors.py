"""The errors topotorch raises on bad input. All derive from TopotorchError.

Each also derives from ValueError, so callers that catch ValueError keep working.
Messages name the file, line or trajectory and say what was expected.

Errors: ``DataError`` covers trajectory files and arrays (the CSV, ATC and Grand
Central readers, a missing or unreadable recording, NaN/inf/non-numeric values,
repeated or backward times, duplicate track ids, queries, class probabilities and
partial signatures given to ``signature``/``predict_proba``/``posterior``);
``SceneError`` covers scenes (a missing or invalid scene YAML, bad polygons, obstacles
outside the region or overlapping, a reference point outside its obstacle, a model used
with another scene); ``ModelFileError`` covers model files (missing, truncated, another
format or version, not a model file, damaged content); ``ConfigError`` covers settings
that contradict each other or name an unknown mode; ``DiskFullError`` (also an
``OSError``) an output that did not fit on the disk. Arguments of the wrong Python type
(a string where words are expected) raise TypeError, as usual in Python.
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


class DiskFullError(TopotorchError, OSError):
    """An output could not be written: the disk (or a quota, or ``ulimit -f``) is full.

    Names the file and the free space; the previous version of the file is kept. It is
    an ``OSError`` too, so ``except OSError`` still catches it.
    """


class CollisionWarning(UserWarning):
    """A trajectory has points inside an obstacle: its word may not mean what it says."""


class OffSceneWarning(UserWarning):
    """A streamed track left the region or entered an obstacle."""


def add_note(err: BaseException, note: str) -> None:
    """``err.add_note(note)``, on Python 3.10 too: a note on a Ctrl-C's KeyboardInterrupt
    says what was kept, and the command's one line prints it."""
    err.__notes__ = [*getattr(err, "__notes__", ()), note]
