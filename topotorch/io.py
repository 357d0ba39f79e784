"""The one file format: a torch file of plain data, loadable with ``weights_only=True``.

Every file has a versioned header (``format``, ``format_version``, the versions that
wrote it, ``kind``) and a payload. Components are stored as data, never as pickled
code: each topotorch component implements ``to_dict``/``from_dict`` and stores what
those return; a plain scikit-learn estimator inside one (a ``GaussianMixture``) stores
its class name and attribute dictionary, with numpy arrays as tensors. Only classes
defined in ``topotorch`` and scikit-learn estimators, named by their exact module and
class name (or a subclass of the expected topotorch base from a module the caller has
already imported), are restored (:func:`resolve_class`); a file holding pickled code is
refused, not loaded.

- :func:`save_file` / :func:`load_file`: any payload under a ``kind``;
- :func:`save_component` / :func:`load_component`: one component per file (what
  ``HighLevelPredictor.save`` and ``ConditionalMDN.save`` write);
- :class:`ModelBundle`: what a model file holds (the predictor, the baselines, the
  scene, the time base and metadata), written by ``TopologyInformedPredictor.save``.

A file records the format version that wrote it. A file of an earlier version is
brought to the current one when it is read, by the steps of :data:`UPGRADES` (version
N to N + 1, applied in order to the stored plain data, before anything is restored);
this is the one place that knows the layouts of earlier versions.
:data:`READABLE_VERSIONS` are the versions this topotorch reads; any other version is
refused in one line naming the file, its version and those versions.

A file is checked when it is read, before anything uses it: its archive may not unpack
to more than :data:`MAX_EXPANSION` times its size (by the sizes the archive declares),
its data may not nest deeper than :data:`MAX_DEPTH`, and every restored estimator's
parameters and learned state must be what it declares (:func:`check_restored`:
``_parameter_constraints`` and ``_state_constraints``); each failure is one
ModelFileError naming the file and the parameter.
"""

from __future__ import annotations

import importlib
import io
import os
import pickle
import re
import sys
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from topotorch._atomic import atomic_write
from topotorch._params import Array, describe, satisfies, validate_params
from topotorch.errors import ConfigError, ModelFileError

FORMAT = "topotorch-model"
FORMAT_VERSION = 4
_ALLOWED_MODULES = ("topotorch.", "sklearn.")
#: The deepest nesting of lists, tuples and mappings a file's payload may hold (a model
#: file nests about 15 deep): deeper is refused before anything walks it recursively.
MAX_DEPTH = 100
#: How many times its own size a file may unpack to, by the sizes its archive declares
#: (torch stores entries uncompressed, about once its size): more is a compressed archive
#: refused before anything is unpacked. Raise it to read a file re-packed with more.
MAX_EXPANSION = 16


def _qualname(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}:{cls.__qualname__}"


_MODULE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
_CLASS_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


# classes of earlier versions whose files cannot be brought forward: what to do instead
_RETIRED_MDN = ("holds a whole-trajectory MDN (ClassConditionedMDN) of an earlier topotorch, "
                "which the conditional MDN replaced; retrain it (python train.py lowlevel=mdn)")
RETIRED_CLASSES = {
    "topotorch.lowlevel.mdn.estimator:ClassConditionedMDN": _RETIRED_MDN,
    "topotorch.lowlevel.mdn:ClassConditionedMDN": _RETIRED_MDN,
}


