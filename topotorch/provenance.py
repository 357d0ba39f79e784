"""What produced a result: library versions, the code's git revision, the host.

:func:`environment` is recorded in every model file's header (:mod:`topotorch.io`) and,
with the data funnel and the class histogram of each split, in every run folder's
``provenance.json`` (:mod:`topotorch.pipeline.report`).
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import subprocess
import sys
from pathlib import Path

__all__ = ["LIBRARIES", "environment", "git_revision", "host"]

# distribution names of what a result depends on
LIBRARIES = ("topotorch", "torch", "numpy", "scipy", "scikit-learn", "lightning", "hydra-core",
             "omegaconf")


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def git_revision() -> dict | None:
    """The checkout this package runs from: ``{"commit", "dirty"}``; None when installed.

    ``dirty`` is True when tracked files differ from the commit (untracked ones aside).
    """
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return None
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], timeout=10,
                                capture_output=True, text=True, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                 "--untracked-files=no"], timeout=10, capture_output=True,
                                text=True, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(status.strip())}


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@functools.lru_cache(maxsize=1)
def host() -> dict:
    """The machine: CPU name and count, GPU names (none: an empty list), OS."""
    gpus: list[str] = []
    try:
        import torch

        if torch.cuda.is_available():
            gpus = [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())]
    except Exception:  # a broken CUDA setup must not stop a run from recording itself
        gpus = []
    return {"cpu": _cpu_name(), "cpu_count": os.cpu_count(), "gpus": gpus,
            "platform": platform.platform()}


def environment() -> dict:
    """Python and library versions, the git revision (from a checkout) and the host."""
    return {
        "python": sys.version.split()[0],
        "versions": {d: _version(d) for d in LIBRARIES},
        "git": git_revision(),
        "host": host(),
    }
