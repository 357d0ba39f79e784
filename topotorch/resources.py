"""Files shipped with the package: the Hydra configs and the scene YAMLs.

They live in ``conf/`` at the top of the repository, which the wheel installs as the
package data ``topotorch/conf/`` (``setup.py``); :func:`config_dir` finds the wheel's
copy with :mod:`importlib.resources`, else the checkout's. A scene is named by a path, or
by the name of a packaged scene (``gc``, ``gc_left.yaml`` or ``conf/scenes/gc.yaml``, the
spelling relative to the source tree).
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

__all__ = ["config_dir", "packaged_scenes", "scene_path"]


def config_dir() -> Path:
    """The folder of the Hydra configs (``train.yaml``, ``dataset/``, ...): an installed
    wheel's ``topotorch/conf/``, else the ``conf/`` beside the package in a checkout."""
    installed = Path(str(files("topotorch") / "conf"))
    return installed if installed.is_dir() else Path(__file__).resolve().parents[1] / "conf"


def packaged_scenes() -> list[str]:
    """Names of the scenes shipped with the package (``atc``, ``gc``, ...)."""
    return sorted(p.stem for p in (config_dir() / "scenes").glob("*.yaml"))


def scene_path(spec: str | os.PathLike) -> Path:
    """The scene YAML that ``spec`` names: an existing path, else a packaged scene.

    A spec that is neither is returned unchanged, for the caller to report as missing.
    """
    path = Path(spec)
    if path.is_file():
        return path
    name = path.name.removesuffix(".yaml")
    parent = path.parent.as_posix()
    # a bare name, or the source tree's spelling (conf/scenes/<name>.yaml) from elsewhere
    if parent in (".", "scenes", "conf/scenes", "topotorch/conf/scenes"):
        packaged = config_dir() / "scenes" / f"{name}.yaml"
        if packaged.is_file():
            return packaged
    return path