def resolve_class(module: str, qualname: str, where: str, base: type | None = None) -> type:
    """The class ``module:qualname`` names in a file: a class *defined* in that module.

    The module is imported only when it is part of ``topotorch`` or ``sklearn``; the
    class is looked up by name in the module's own namespace (a nested class only
    through classes), and must have that ``__module__`` and ``__qualname__``: nothing a
    module merely imported (``subprocess``, ``subprocess.Popen``) is reached. A
    scikit-learn class must be an estimator. With ``base`` (the class the caller
    expects) the class must subclass it; a subclass defined in a module the caller has
    already imported (a user's own component, defined before its file is loaded) is
    trusted too, and its module is not imported.
    """
    name = f"{module}:{qualname}"
    if name in RETIRED_CLASSES:
        raise ModelFileError(f"{where}: {RETIRED_CLASSES[name]}")
    if not (isinstance(module, str) and isinstance(qualname, str)
            and _MODULE_NAME.fullmatch(module)
            and all(_CLASS_NAME.fullmatch(part) for part in qualname.split("."))):
        raise ModelFileError(f"{where}: refusing to restore class {name!r} (not a module "
                             "and class name)")
    library = module.startswith(_ALLOWED_MODULES)
    if library:
        try:
            namespace = importlib.import_module(module)
        except ImportError:
            raise ModelFileError(f"{where}: class {name!r} does not exist in this "
                                 "version") from None
    elif base is not None and module in sys.modules:
        namespace = sys.modules[module]
    else:
        raise ModelFileError(
            f"{where}: refusing to restore class {name!r} (not from topotorch or sklearn"
            + ("; import its module first to trust it)" if base is not None else ")")
        )
    obj: Any = namespace
    for part in qualname.split("."):
        obj = vars(obj).get(part)
        if not isinstance(obj, type) or obj.__module__ != module:
            if obj is None and library:
                raise ModelFileError(f"{where}: class {name!r} does not exist in this "
                                     "version")
            raise ModelFileError(f"{where}: refusing to restore {name!r}: not a class "
                                 f"defined in {module}")
    if obj.__qualname__ != qualname:
        raise ModelFileError(f"{where}: refusing to restore {name!r}: not a class "
                             f"defined in {module}")
    if module.startswith("sklearn."):
        from sklearn.base import BaseEstimator

        if not issubclass(obj, BaseEstimator):
            raise ModelFileError(f"{where}: {name!r} is not a scikit-learn estimator")
    if base is not None and not issubclass(obj, base):
        raise ModelFileError(f"{where}: {name!r} is not a {base.__name__}")
    return obj


def _import(name: str, where: str) -> type:
    module, _, qual = name.partition(":")
    return resolve_class(module, qual, where)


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


# the mappings a component's stored form wraps its content in: not part of a name
_WRAPPERS = ("data", "state", "params")


def _child(name: str, key: Any) -> str:
    """The dotted name of entry ``key`` of the stored mapping ``name``."""
    key = str(key)
    if key.startswith("__") or key in _WRAPPERS:
        return name
    return f"{name}.{key}" if name else key


def decode(value: Any, where: str, name: str = "") -> Any:
    """The value a stored form holds; every estimator it restores is checked against what
    its class declares (:func:`check_restored`), ``name`` its dotted name in the file."""
    if isinstance(value, tuple):
        return tuple(decode(v, where, name) for v in value)
    if isinstance(value, list):
        return [decode(v, where, name) for v in value]
    if not isinstance(value, dict):
        return value
    if "__ndarray__" in value:
        return value["__ndarray__"].numpy()
    if "__tensor__" in value:
        return value["__tensor__"]
    if "__list__" in value:
        out = np.empty(len(value["__list__"]), dtype=object)
        out[:] = [decode(v, where, name) for v in value["__list__"]]
        return out
    if "__dict__" in value:
        return {k: decode(v, where, _child(name, k)) for k, v in value["__dict__"].items()}
    if "__items__" in value:
        return {decode(k, where, name): decode(v, where, name) for k, v in value["__items__"]}
    if "__object__" in value:
        cls = _import(value["__object__"], where)
        return check_restored(cls.from_dict(decode(value["data"], where, name)), where, name)
    if "__estimator__" in value:
        cls = _import(value["__estimator__"], where)
        obj = cls.__new__(cls)
        obj.__dict__.update(decode(value["state"], where, name))
        return check_restored(obj, where, name)
    raise ModelFileError(f"{where}: unrecognised entry with keys {sorted(value)[:5]}")


# ------------------------------------------------------------------ restored estimators
# An estimator declares what it restores beside ``_parameter_constraints``:
# ``_state_constraints`` maps each learned attribute to its constraints (those of
# topotorch._params, an :class:`~topotorch._params.Array` for an array, or ``"derived"``:
# rebuilt from the others on first use, never read from a file), and ``_state_dims``
# binds the letters of the arrays' shapes to an attribute (its value, or its length).
DERIVED = "derived"
_DIM = re.compile(r"(\d*)([A-Za-z])([+-]\d+)?")
_KINDS = {"f": "f", "i": "iu", "b": "b"}


