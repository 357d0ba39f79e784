"""Structured-config schemas, so that a wrong key, type or choice fails before any work.

The schema of each component option is derived from its target's signature
(:func:`schema_for`): one field per parameter, named, typed and defaulted as the
parameter is, so a config node can only name parameters the component really has and
only give them values it accepts. The annotations are read with
``typing.get_type_hints`` (they are strings under postponed evaluation; one that does
not evaluate is read leniently, an unknown name meaning "untyped"):

- ``int``, ``float``, ``str``, ``bool`` (a path-like reads as ``str``): OmegaConf's own
  typed fields, optional where None is allowed (by the annotation or the default);
- a list, sequence or tuple of those: ``list[T]`` (a tuple default becomes a list); a
  mapping with str keys: ``dict[str, T]``;
- ``Literal[...]``, and a ``str`` the code checks against a set of strings: a
  :class:`RuleNode` that holds those strings only. An estimator declares them in its
  ``_parameter_constraints`` (scikit-learn's ``StrOptions``, :mod:`topotorch._params`),
  which the schema reads (:func:`estimator_choices`); a dataset factory's are in
  :data:`CHOICES`;
- a union of simple types (``int | str``, ``float | str | None``, ``bool | float |
  str``): a :class:`RuleNode` that holds a value of the other types or one of the
  strings the code takes (``"auto"``: an estimator's ``StrOptions``, a dataset
  factory's :data:`CHOICES`); OmegaConf's own unions take any string;
- anything else (a ``Scene`` object, a path or a list of paths): untyped (``Any``),
  left to the component's own checks.

A :class:`RuleNode` is an OmegaConf value node, so every way a value reaches it (the
option's YAML, an experiment, a command-line override, an interpolation) is checked
while Hydra composes, and the error names the key (``full_key: lowlevel.allocation``).
A dataclass ``__post_init__`` would not do: Hydra merges into the schema without ever
instantiating it.
"""

from __future__ import annotations

import builtins
import collections.abc
import dataclasses
import functools
import importlib
import inspect
import logging
import os
import pathlib
import re
import types
import typing
from collections.abc import Callable
from dataclasses import field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf, ValueNode
from omegaconf.base import Metadata
from omegaconf.errors import ValidationError

log = logging.getLogger(__name__)

# ---------------------------------------------------------------- components


