"""Parameter rules declared once: every estimator's ``_parameter_constraints``.

Each estimator states what its hyperparameters may be as data, in scikit-learn's
``_parameter_constraints`` style and with scikit-learn's own constraint vocabulary
(:mod:`sklearn.utils._param_validation`: ``Interval``, ``StrOptions``, ``Options``,
``HasMethods``, ``None``, ``"boolean"``, a type, ...)::

    _parameter_constraints = {
        "epsilon": [Interval(Real, 0, None, closed="left")],
        "word_concentration": [StrOptions({"auto"}), Interval(Real, 0, None, closed="both")],
    }

:func:`validate_params` checks an estimator's parameters against them with
scikit-learn's ``validate_parameter_constraints``; a value that satisfies none of its
parameter's constraints is a one-line :class:`~topotorch.errors.ConfigError` naming the
key and what it may be (``highlevel.epsilon must be a finite number >= 0, got -1.0``).
The config schemas (:mod:`topotorch.pipeline.schema`) read the same declarations: the
strings of a parameter's ``StrOptions`` are the values its config key takes
(:func:`string_options`).

Two rules of this package on top of scikit-learn's:

- a boolean is no number: ``True`` satisfies an ``Interval`` in scikit-learn (``bool``
  is an ``int``), not here; it is a valid value only where a constraint other than an
  ``Interval`` takes it (``"boolean"``);
- options keep their order: ``StrOptions(ordered(ALLOCATIONS))`` lists the allocations
  in messages and in the schema as the tuple does (a set would list them in no fixed
  order).

:class:`ListOf` is the one constraint of its own: a list whose items each satisfy the
given constraints (``auto_candidates``, ``hidden_sizes``). Rules that tie parameters to
each other (``n_basis`` at least the basis' minimum) stay small checks in the
estimator's ``_validate_params``, after these.

:class:`Array` declares a learned array the same way, for what a model file restores
(an estimator's ``_state_constraints``, checked by :mod:`topotorch.io` at load): its
dtype kind, its shape in named dimensions, the values its entries may take.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from numbers import Integral
from typing import Any

import numpy as np
from sklearn.utils._param_validation import (
    Interval,
    InvalidParameterError,
    Options,
    StrOptions,
    _Booleans,
    _InstancesOf,
    _NoneConstraint,
    make_constraint,
    validate_parameter_constraints,
)

from topotorch.errors import ConfigError

__all__ = ["LOGGERS", "SEED", "Array", "ListOf", "describe", "is_integer", "is_whole", "ordered",
           "satisfies", "string_options", "validate_params"]

# a seed: what numpy, torch and scikit-learn's GaussianMixture all take
SEED = Interval(Integral, 0, 2**32 - 1, closed="both")
# the training loggers ``trainer.logger`` names (topotorch._lightning builds them): here,
# where the config schema reads them without importing Lightning
LOGGERS = ("csv", "tensorboard", "none")


def ordered(values: Iterable[str]) -> Any:
    """``values`` as an ordered set (a dict's keys) for ``StrOptions``: messages and the
    config schema then list the options in this order."""
    return dict.fromkeys(values).keys()


def _is_bool(value: Any) -> bool:
    return isinstance(value, (bool, np.bool_))


def _satisfied(constraints: list, value: Any) -> bool:
    """Whether ``value`` satisfies one of ``constraints`` (made ones), a boolean only
    where a constraint other than an Interval takes it."""
    return any(c.is_satisfied_by(value) and not (_is_bool(value) and isinstance(c, Interval))
               for c in constraints)


def satisfies(value: Any, *constraints: Any) -> bool:
    """Whether ``value`` satisfies one of ``constraints`` as a parameter would (a boolean
    is no number): the parameters' rules, for checking data (model file fields)."""
    return _satisfied([make_constraint(c) for c in constraints], value)


def is_integer(value: Any, low: int | None = None) -> bool:
    """Whether ``value`` is an int or a numpy integer (never a boolean), ``>= low`` when
    given: :func:`satisfies` with ``Interval(Integral, low, None)``, for letters and
    counts."""
    # the same test as the Interval, without building one per value (letters are many)
    if type(value) is not int and (_is_bool(value) or not isinstance(value, Integral)):
        return False
    return low is None or value >= low


def is_whole(value: Any) -> bool:
    """Whether ``value`` is an integer or a float of integral value (``3.0``), never a
    boolean: a count given as data (an observed point count, a letter)."""
    return is_integer(value) or (isinstance(value, float) and value.is_integer())


class ListOf(Options):
    """A list or tuple (any sequence but a string) of at least ``min_length`` items, each
    satisfying one of ``constraints`` (scikit-learn constraints, declared as for a
    parameter).

    It extends scikit-learn's ``Options`` only because ``make_constraint`` (which
    ``validate_parameter_constraints`` applies to every declared constraint) takes
    scikit-learn's own constraint classes alone.
    """

    def __init__(self, *constraints: Any, min_length: int = 1) -> None:
        super().__init__(type=Sequence, options=frozenset())
        self.constraints = [make_constraint(c) for c in constraints]
        self.min_length = min_length

    def is_satisfied_by(self, val: Any) -> bool:
        if isinstance(val, (str, bytes)) or not isinstance(val, Sequence):
            return False
        return len(val) >= self.min_length and all(_satisfied(self.constraints, v)
                                                   for v in val)

    def __str__(self) -> str:
        kind = "a non-empty list" if self.min_length == 1 else (
            "a list" if self.min_length < 1 else f"a list of at least {self.min_length} items")
        return f"{kind}, each {describe(self.constraints)}"


_KIND_WORDS = {"f": "a float array", "i": "an integer array", "b": "a boolean array"}


class Array:
    """A learned array as a model file may hold it (an entry of ``_state_constraints``).

    Parameters
    ----------
    kind : {"f", "i", "b"}
        float, integer (signed or unsigned) or boolean dtype.
    shape : tuple
        One entry per axis: an int, or a dimension named by a letter with an optional
        factor and offset (``"K"``, ``"2T"``, ``"T+1"``). A letter is bound by the
        estimator's ``_state_dims`` (the value or the length of an attribute), or else by
        the first array declared with it alone on an axis; every use must agree.
    values : Interval, optional
        What every entry may be (NaN never); ``None``: any finite number.
    below : str, optional
        A dimension every entry must be less than (indices into it).
    any_finite : bool
        At least one entry is finite (log weights that are not all zero weight).
    lower_factor : bool
        Every trailing square matrix is lower-triangular with a positive diagonal (a
        Cholesky factor).
    """

    def __init__(self, kind: str, shape: tuple, values: Interval | None = None,
                 below: str | None = None, any_finite: bool = False,
                 lower_factor: bool = False) -> None:
        self.kind, self.shape, self.values, self.below = kind, tuple(shape), values, below
        self.any_finite, self.lower_factor = any_finite, lower_factor

    def __str__(self) -> str:
        return f"{_KIND_WORDS[self.kind]} of shape ({', '.join(map(str, self.shape))})"


def _number(value: Any) -> str:
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def _interval_words(c: Interval) -> str:
    kind = "an integer" if c.type is Integral else "a number"
    low_closed, high_closed = c.closed in ("left", "both"), c.closed in ("right", "both")
    if c.left is not None and c.right is not None:
        return (f"{kind} in {'[' if low_closed else '('}{_number(c.left)}, "
                f"{_number(c.right)}{']' if high_closed else ')'}")
    if c.left is None and c.right is None:
        return kind
    if c.right is None and high_closed:  # [left, inf]: inf itself included
        return f"{kind} in {'[' if low_closed else '('}{_number(c.left)}, inf]"
    if c.left is None and low_closed:
        return f"{kind} in [-inf, {_number(c.right)}{']' if high_closed else ')'}"
    finite = "a finite number" if kind == "a number" else kind  # open ends exclude inf
    if c.right is None:
        return f"{finite} {'>=' if low_closed else '>'} {_number(c.left)}"
    return f"{finite} {'<=' if high_closed else '<'} {_number(c.right)}"


_TYPE_WORDS = {str: "a string", dict: "a dict", list: "a list", Mapping: "a mapping"}


def _words(c: Any) -> list[str]:
    """What one made constraint allows, as phrases (an options constraint: one each)."""
    if isinstance(c, Interval):
        return [_interval_words(c)]
    if isinstance(c, Options) and not isinstance(c, ListOf):
        return [repr(o) for o in c.options]
    if isinstance(c, _NoneConstraint):
        return ["None"]
    if isinstance(c, _Booleans):
        return ["True or False"]
    if isinstance(c, _InstancesOf):
        return [_TYPE_WORDS.get(c.type, f"a {getattr(c.type, '__name__', c.type)}")]
    return [str(c)]


def describe(constraints: list) -> str:
    """What a parameter with these constraints may be, in words: ``"'observed' or
    'all'"``, ``"an integer >= 1 or None"``, ``"one of 'fixed', 'bic' or 'validation'"``.
    Hidden constraints are not named."""
    made = [make_constraint(c) for c in constraints]
    made = [c for c in made if not c.hidden]
    words = [w for c in made for w in _words(c)]
    if not words:
        return "something else"
    text = words[0] if len(words) == 1 else ", ".join(words[:-1]) + " or " + words[-1]
    only_options = all(isinstance(c, Options) and not isinstance(c, ListOf) for c in made)
    return f"one of {text}" if only_options and len(words) > 2 else text


def string_options(constraints: list) -> tuple:
    """The strings a parameter's ``StrOptions`` allow, in their order, then None when None
    is allowed too; empty when neither (what the config schema makes a choice field, or
    an optional one, of)."""
    made = [make_constraint(c) for c in constraints]
    strings: list = []
    for c in made:
        if isinstance(c, StrOptions):
            values = c.options
            strings += sorted(values) if isinstance(values, (set, frozenset)) else list(values)
    allows_none = any(isinstance(c, _NoneConstraint) for c in made)
    return (*dict.fromkeys(strings), *((None,) if allows_none else ()))


def validate_params(estimator: Any, where: str, params: Mapping | None = None) -> None:
    """Check ``params`` (default: ``estimator.get_params(deep=False)``) against
    ``estimator._parameter_constraints`` with scikit-learn's
    ``validate_parameter_constraints``, one parameter at a time.

    ``where`` starts the message (``"highlevel."``, ``"ClassGMM: "``). The first value
    that satisfies none of its constraints is a one-line ConfigError:
    ``<where><key> must be <what it may be>, got <value>``.
    """
    declared = getattr(estimator, "_parameter_constraints", {})
    params = estimator.get_params(deep=False) if params is None else params
    caller = type(estimator).__name__
    for key, value in params.items():
        constraints = declared.get(key)
        if constraints is None or constraints == "no_validation":
            continue
        try:
            if _is_bool(value) and not _satisfied([make_constraint(c) for c in constraints],
                                                  value):
                raise InvalidParameterError(f"{key}: a boolean is no number")
            validate_parameter_constraints({key: constraints}, {key: value}, caller)
        except InvalidParameterError:
            got = " ".join(repr(value).split())
            raise ConfigError(f"{where}{key} must be {describe(constraints)}, "
                              f"got {got}") from None