def check_restored(obj: Any, where: str, name: str = "") -> Any:
    """``obj``, restored from a file, once its parameters and learned state are what its
    class declares: a ModelFileError naming ``where`` and the parameter otherwise.

    Parameters go through :func:`~topotorch._params.validate_params` (the rules ``fit``
    checks); learned attributes declared in ``_state_constraints`` must all be there
    (or none: an unfitted estimator) and satisfy their constraints, arrays their dtype
    kind, shape and values; ``"derived"`` attributes are dropped, for the estimator to
    rebuild. Nothing else is checked for a class that declares neither.
    """
    cls = type(obj)
    label = f"{where}: parameter {name + '.' if name else ''}"
    if getattr(cls, "_parameter_constraints", None) and hasattr(obj, "get_params"):
        try:
            params = obj.get_params(deep=False)
        except AttributeError as err:  # stored as bare attributes, without its parameters
            raise ModelFileError(f"{label}{err.name} is missing: not a restorable "
                                 f"{cls.__name__}") from None
        try:
            validate_params(obj, label, params)
        except ConfigError as err:
            raise ModelFileError(str(err)) from None
    declared = getattr(cls, "_state_constraints", None)
    if not declared:
        return obj
    state = vars(obj)
    for key, constraints in declared.items():
        if constraints == DERIVED:
            state.pop(key, None)
    required = [k for k, c in declared.items() if c != DERIVED]
    missing = [k for k in required if k not in state]
    if len(missing) == len(required):
        return obj  # not fitted: it says so where it is used
    if missing:
        raise ModelFileError(f"{label}{missing[0]} is missing (a fitted {cls.__name__} "
                             f"has it)")
    scalars = [k for k in required if not any(isinstance(c, Array) for c in declared[k])]
    for key in scalars:  # the dimensions' sources first
        check_field(state[key], declared[key], f"{label}{key}")
    dims = {}
    for letter, attr in getattr(cls, "_state_dims", {}).items():
        value = state.get(attr)
        dims[letter] = value if isinstance(value, (int, np.integer)) else len(value)
    for key in required:
        if key not in scalars:
            _check_array(state[key], declared[key], dims, f"{label}{key}")
    return obj


def check_field(value: Any, constraints: list, label: str) -> None:
    """A restored value against its declared constraints (those of a parameter): a
    ModelFileError ``<label> must be <what it may be>, got <value>`` otherwise."""
    if not satisfies(value, *constraints):
        got = " ".join(repr(value).split())[:80]
        raise ModelFileError(f"{label} must be {describe(constraints)}, got {got}")


def _dim(entry: int | str, dims: dict) -> tuple[int | None, str | None]:
    """(size, letter to bind) of one declared axis: a size, or a letter not bound yet."""
    if isinstance(entry, int):
        return entry, None
    factor, letter, offset = _DIM.fullmatch(entry).groups()
    if letter not in dims:
        if factor or offset:
            raise ValueError(f"dimension {entry!r} before {letter} is bound")
        return None, letter
    return int(factor or 1) * dims[letter] + int(offset or 0), None


def _check_array(value: Any, constraints: list, dims: dict, label: str) -> None:
    """One restored array against its declared constraints (an Array, or None)."""
    if value is None and None in constraints:
        return
    spec = next(c for c in constraints if isinstance(c, Array))
    want = [_dim(e, dims) for e in spec.shape]
    sizes = tuple(dims.get(e, e) if size is None else size
                  for e, (size, _) in zip(spec.shape, want, strict=True))
    words = f"{spec}" + (f" = {sizes}" if all(isinstance(n, int) for n in sizes) else "")
    if isinstance(value, torch.Tensor):
        value = value.numpy()
    if not isinstance(value, np.ndarray):
        raise ModelFileError(f"{label} must be {words}, got a {type(value).__name__}")
    if value.dtype.kind not in _KINDS[spec.kind]:
        raise ModelFileError(f"{label} must be {words}, got dtype {value.dtype}")
    ok = value.ndim == len(spec.shape)
    for axis, (size, letter) in enumerate(want if ok else []):
        if letter is not None:  # bound here: the first array that has it
            size = dims.setdefault(letter, value.shape[axis])
            ok = ok and size >= 1
        ok = ok and value.shape[axis] == size
    if not ok:
        raise ModelFileError(f"{label} must be {words}, got shape {value.shape}")
    _check_values(value, spec, dims, label)