@functools.cache
def components() -> dict[str, dict[str, str]]:
    """group -> option -> "module:callable": the components a config can select, read
    from the packaged configs (:func:`topotorch.resources.config_dir`), which are their
    one registry.

    A component's config ``<group>/<option>.yaml`` names its own schema in its defaults
    (``<option>_schema``, put in Hydra's ConfigStore by :func:`register`) and the factory
    or class it builds in its ``_target_``; the schema is derived from that target. A
    config that names no schema of its own is a variant or an alias of another option
    (``lowlevel/gmm_paper``, ``lowlevel/adapted``) or a wrapper of several
    (``lowlevel/auto``): it is no component of its own. The files are read as YAML data:
    nothing is imported or instantiated here.
    """
    import yaml

    from topotorch.errors import ConfigError
    from topotorch.resources import config_dir

    root = config_dir()
    found: dict[str, dict[str, str]] = {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        if folder.name in (*NOT_GROUPS, "hydra"):
            continue
        for path in sorted(folder.glob("*.yaml")):
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
            defaults = data.get("defaults") if isinstance(data, dict) else None
            if not isinstance(defaults, list) or f"{path.stem}_schema" not in defaults:
                continue  # a variant, an alias or no component config at all
            target = data.get("_target_")
            if not isinstance(target, str) or not re.fullmatch(r"[\w.]+\.\w+", target):
                raise ConfigError(f"{path}: _target_ {target!r}: a config that names its "
                                  f"schema ({path.stem}_schema) must name the dotted path "
                                  "of the factory or class it builds in _target_")
            module, _, name = target.rpartition(".")
            found.setdefault(folder.name, {})[path.stem] = f"{module}:{name}"
    return found


# ---------------------------------------------------------------- choices

# The strings a dataset factory's parameter takes where its annotation does not say (a
# plain ``str``, or the ``str`` of a union such as ``int | str``): "module:callable" ->
# parameter -> entries. (The estimators declare theirs once, in their
# ``_parameter_constraints``: :func:`estimator_choices` reads them.)
# An entry is a literal string, None (null is accepted too) or "module:CONSTANT", the
# tuple (or a mapping's keys) that the library module checks the value against, read
# when the schema is built, so the two cannot drift. Where the library checks a literal
# tuple of its own, the tuple is copied below with the place it comes from.
# (A dataset factory's ``split`` node takes the methods of its SplitSpec's family: the
# schema reads them from topotorch.data.splits, not from here: split_schema.)
CROPS = ("longest_run", "drop")  # topotorch.data.filters.CropToRegion (None: no crop)

_BUILT = {  # the datasets built by topotorch.data.from_tracks.build_dataset
    "time_base": ("topotorch.io:TIME_BASES",),
}
_FILTERS = ("topotorch.data.filters:FILTER_PRESETS",)
CHOICES: dict[str, dict[str, tuple]] = {
    "topotorch.data.toy:make_toy_dataset": {"time_base": ("topotorch.data.toy:TIME_BASES",)},
    "topotorch.data.gc:make_gc_dataset": {**_BUILT, "crop": (*CROPS, None)},
    "topotorch.data.csv:make_csv_dataset": {
        **_BUILT, "crop": CROPS, "filters": _FILTERS, "boundary_eps": ("auto",),
        "min_displacement": ("auto",), "min_path_length": ("auto",), "monotone": ("auto",),
    },
    "topotorch.data.atc:make_atc_dataset": _BUILT,
    "topotorch.data.eth_ucy:make_eth_ucy_dataset": {
        "layout": ("topotorch.data.eth_ucy:LAYOUTS",), "frame_step": ("auto",),
    },
    "topotorch.data.pillars:make_pillars_dataset": {
        "time_base": ("topotorch.data.pillars:TIME_BASES",),
    },
}


def _resolve(path: str):
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def choice_values(entries: tuple) -> tuple:
    """The values of :data:`CHOICES` entries, each "module:CONSTANT" read from its module
    (one that cannot be read is logged and left out: its values are then not checked)."""
    out: list = []
    for entry in entries:
        if isinstance(entry, str) and ":" in entry:
            try:
                out.extend(_resolve(entry))
            except (ImportError, AttributeError) as err:
                log.warning("config schema: cannot read %s (%s); its values go unchecked",
                            entry, err)
        else:
            out.append(entry)
    return tuple(dict.fromkeys(out))


def estimator_choices(target: Any) -> dict[str, tuple] | None:
    """parameter -> the strings that an estimator class declares in its
    ``_parameter_constraints`` with ``StrOptions``, in their order, then None where None is
    allowed (:func:`topotorch._params.string_options`); None for a target that declares
    no constraints (a dataset factory: :data:`CHOICES`)."""
    from topotorch._params import string_options

    declared = getattr(target, "_parameter_constraints", None) if inspect.isclass(
        target) else None
    if declared is None:
        return None
    return {key: values for key, rules in declared.items()
            if rules != "no_validation" and (values := string_options(rules))}


# ---------------------------------------------------------------- rule nodes

_INVALID = object()
_TYPE_ORDER = (bool, int, float, str, list)
_TYPE_WORDS = {bool: "true/false", int: "an integer", float: "a number", str: "a string",
               list: "a list of integers"}


@dataclasses.dataclass(frozen=True)
class Rule:
    """What a config value may be: of one of ``types`` (bool, int, float, str; list: a
    list of ints), one of the strings ``choices`` or a string matching ``pattern``;
    ``check`` (the converted value -> what the key must be, or None) adds a condition
    and ``text`` replaces the description. A str in ``types`` takes any string.

    As OmegaConf's typed nodes do, a string spelling a value of the other types is
    converted ("16" to 16 where an integer is allowed), and an integer is a number.
    """

    types: tuple = ()
    choices: tuple = ()
    pattern: str | None = None
    check: Callable[[Any], str | None] | None = None
    text: str | None = None

    def describe(self) -> str:
        if self.text:
            return self.text
        words = [_TYPE_WORDS[t] for t in _TYPE_ORDER if t in self.types]
        words += [repr(c) for c in self.choices]
        if not self.types:
            return "one of " + ", ".join(words)
        return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " or " + words[-1]

    def convert(self, value: Any) -> Any:
        """``value`` as the config holds it; ValueError saying what is allowed if none."""
        out = self._convert(value)
        if out is _INVALID:
            raise ValueError(f"must be {self.describe()}")
        problem = self.check(out) if self.check is not None else None
        if problem:
            raise ValueError(problem)
        return out

    def _convert(self, value: Any) -> Any:
        allowed = self.types
        if isinstance(value, str):
            if value in self.choices or str in allowed:
                return value
            if self.pattern is not None and re.fullmatch(self.pattern, value.strip()):
                return value.strip()
            word = value.strip().lower()
            if bool in allowed and word in ("true", "false"):
                return word == "true"
            for kind in (int, float):
                if kind in allowed:
                    try:
                        return kind(value)
                    except ValueError:
                        pass
            return _INVALID
        if isinstance(value, bool):
            return value if bool in allowed else _INVALID
        if isinstance(value, int):
            return value if int in allowed else float(value) if float in allowed else _INVALID
        if isinstance(value, float):
            return value if float in allowed else _INVALID
        if list in allowed and (isinstance(value, (list, tuple)) or OmegaConf.is_list(value)):
            items = OmegaConf.to_container(value) if OmegaConf.is_list(value) else list(value)
            if all(isinstance(i, int) and not isinstance(i, bool) for i in items):
                return list(items)
        return _INVALID


class RuleNode(ValueNode):
    """An OmegaConf value node holding what its :class:`Rule` allows: every assignment
    (a YAML merge, an override, a resolved interpolation) is converted or rejected with
    a message that names the key and what it takes."""

    def __init__(self, rule: Rule | None = None, value: Any = None, key: Any = None,
                 parent: Any = None, is_optional: bool = True,
                 flags: dict[str, bool] | None = None) -> None:
        self.__dict__["_rule"] = rule if rule is not None else Rule(types=(str,))
        super().__init__(parent=parent, value=value, metadata=Metadata(
            ref_type=str, object_type=None, optional=is_optional, key=key, flags=flags))

    @property
    def rule(self) -> Rule:
        return self.__dict__["_rule"]

    def validate_and_convert(self, value: Any) -> Any:
        if value is None:
            if self._is_optional():
                return None
            raise ValidationError(f"{self._key()} may not be null: it must be "
                                  f"{self.rule.describe()}")
        return self._validate_and_convert_impl(value)

    def _validate_and_convert_impl(self, value: Any) -> Any:
        try:
            return self.rule.convert(value)
        except ValueError as err:
            optional = " (or null)" if self._is_optional() else ""
            raise ValidationError(f"{self._key()}={value!r}: {self._key()} {err}"
                                  f"{optional}") from None

    def _value(self) -> Any:
        value = self.__dict__["_val"]
        return list(value) if isinstance(value, list) else value  # no list shared by two keys

    def __deepcopy__(self, memo: dict) -> RuleNode:
        res = RuleNode(self.rule)
        self._deepcopy_impl(res, memo)
        return res


def rule_field(rule: Rule, default: Any, optional: bool = False) -> Any:
    """A dataclass field whose config node is a :class:`RuleNode` (one per config)."""
    return field(default_factory=lambda: RuleNode(rule, default, is_optional=optional))


def choice_field(default: Any, *entries: Any) -> Any:
    """A dataclass field taking only the strings of :data:`CHOICES`-style ``entries``
    (None among them: null too)."""
    def make() -> RuleNode:  # read when the schema is built, not when this module loads
        values = choice_values(entries)
        rule = Rule(choices=tuple(v for v in values if v is not None))
        return RuleNode(rule, default, is_optional=None in values)

    return field(default_factory=make)


def _check_devices(value: Any) -> str | None:
    if isinstance(value, int) and value != -1 and value < 1:
        return "must be >= 1 (or -1: every device)"
    if isinstance(value, list) and (not value or min(value) < 0):
        return "as a list must name device indices >= 0"
    return None


# Lightning's ``Trainer(devices=...)``: a count, -1 (all), a list of indices, "auto", or
# the same spelled as a string ("2", "-1", "0,1")
DEVICES = Rule(types=(int, list), choices=("auto",), pattern=r"\d+(\s*,\s*\d*)+",
               check=_check_devices,
               text="an integer >= 1, -1 (every device), a list of device indices, "
                    "'auto' or a string such as '0,1'")


# ---------------------------------------------------------------- annotations

_NONE = type(None)
_PATHS = (os.PathLike, pathlib.PurePath)
_SEQUENCES = (list, tuple, collections.abc.Sequence, collections.abc.MutableSequence)
_MAPPINGS = (dict, collections.abc.Mapping, collections.abc.MutableMapping)


class _UnknownMeta(type):
    def __getattr__(cls, name: str) -> type:
        if name.startswith("__"):
            raise AttributeError(name)
        return _Unknown

    def __getitem__(cls, item: Any) -> type:
        return _Unknown


class _Unknown(metaclass=_UnknownMeta):
    """A name an annotation uses that its module does not define at run time."""


class _LenientNames(dict):
    """Names for evaluating one annotation: the module's, then builtins, else unknown."""

    def __init__(self, module_globals: dict) -> None:
        super().__init__()
        self.module_globals = module_globals

    def __missing__(self, key: str) -> Any:
        if key in self.module_globals:
            return self.module_globals[key]
        return getattr(builtins, key, _Unknown)


def _lenient_hint(annotation: Any, module_globals: dict) -> Any:
    """A string annotation evaluated with unknown names (and anything that fails) untyped."""
    if not isinstance(annotation, str):
        return annotation
    try:
        return eval(annotation, {"__builtins__": builtins}, _LenientNames(module_globals))
    except Exception:  # an annotation the schema cannot read is untyped
        return _Unknown


def type_hints(fn: Callable) -> dict[str, Any]:
    """``fn``'s parameter annotations as objects: ``typing.get_type_hints``, or (when a
    name in one of them is not defined at run time) each string read leniently."""
    try:
        return typing.get_type_hints(fn, include_extras=False)
    except Exception:  # NameError, TypeError, ... from a type-checking-only name
        module_globals = getattr(inspect.unwrap(fn), "__globals__", {})
        return {p.name: _lenient_hint(p.annotation, module_globals)
                for p in inspect.signature(fn).parameters.values()
                if p.annotation is not inspect.Parameter.empty}


def _members(hint: Any) -> tuple:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return typing.get_args(hint)
    return (hint,)


def _simple(hint: Any) -> type | None:
    """int, float, str or bool for an annotation a config value can have (paths: str)."""
    if hint in (int, float, str, bool):
        return hint
    kind = typing.get_origin(hint) or hint
    if isinstance(kind, type) and issubclass(kind, _PATHS):
        return str
    return None


def _element(args: tuple) -> Any:
    """The element type of a container of ``args``: one simple type (maybe optional) or Any."""
    kinds, optional = set(), False
    for member in (m for a in args if a is not Ellipsis for m in _members(a)):
        if member is _NONE:
            optional = True
        elif typing.get_origin(member) is typing.Literal:
            kinds.update(type(v) for v in typing.get_args(member) if v is not None)
        else:
            kinds.add(_simple(member))
    if len(kinds) != 1 or None in kinds:
        return Any
    kind = kinds.pop()
    return Optional[kind] if optional else kind  # noqa: UP045 - OmegaConf reads either


def _container(hint: Any) -> Any:
    """``list[T]`` or ``dict[str, T]`` for a sequence or mapping annotation, else None."""
    origin, args = typing.get_origin(hint) or hint, typing.get_args(hint)
    if origin in _SEQUENCES:
        return list[_element(args)]
    if origin in _MAPPINGS and (not args or args[0] in (str, Any)):
        return dict[str, _element(args[1:])]
    return None


def _element_type(container: Any) -> Any:
    return typing.get_args(container)[-1]


def field_spec(hint: Any, default: Any, choices: tuple | Rule | None = None) -> tuple:
    """``(annotation, dataclasses.field)`` of a config field for a parameter annotated
    ``hint`` with ``default`` (MISSING: required); ``choices``: its :data:`CHOICES`
    entries' values, or a :class:`Rule` that replaces what the annotation says."""
    if isinstance(choices, Rule):
        return Any, rule_field(choices, default, optional=default is None)
    optional = default is None
    simple: list = []
    strings: list = []
    containers: list = []
    for member in _members(hint):
        if member is _NONE:
            optional = True
        elif typing.get_origin(member) is typing.Literal:
            for value in typing.get_args(member):
                if value is None:
                    optional = True
                elif isinstance(value, str):
                    strings.append(value)
                else:
                    simple.append(type(value))
        elif (kind := _simple(member)) is not None:
            simple.append(kind)
        elif (kind := _container(member)) is not None:
            containers.append(kind)
        # else: a type no config value has (a Scene, a callable): left to the code
    for value in choices or ():
        if value is None:
            optional = True
        else:
            strings.append(value)
    if isinstance(default, (list, tuple, dict)):
        value = list(default) if isinstance(default, tuple) else default
        made = field(default_factory=lambda v=value: v)
    else:
        made = field(default=default)
    if containers:
        # a str-or-list OmegaConf cannot type; nor a container of Any, which would gain
        # nothing but refuse a whole-node interpolation (``trainer: ${trainer}``)
        if len(containers) > 1 or simple or strings or _element_type(containers[0]) is Any:
            return Any, made
        return (Optional[containers[0]] if optional else containers[0]), made  # noqa: UP045
    kinds = tuple(dict.fromkeys(simple))
    if not strings:
        if len(kinds) == 1:
            return (Optional[kinds[0]] if optional else kinds[0]), made  # noqa: UP045
        if not kinds:
            return Any, made
    types_ = tuple(k for k in _TYPE_ORDER if k in kinds and not (k is str and strings))
    rule = Rule(types=types_, choices=tuple(dict.fromkeys(strings)))
    return Any, rule_field(rule, default, optional)


def split_schema(default: Any, name: str) -> type:
    """The dataclass of a dataset config's ``split`` node for a factory whose default
    split is the SplitSpec ``default``: one field per
    :func:`topotorch.data.splits.config_fields` key, typed as the SplitSpec field and
    defaulted as ``default`` (``method``: the methods of its family)."""
    from topotorch.data.splits import FILE_SPLITS, SET_SPLITS, SplitSpec, config_fields

    hints = typing.get_type_hints(SplitSpec)
    family = SET_SPLITS if default.method in SET_SPLITS else FILE_SPLITS
    hints["method"] = typing.Literal[family]
    fields = [(key, *field_spec(hints[key], getattr(default, key)))
              for key in config_fields(default)]
    return dataclasses.make_dataclass(name, fields)


def schema_for(target_path: str, name: str) -> type:
    """A dataclass with ``_target_`` and one typed field per parameter of the target (a
    dataset factory's SplitSpec: a nested node, :func:`split_schema`)."""
    from topotorch.data.splits import split_parameter

    target = _resolve(target_path)
    fn = target.__init__ if inspect.isclass(target) else target
    hints = type_hints(fn)
    split = split_parameter(fn)
    chosen = estimator_choices(target)
    if chosen is None:
        chosen = {key: choice_values(entries)
                  for key, entries in CHOICES.get(target_path, {}).items()}
    fields: list = [("_target_", str, field(default=target_path.replace(":", ".")))]
    for p in inspect.signature(fn).parameters.values():
        if p.name == "self" or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if split is not None and p.name == split.name:
            node = split_schema(split.default, f"{name}_{p.name}")
            fields.append((p.name, node, field(default_factory=node)))
            continue
        default = MISSING if p.default is inspect.Parameter.empty else p.default
        fields.append((p.name, *field_spec(hints.get(p.name, Any), default,
                                           chosen.get(p.name))))
    return dataclasses.make_dataclass(name, fields)


# ---------------------------------------------------------------- recorded datasets

def dataset_targets() -> dict[str, str]:
    """The dataset factories a model file's recorded config may name, by the exact
    ``_target_`` the packaged dataset configs give them: "module.callable" ->
    "module:callable" (:func:`components`)."""
    return {path.replace(":", "."): path for path in components().get("dataset", {}).values()}


def _plain_values(value: Any, key: str) -> None:
    """Refuse what a recorded dataset node may not hold: a nested ``_target_`` (no
    nested target is allowlisted: no packaged dataset config has one), another Hydra
    key, an interpolation, or anything but plain YAML data."""
    from topotorch.errors import ModelFileError

    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ModelFileError(f"{key}: key {k!r} is not a string")
            if k.startswith("_") and k.endswith("_"):
                raise ModelFileError(f"{key}.{k}: a nested {k} is not rebuilt from a model "
                                     "file")
            _plain_values(v, f"{key}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _plain_values(v, f"{key}[{i}]")
    elif isinstance(value, str):
        if "${" in value:
            raise ModelFileError(f"{key}: {value!r} is an interpolation; a model file "
                                 "records resolved values only")
    elif not (value is None or isinstance(value, (bool, int, float))):
        raise ModelFileError(f"{key}: a {type(value).__name__} is not plain config data")


def _nest_flat_split(kwargs: dict, default: Any) -> dict:
    """``kwargs`` of a dataset config recorded before its split was one node (model files
    written then: ``split`` the method's name, the other fields beside it) with those
    keys gathered into the ``split`` node; any other ``kwargs`` as they are."""
    from topotorch.data.splits import config_fields

    method = kwargs.get("split")
    if isinstance(method, dict):  # the node: a flat key beside it is no parameter
        return kwargs
    flat = {k: kwargs[k] for k in config_fields(default) if k != "method" and k in kwargs}
    if not flat and method is None:
        return kwargs
    out = {k: v for k, v in kwargs.items() if k != "split" and k not in flat}
    out["split"] = {**({} if method is None else {"method": method}), **flat}
    return out


def recorded_dataset(node: Any, where: str) -> tuple[Callable, dict]:
    """The dataset factory and its keyword arguments that a model file's recorded config
    (``meta.config.dataset``) names, checked as data: nothing read from the file is
    imported or instantiated by name.

    The ``_target_`` must be one of :func:`dataset_targets`, exactly; the other keys
    must be keys of that factory's config (its parameters, its ``split`` node of
    SplitSpec fields), with values its schema (:func:`schema_for`) accepts; the split
    becomes the one SplitSpec the factory takes. A file written before the split was a
    node records its fields as flat keys beside the others (``n_train``, and ``split``
    for the method): they are read as that node. Anything else is a one-line
    ModelFileError naming ``where`` and the key.
    """
    from omegaconf.errors import OmegaConfBaseException

    from topotorch.data.splits import as_split, split_parameter
    from topotorch.errors import ConfigError, ModelFileError

    key = "meta.config.dataset"
    if not isinstance(node, dict):
        raise ModelFileError(f"{where}: {key} must be a mapping, got "
                             f"{type(node).__name__}")
    target = node.get("_target_")
    allowed = dataset_targets()
    if not isinstance(target, str) or target not in allowed:
        raise ModelFileError(
            f"{where}: {key}._target_ {target!r} is not one of topotorch's dataset "
            f"factories ({', '.join(allowed)}); pass dataset=<name> to choose one")
    path = allowed[target]
    factory = _resolve(path)
    params = {p.name for p in inspect.signature(factory).parameters.values()
              if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    split = split_parameter(factory)
    kwargs = {k: v for k, v in node.items() if k != "_target_"}
    if split is not None:
        kwargs = _nest_flat_split(kwargs, split.default)
    for k, v in kwargs.items():
        if k not in params:
            raise ModelFileError(f"{where}: {key}.{k} is not a parameter of {target}")
        _plain_values(v, f"{where}: {key}.{k}")
    try:
        checked = OmegaConf.merge(OmegaConf.structured(schema_for(path, "recorded_dataset")),
                                  OmegaConf.create(kwargs, flags={"allow_objects": False}))
        missing = sorted(OmegaConf.missing_keys(checked))
        if missing:
            raise ModelFileError(f"{where}: {key}.{missing[0]} is not recorded (required "
                                 f"by {target})")
        values = OmegaConf.to_container(checked, resolve=False)
    except OmegaConfBaseException as err:
        bad = getattr(err, "full_key", None) or "?"
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ModelFileError(f"{where}: {key}.{bad}: {text}") from None
    values.pop("_target_", None)
    if split is not None:
        try:
            values[split.name] = as_split(values[split.name], split.default)
        except ConfigError as err:
            raise ModelFileError(f"{where}: {key}: {err}") from None
    return factory, values


@dataclasses.dataclass
class TrainerConfig:
    """The Lightning Trainer of the neural models: Trainer keywords (null: the model's),
    ``logger`` and ``options`` (any other Trainer keyword)."""

    accelerator: str = "auto"
    devices: Any = rule_field(DEVICES, 1)  # int, -1, list of indices, 'auto', '0,1'
    strategy: Optional[str] = None  # noqa: UP045
    precision: Any = None
    max_epochs: Optional[int] = None  # noqa: UP045
    gradient_clip_val: Optional[float] = None  # noqa: UP045
    accumulate_grad_batches: Optional[int] = None  # noqa: UP045
    logger: str = choice_field("csv", "topotorch._params:LOGGERS")  # csv | tensorboard | none
    options: dict = field(default_factory=dict)


@dataclasses.dataclass
class EvaluationConfig:
    # paper: all T points | future: the unobserved steps only
    protocol: str = choice_field("paper", "topotorch.evaluation.driver:PROTOCOLS")
    step_fraction: float = 0.05  # horizons at every step_fraction of T ...
    t_obs: Optional[list[int]] = None  # noqa: UP045 - ... or these absolute observed counts
    k: int = 5  # minADE_k / minFDE_k over the top-k components
    n_samples: int = 20  # minADE_N / minFDE_N over N coherent samples (0: off)
    n_resamples: int = 2000  # bootstrap resamples of the paired 95% CIs
    cv_folds: Optional[int] = None  # noqa: UP045 - K-fold cross-validation instead of one split
    topology_metrics: bool = True  # obstacle_cut and class_accuracy
    progress: bool = True
    figures: bool = True
    score_test: bool = True  # false: a search trial, scored on validation only
    snapshot_index: int = 0
    snapshot_fractions: list[float] = field(default_factory=lambda: [0.1, 0.3, 0.5, 0.7, 0.9])


@dataclasses.dataclass
class TrainConfig:
    dataset: Any = dataclasses.MISSING
    highlevel: Any = dataclasses.MISSING
    lowlevel: Any = dataclasses.MISSING
    baseline: Any = dataclasses.MISSING
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    seed: int = 0
    obs_noise: float = 0.1
    save_model: bool = True
    skip_completed: bool = True  # a rerun into a completed run folder keeps it (resumed sweeps)
    optimized_metric: str = "validation.methods.ours.ade.50%"
    name: str = "topotorch"


@dataclasses.dataclass
class EvaluateConfig:
    run_dir: Optional[str] = None  # noqa: UP045
    model_path: Optional[str] = None  # noqa: UP045
    dataset: Any = None
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    seed: int = 0
    obs_noise: float = 0.1
    optimized_metric: str = "validation.methods.ours.ade.50%"


@dataclasses.dataclass
class DescribeConfig:
    dataset: Any = dataclasses.MISSING
    seed: int = 0
    max_per_class: int = 200  # tracks drawn per class in describe.png
    # observed points of the constant-velocity line: null, the dataset's own (ETH/UCY's
    # obs_len), else half of T
    t_obs: Optional[int] = None  # noqa: UP045


# folders of the config directory that hold no config group (scene YAMLs), and the
# groups of Hydra's own that --help lists beside the application's
NOT_GROUPS = ("scenes",)
HYDRA_GROUPS = ("hydra/launcher",)


def config_groups_help(*only: str) -> str:
    """One ``group: option, ...`` line per config group, for ``--help`` (the resolver
    ``${topotorch.config_groups:}`` in the primary configs' ``hydra.help.template``;
    arguments keep only those groups): Hydra's ``$APP_CONFIG_GROUPS`` less the schemas
    (``*_schema``) and the folders that are no group (:data:`NOT_GROUPS`), then
    :data:`HYDRA_GROUPS`."""
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.object_type import ObjectType

    if not GlobalHydra.instance().is_initialized():
        return ""
    loader = GlobalHydra.instance().config_loader()

    def walk(parent: str):
        for group in sorted(loader.list_groups(parent)):
            name = f"{parent}/{group}" if parent else group
            yield name
            yield from walk(name)

    groups = [g for g in walk("") if g.split("/")[0] not in (*NOT_GROUPS, "hydra")]
    lines = []
    for group in [*groups, *HYDRA_GROUPS]:
        if only and group not in only:
            continue
        options = sorted(o for o in loader.get_group_options(group, ObjectType.CONFIG)
                         if not o.endswith("_schema"))
        if options:
            lines.append(f"{group}: {', '.join(options)}")
    return "\n".join(lines)


def register() -> None:
    """Put every schema in Hydra's ConfigStore and the ``--help`` resolver in OmegaConf
    (idempotent)."""
    OmegaConf.register_new_resolver("topotorch.config_groups", config_groups_help,
                                    replace=True)
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="evaluate_schema", node=EvaluateConfig)
    cs.store(name="describe_schema", node=DescribeConfig)
    for group, options in components().items():
        for option, path in options.items():
            try:
                node = schema_for(path, f"{option}_schema")
            except (ImportError, AttributeError) as err:  # an optional component is missing
                log.debug("no schema for %s/%s: %s", group, option, err)
                continue
            cs.store(group=group, name=f"{option}_schema", node=node)
