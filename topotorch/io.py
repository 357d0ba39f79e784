"""One-file model storage: a torch file of plain data, loadable with ``weights_only=True``.

Estimators are stored as data, never as pickled code: components with
``to_dict``/``from_dict`` (the neural models, the high-level predictors) store
what those return; any other estimator (scikit-learn style) stores its class
name and its attribute dictionary, with numpy arrays as tensors. Only classes
from ``topotorch`` and ``sklearn`` are restored.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from topotorch.errors import ModelFileError

FORMAT = "topotorch-model"
FORMAT_VERSION = 1
_ALLOWED_MODULES = ("topotorch.", "sklearn.")


def _qualname(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}:{cls.__qualname__}"


def _import(name: str, where: str) -> type:
    module, _, qual = name.partition(":")
    if not module.startswith(_ALLOWED_MODULES):
        raise ModelFileError(f"{where}: refusing to restore class {name!r} (not topotorch/sklearn)")
    try:
        obj = importlib.import_module(module)
        for part in qual.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as err:
        raise ModelFileError(f"{where}: class {name!r} does not exist in this version") from err
    return obj


def encode(value: Any, path: str = "model") -> Any:
    """Plain-data form of ``value`` (recursively)."""
    if isinstance(value, np.generic):  # before float: np.float64 is a float subclass
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return {"__list__": [encode(v, path) for v in value.tolist()]}
        return {"__ndarray__": torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, torch.Tensor):
        return {"__tensor__": value.detach().cpu().clone()}
    if isinstance(value, tuple):
        return tuple(encode(v, path) for v in value)
    if isinstance(value, list):
        return [encode(v, path) for v in value]
    if isinstance(value, dict):
        if all(isinstance(k, str) for k in value):
            return {"__dict__": {k: encode(v, f"{path}.{k}") for k, v in value.items()}}
        return {"__items__": [(encode(k, path), encode(v, path)) for k, v in value.items()]}
    if hasattr(value, "to_dict") and hasattr(type(value), "from_dict"):
        return {"__object__": _qualname(value), "data": encode(value.to_dict(), path)}
    if type(value).__module__.startswith(_ALLOWED_MODULES) and hasattr(value, "__dict__"):
        # a scikit-learn style estimator: its attributes are its state
        state = {k: v for k, v in vars(value).items() if not k.startswith("__")}
        return {"__estimator__": _qualname(value), "state": encode(state, path)}
    raise ModelFileError(f"cannot store {path} of type {type(value).__name__}")


def decode(value: Any, where: str) -> Any:
    if isinstance(value, tuple):
        return tuple(decode(v, where) for v in value)
    if isinstance(value, list):
        return [decode(v, where) for v in value]
    if not isinstance(value, dict):
        return value
    if "__ndarray__" in value:
        return value["__ndarray__"].numpy()
    if "__tensor__" in value:
        return value["__tensor__"]
    if "__list__" in value:
        out = np.empty(len(value["__list__"]), dtype=object)
        out[:] = [decode(v, where) for v in value["__list__"]]
        return out
    if "__dict__" in value:
        return {k: decode(v, where) for k, v in value["__dict__"].items()}
    if "__items__" in value:
        return {decode(k, where): decode(v, where) for k, v in value["__items__"]}
    if "__object__" in value:
        return _import(value["__object__"], where).from_dict(decode(value["data"], where))
    if "__estimator__" in value:
        cls = _import(value["__estimator__"], where)
        obj = cls.__new__(cls)
        obj.__dict__.update(decode(value["state"], where))
        return obj
    raise ModelFileError(f"{where}: unrecognised entry with keys {sorted(value)[:5]}")


def save_file(path: str | os.PathLike, kind: str, payload: dict) -> None:
    """Write ``payload`` (plain data after :func:`encode`) atomically."""
    from topotorch._version import __version__

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "topotorch_version": __version__,
        "kind": kind,
        "payload": encode(payload),
    }
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(blob, tmp)
    os.replace(tmp, path)


def load_file(path: str | os.PathLike, kind: str | None = None) -> dict:
    """Read a file written by :func:`save_file`; clear errors for anything else."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for foreign or truncated files
        raise ModelFileError(
            f"{path} is not a readable topotorch model file (truncated or another format): "
            f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ModelFileError(f"{path} is not a topotorch model file (no '{FORMAT}' header)")
    if blob.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{path} has model format version {blob.get('format_version')!r}; this topotorch "
            f"reads version {FORMAT_VERSION} (written by topotorch {blob.get('topotorch_version')})"
        )
    if kind is not None and blob.get("kind") != kind:
        raise ModelFileError(f"{path} holds a {blob.get('kind')!r}, expected a {kind!r}")
    if "payload" not in blob:
        raise ModelFileError(f"{path}: no payload")
    try:
        return decode(blob["payload"], str(path))
    except ModelFileError:
        raise
    except Exception as err:  # a component's from_dict meeting damaged data
        raise ModelFileError(
            f"{path}: damaged model data ({type(err).__name__}: {err})"
        ) from None