def _inside(flat: np.ndarray, c: Any) -> np.ndarray:
    """Which entries an Interval holds, as scikit-learn's ``Interval`` decides for one
    value (an open end excludes it, a missing end is infinite, NaN is never held)."""
    left = -np.inf if c.left is None else c.left
    right = np.inf if c.right is None else c.right
    lo = flat >= left if c.closed in ("left", "both") else flat > left
    hi = flat <= right if c.closed in ("right", "both") else flat < right
    return lo & hi


def _check_values(value: np.ndarray, spec: Array, dims: dict, label: str) -> None:
    flat = value.reshape(-1)
    ok = np.ones(flat.shape, dtype=bool)
    words = []
    if spec.values is not None:
        ok &= _inside(flat, spec.values)
        words.append(describe([spec.values]))
    elif spec.kind == "f":
        ok &= np.isfinite(flat)
        words.append("a finite number")
    if spec.below is not None:
        ok &= flat < dims[spec.below]
        words.append(f"< {spec.below}={dims[spec.below]}")
    bad = np.flatnonzero(~ok)
    if bad.size:
        at = tuple(int(i) for i in np.unravel_index(bad[0], value.shape))
        raise ModelFileError(f"{label} entries must each be {' and '.join(words)}, got "
                             f"{flat[bad[0]].item()!r} at {list(at)}")
    if spec.any_finite and value.size and not np.isfinite(flat).any():
        raise ModelFileError(f"{label} must not be all -inf (every weight zero)")
    if spec.lower_factor:
        diag = np.diagonal(value, axis1=-2, axis2=-1)
        upper = np.triu(value, 1)
        bad = np.flatnonzero(~((diag > 0).all(-1) & (upper == 0).all((-2, -1))).reshape(-1))
        if bad.size:
            raise ModelFileError(f"{label} must be lower-triangular with a positive "
                                 f"diagonal (a Cholesky factor); matrix {int(bad[0])} is not")


def save_file(path: str | os.PathLike, kind: str, payload: dict) -> None:
    """Write ``payload`` (plain data after :func:`encode`) atomically."""
    from topotorch._version import __version__
    from topotorch.provenance import environment

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "topotorch_version": __version__,
        "torch_version": str(torch.__version__),
        "numpy_version": str(np.__version__),
        "provenance": environment(),
        "kind": kind,
        "payload": encode(payload),
    }
    with atomic_write(path, "wb") as fh:  # a full disk: DiskFullError, the old file kept
        torch.save(blob, fh)


def _load_error(err: Exception, where: str) -> ModelFileError:
    """The one-line error for a file ``torch.load(weights_only=True)`` refused. Torch's own
    text is not relayed when it is about unpickling: it suggests ``weights_only=False``,
    which would run the code a file holds."""
    text = str(err)
    if isinstance(err, pickle.UnpicklingError) or "weights_only" in text:
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", text)
        if found:
            return ModelFileError(f"{where} holds pickled code ({found.group(1)}), not plain "
                                  "data: it is not loaded (topotorch model files never "
                                  "hold code)")
        return ModelFileError(f"{where} is not a readable topotorch model file (another "
                              "format, or pickled objects that are not plain data): it is "
                              "not loaded")
    first = text.splitlines()[0] if text else ""
    return ModelFileError(f"{where} is not a readable topotorch model file (truncated or "
                          f"another format): {type(err).__name__}: {first}")


def load_file(path: str | os.PathLike, kind: str | None = None) -> dict:
    """Read a file written by :func:`save_file`; clear errors for anything else."""
    path = Path(path)
    if path.is_dir():
        inside = path / "model.pt"
        raise ModelFileError(
            f"model path {path} is a folder, not a model file: give the model file {inside} "
            f"(evaluate.py takes a run folder as run_dir={path})" if inside.is_file() else
            f"model path {path} is a folder, not a model file, and holds no model.pt: give a "
            "model file (a training run's <run folder>/model.pt)")
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist")
    _check_archive(path, path.stat().st_size, str(path))
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for foreign or truncated files
        raise _load_error(err, str(path)) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ModelFileError(f"{path} is not a topotorch model file (no '{FORMAT}' header)")
    return _decode_blob(blob, path, kind)


def _check_archive(source: Any, size: int, where: str) -> None:
    """Refuse an archive whose entries declare more than :data:`MAX_EXPANSION` times its
    size, before torch unpacks them (it allocates what they declare); anything that is
    not a zip archive is left to ``torch.load`` to name."""
    try:
        with zipfile.ZipFile(source) as archive:
            declared = sum(info.file_size for info in archive.infolist())
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        return
    if declared > MAX_EXPANSION * max(size, 1):
        raise ModelFileError(
            f"{where} declares {declared:,} bytes unpacked from {size:,}, more than "
            f"topotorch.io.MAX_EXPANSION={MAX_EXPANSION} times its size: a compressed "
            "archive, not a file torch wrote; it is not loaded")


