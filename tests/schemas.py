"""What a config schema declares for a key, read from the schema dataclass itself (its
type hints and field factories) rather than from OmegaConf's node internals: the type a
key is declared with, the element type of a list key, whether it takes null, and the
:class:`~topotorch.pipeline.schema.Rule` of a key held as a ``RuleNode``."""

from __future__ import annotations

import dataclasses
import typing

from topotorch.pipeline.schema import Rule, RuleNode


def hint(schema: type, key: str):
    """The type the schema declares for ``key`` (what OmegaConf types its node by)."""
    return typing.get_type_hints(schema)[key]


def element(schema: type, key: str):
    """The element type of the list (or optional list) the schema declares for ``key``."""
    declared = hint(schema, key)
    if typing.get_origin(declared) is typing.Union:  # Optional[list[...]]
        (declared,) = [m for m in typing.get_args(declared) if m is not type(None)]
    assert typing.get_origin(declared) is list, declared
    (inner,) = typing.get_args(declared)
    return inner


def optional(schema: type, key: str) -> bool:
    """Whether the declared type of ``key`` takes None."""
    return type(None) in typing.get_args(hint(schema, key))


def made_node(schema: type, key: str):
    """What the field's default factory makes for ``key`` (None for a plain default)."""
    field = {f.name: f for f in dataclasses.fields(schema)}[key]
    if field.default_factory is dataclasses.MISSING:
        return None
    return field.default_factory()


def rule(schema: type, key: str) -> Rule:
    """The :class:`Rule` of a key the schema holds as a :class:`RuleNode`."""
    made = made_node(schema, key)
    assert isinstance(made, RuleNode), (key, made)
    return made.rule