def _check_depth(payload: Any, where: str) -> None:
    """Refuse a payload nested deeper than :data:`MAX_DEPTH`, walking it without
    recursion (everything after walks it recursively)."""
    todo = [(payload, 1, "")]
    while todo:
        value, depth, top = todo.pop()
        if isinstance(value, dict):
            children = list(value.items())
        elif isinstance(value, (list, tuple)):
            children = [("", v) for v in value]
        else:
            continue
        if depth > MAX_DEPTH:
            raise ModelFileError(f"{where}: {top or 'the payload'} is nested more than "
                                 f"{MAX_DEPTH} levels deep: not a topotorch model file; it "
                                 "is not loaded")
        for key, v in children:
            todo.append((v, depth + 1, top or _child("", key)))


def _decode_blob(blob: dict, path: Path | str, kind: str | None) -> Any:
    """The payload of a loaded file with a ``FORMAT`` header: its version checked and
    brought to the current one (:func:`upgrade`), its kind checked, then restored."""
    version = blob.get("format_version")
    if not _readable(version):
        raise ModelFileError(_version_error(path, version, blob.get("topotorch_version")))
    if kind is not None and blob.get("kind") != kind:
        raise ModelFileError(f"{path} holds a {blob.get('kind')!r}, expected a {kind!r}")
    if "payload" not in blob:
        raise ModelFileError(f"{path}: no payload")
    _check_depth(blob["payload"], str(path))
    try:
        payload = upgrade(blob["payload"], version, blob.get("kind"))
    except Exception as err:  # an earlier version's layout, damaged
        raise ModelFileError(f"{path}: damaged model data of format version {version} "
                             f"({type(err).__name__}: {err})") from None
    bad = _non_finite(payload)
    if bad is not None:
        raise ModelFileError(f"{path}: the model is corrupt: parameter {bad} holds non-finite "
                             "values (NaN or inf); retrain it or restore the file")
    try:
        return decode(payload, str(path))
    except ModelFileError:
        raise
    except Exception as err:  # a component's from_dict meeting damaged data
        raise ModelFileError(
            f"{path}: damaged model data ({type(err).__name__}: {err})"
        ) from None


def _version_error(path: Path | str, version: Any, written_by: Any) -> str:
    from topotorch._version import __version__

    readable = ", ".join(map(str, READABLE_VERSIONS))
    newer = (isinstance(version, int) and not isinstance(version, bool)
             and version > FORMAT_VERSION)
    return (f"{path} has model format version {version!r}"
            + (f" (written by topotorch {written_by})" if isinstance(written_by, str) else "")
            + (", newer than this topotorch" if newer else ", which topotorch does not know")
            + f": topotorch {__version__} reads format versions {readable}")


# ------------------------------------------------------------------ earlier format versions
# The steps below read and rewrite the *stored* form of a payload (what :func:`encode`
# returns: a str-keyed mapping is ``{"__dict__": {...}}``, a component
# ``{"__object__": "module:Class", "data": ...}``, an attribute-dict estimator
# ``{"__estimator__": "module:Class", "state": ...}``), so nothing is imported or
# restored before a file is in the current layout.


def _nodes(value: Any) -> list[dict]:
    """Every mapping of a stored payload."""
    out, todo = [], [value]
    while todo:
        v = todo.pop()
        if isinstance(v, dict):
            out.append(v)
            todo.extend(v.values())
        elif isinstance(v, (list, tuple)):
            todo.extend(v)
    return out


def _fields(node: Any) -> dict | None:
    """The entries of a stored str-keyed mapping (``{"__dict__": {...}}``), or None."""
    if isinstance(node, dict) and isinstance(node.get("__dict__"), dict):
        return node["__dict__"]
    return None


def _stored(mapping: dict) -> dict:
    """A str-keyed mapping of plain values in its stored form."""
    return {"__dict__": dict(mapping)}


def rename_classes(payload: Any, moves: dict[str, str]) -> None:
    """Rename, in place, the classes a stored payload records (``"module:Class"`` ->
    where the class is defined now): what an upgrade step does when a class moves."""
    for node in _nodes(payload):
        for key in ("__object__", "__estimator__"):
            if isinstance(node.get(key), str) and node[key] in moves:
                node[key] = moves[node[key]]


def _rename_params(params: dict, renames: dict[str, str]) -> None:
    for old, new in renames.items():
        if old in params and new not in params:
            params[new] = params.pop(old)


def _trainer_from_params(params: dict, names: tuple[str, ...]) -> None:
    """Device keywords stored as parameters -> the ``trainer`` mapping that replaced them."""
    moved = {k: params.pop(k) for k in names if k in params}
    if moved and params.get("trainer") is None:
        params["trainer"] = _stored(moved)


_GRU_1 = "AutoregressiveSignatureModel"
# "module:class" of a component before -> after it moved (the split of the GRU and the MDN
# into packages, the constant-velocity module): version-1 model files are renamed by it,
# and sweep folders written before the move aggregate through it
MOVED_COMPONENTS = {
    "topotorch.highlevel.autoregressive:AutoregressiveSignatureModel":
        "topotorch.highlevel.autoregressive.estimator:AutoregressiveSignatureModel",
    "topotorch.lowlevel.mdn:ClassConditionedMDN":
        "topotorch.lowlevel.mdn.estimator:ClassConditionedMDN",
    "topotorch.lowlevel.baselines:ConstantVelocity":
        "topotorch.lowlevel.constant_velocity:ConstantVelocity",
}
_HIGHLEVEL_MODULES_1 = {  # high levels whose stored dictionary names no module
    "VOMP": "topotorch.highlevel.vomp",
    "NGram": "topotorch.highlevel.ngram",
    _GRU_1: "topotorch.highlevel.autoregressive.estimator",
}
# a GMM fitted before the basis existed: no basis (the others: the constructor's defaults)
_GMM_BASIS_1 = {"basis": "none", "n_basis": "auto", "basis_candidates": ("none", "bspline")}


def _upgrade_highlevel_1(d: dict) -> None:
    """A high level's ``to_dict`` as version 1 files may hold it."""
    name = d.get("class")
    module = d.get("module")
    if module is None or (name == _GRU_1 and module == "topotorch.highlevel.autoregressive"):
        d["module"] = _HIGHLEVEL_MODULES_1.get(name, module)
    params, fitted = _fields(d.get("params")), _fields(d.get("fitted"))
    if name == _GRU_1:
        if params is not None:
            _rename_params(params, {"seed": "random_state"})
            _trainer_from_params(params, ("accelerator",))
        if fitted is not None:
            fitted.setdefault("best_epoch", -1)  # not recorded
            fitted.setdefault("validation_source", "holdout")  # the only source there was
    elif name == "VOMP" and fitted is not None and "word_concentration" not in fitted:
        # written before the word back-off: the paper's VOMP, beta = inf
        fitted.update(word_concentration=float("inf"), words=[], word_counts=[])


def _upgrade_mdn_1(d: dict) -> None:
    """A ClassConditionedMDN's ``to_dict`` as version 1 files may hold it."""
    params = _fields(d.get("params"))
    if params is not None:
        _rename_params(params, {"lr": "learning_rate", "seed": "random_state"})
        _trainer_from_params(params, ("accelerator", "devices"))


def _upgrade_bundle_1(top: dict) -> None:
    """A ``TopologyInformedPredictor`` file's payload as version 1 wrote it."""
    baselines = _fields(top.get("baselines"))
    if baselines is None:
        top["baselines"] = _stored({})
        baselines = top["baselines"]["__dict__"]
    single = top.pop("baseline", None)  # one naive baseline, before they were named
    if single is not None:
        baselines.setdefault("naive", single)
    if "time_base" not in top:  # kept in the run's config before it had its own entry
        dataset = _fields((_fields((_fields(top.get("meta")) or {}).get("config")) or {})
                          .get("dataset")) or {}
        base = dataset.get("time_base") or "normalized"
        dt = dataset.get("dt") if base == "fixed_rate" else None
        top["time_base"], top["dt"] = base, None if dt is None else float(dt)


def _upgrade_1_to_2(payload: Any, kind: str | None) -> Any:
    """Version 1 -> 2: one layout per component, the current parameter names.

    Version 1 files, written before this reader, may hold: the GRU and the MDN under the
    modules they had before they became packages, constant velocity under
    ``topotorch.lowlevel.baselines``; a high level's dictionary without
    its module; the GRU's ``seed`` and ``accelerator``, the MDN's ``lr``, ``seed``,
    ``accelerator`` and ``devices``; a GRU without ``best_epoch`` and
    ``validation_source`` (-1 and ``"holdout"``, the only source then); a VOMP without
    the word back-off (``beta = inf``, the paper's VOMP); a ClassGMM or NaiveGMM stored
    as its attributes without a basis (``basis="none"``); a model file with one
    ``baseline`` (now ``baselines["naive"]``) and without ``time_base`` (then read from
    the recorded ``dataset`` config, ``normalized`` where it names none).
    """
    rename_classes(payload, MOVED_COMPONENTS)
    for node in _nodes(payload):
        data = _fields(node.get("data")) if "__object__" in node else None
        if data is not None and data.get("format") == "topotorch.highlevel":
            _upgrade_highlevel_1(data)
        elif data is not None and data.get("format") == "topotorch.ClassConditionedMDN":
            _upgrade_mdn_1(data)
        state = _fields(node.get("state")) if "__estimator__" in node else None
        if state is not None and node["__estimator__"] in (
                "topotorch.lowlevel.gmm:ClassGMM", "topotorch.lowlevel.gmm:NaiveGMM"):
            for key, value in _GMM_BASIS_1.items():
                state.setdefault(key, value)
    top = _fields(payload)
    if kind == "TopologyInformedPredictor" and top is not None:
        _upgrade_bundle_1(top)
    return payload


#: The upgrade steps: ``UPGRADES[n]`` turns the stored payload of a version ``n`` file
#: (and its kind) into version ``n + 1``'s. A change to what files hold bumps
#: FORMAT_VERSION and adds the step from the version before (a class that moves:
#: :func:`rename_classes`), with a test that builds a file of that version and loads it.
def _upgrade_2_to_3(payload: Any, kind: str | None) -> Any:
    """Version 2 -> 3: the conditional MDN replaced the whole-trajectory one. Nothing
    stored moves; a file holding the old MDN cannot be brought forward and is refused
    where its class is resolved (:data:`RETIRED_CLASSES`, a line that says to retrain)."""
    return payload


# the settings a version-3 AdaptedGMM held as its own, forwarded to its shared NaiveGMM
_ADAPTED_SHARED_3 = ("covariance", "time_stride", "basis", "n_basis", "reg_covar", "obs_noise",
                     "max_iter", "n_init", "random_state", "n_factors", "pooling",
                     "pooling_kappa", "auto_candidates", "auto_holdout", "basis_candidates")
_NAIVE_GMM = "topotorch.lowlevel.gmm:NaiveGMM"
_ADAPTED = "topotorch.lowlevel.adapted:AdaptedGMM"


def _upgrade_3_to_4(payload: Any, kind: str | None) -> Any:
    """Version 3 -> 4: the adapted expert holds its shared fit's settings as one nested
    estimator, ``shared`` (an unfitted NaiveGMM), instead of as its own parameters. The
    stored settings move into it, with the fitted K as its ``n_components`` (which the
    expert replaces at every fit)."""
    for node in _nodes(payload):
        if node.get("__object__") != _ADAPTED:
            continue
        data = _fields(node.get("data")) or {}
        params, state = _fields(data.get("params")), _fields(data.get("state")) or {}
        if params is None or "shared" in params:
            continue
        settings = {k: params.pop(k) for k in _ADAPTED_SHARED_3 if k in params}
        if state.get("shared_components_") is not None:
            settings["n_components"] = state["shared_components_"]
        params["shared"] = {"__object__": _NAIVE_GMM, "data": _stored(
            {"params": _stored(settings), "state": _stored({})})}
    return payload


UPGRADES: dict[int, Callable[[Any, str | None], Any]] = {1: _upgrade_1_to_2,
                                                        2: _upgrade_2_to_3,
                                                        3: _upgrade_3_to_4}
READABLE_VERSIONS: tuple[int, ...] = (*sorted(UPGRADES), FORMAT_VERSION)


def _readable(version: Any) -> bool:
    return type(version) is int and version in READABLE_VERSIONS  # True is no version


def upgrade(payload: Any, version: int, kind: str | None = None) -> Any:
    """A stored payload of format ``version`` (one of :data:`READABLE_VERSIONS`) brought
    to FORMAT_VERSION by the steps of :data:`UPGRADES`, in order."""
    if not _readable(version):
        raise ModelFileError(_version_error("payload", version, None))
    for step in range(version, FORMAT_VERSION):
        payload = UPGRADES[step](payload, kind)
    return payload


def _non_finite(value: Any, name: str = "") -> str | None:
    """The dotted name of the first stored float array (or learned float, ``..._``) of an
    encoded payload holding NaN or +-inf, or None. -inf is a zero probability where the
    name says ``log``, +inf a relevance factor (the adapted expert's shared end); scores
    and bounds recorded beside the parameters are not checked."""
    if isinstance(value, torch.Tensor):
        if not value.is_floating_point() or bool(torch.isfinite(value).all()):
            return None
        zero_probability = value == -float("inf")
        if "log" in name.rsplit(".", 1)[-1] and bool((torch.isfinite(value)
                                                       | zero_probability).all()):
            return None
        return name or "payload"
    if isinstance(value, float):
        leaf = name.rsplit(".", 1)[-1]
        skip = leaf.startswith("_") or not leaf.endswith("_") or any(
            w in leaf for w in ("score", "bound", "loss", "nll"))
        # an infinite relevance factor is a legitimate one: the shared fit, unadapted
        legit_inf = "relevance" in leaf and value == float("inf")
        return None if skip or legit_inf or np.isfinite(value) else name
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            if (bad := _non_finite(v, f"{name}[{i}]")) is not None:
                return bad
        return None
    if not isinstance(value, dict):
        return None
    if "__items__" in value:  # a mapping with keys that are not str (words)
        for k, v in value["__items__"]:
            if (bad := _non_finite(v, f"{name}[{k!r}]")) is not None:
                return bad
        return None
    for key, v in value.items():
        if any(w in str(key) for w in ("score", "bound", "provenance")):
            continue
        if (bad := _non_finite(v, _child(name, key))) is not None:
            return bad
    return None


# ----------------------------------------------------------------------------- components
COMPONENT = "component"


def save_component(path: str | os.PathLike, component: Any) -> None:
    """Write one component (anything with ``to_dict``/``from_dict``) to its own file."""
    save_file(path, COMPONENT, {"component": component})


def load_component(path: str | os.PathLike, expected: type) -> Any:
    """Read a file written by :func:`save_component`, holding an ``expected`` instance.

    A file of an earlier format version is upgraded as :func:`load_file` does; anything
    else (no header, another kind, another class) is a ModelFileError naming the file.
    """
    path = Path(path)
    where = f"model file {os.fspath(path)!r}"
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ModelFileError(f"{where}: cannot read ({err.strerror})") from None
    _check_archive(io.BytesIO(raw), len(raw), where)
    try:
        data = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a foreign or damaged file
        raise _load_error(err, where) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ModelFileError(f"{where} is not a topotorch model file (no '{FORMAT}' header)")
    obj = _decode_blob(data, where, COMPONENT)
    obj = obj.get("component") if isinstance(obj, dict) else None
    if not isinstance(obj, expected):
        found = type(obj).__name__ if obj is not None else "nothing"
        raise ModelFileError(f"{where}: holds a {found}, not a {expected.__name__}")
    return obj


# ----------------------------------------------------------------------------- model files
TIME_BASES = ("normalized", "index", "fixed_rate")


@dataclass
class ModelBundle:
    """Everything a model file holds: load it with :func:`topotorch.load`.

    Attributes
    ----------
    model : TopologyInformedPredictor
        The fitted predictor (high level, low level, scene, T).
    baselines : dict of str to NaivePredictor
        The baselines trained beside it, by name (``naive``, ``constant_velocity``).
    time_base : str
        How tracks were put on the model's T steps: ``normalized`` (whole track),
        ``index`` or ``fixed_rate`` (one step every ``dt`` seconds).
    dt : float or None
        Seconds per step for ``fixed_rate``; None otherwise.
    meta : dict
        What the run recorded: its configuration, fold, versions.
    """

    model: Any
    baselines: dict[str, Any] = field(default_factory=dict)
    time_base: str = "normalized"
    dt: float | None = None
    meta: dict = field(default_factory=dict)

    @property
    def scene(self):
        """The scene the model was trained in."""
        return self.model.scene_

    @property
    def n_steps(self) -> int:
        """T, the points per trajectory."""
        return int(self.model.n_steps_)
