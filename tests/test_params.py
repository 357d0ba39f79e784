"""Parameter rules declared once: each estimator's ``_parameter_constraints`` (scikit-learn's
constraint vocabulary, :mod:`topotorch._params`) is what its ``_validate_params`` checks and
what the config schema reads."""

from __future__ import annotations

import inspect
import pkgutil
from numbers import Integral, Real
from typing import ClassVar

import numpy as np
import pytest
from omegaconf import OmegaConf
from sklearn.base import clone
from sklearn.utils._param_validation import (
    Interval,
    StrOptions,
    generate_invalid_param_val,
    make_constraint,
)

from tests.schemas import made_node, rule
from topotorch._params import (
    ListOf,
    describe,
    is_integer,
    ordered,
    satisfies,
    string_options,
    validate_params,
)
from topotorch.errors import ConfigError
from topotorch.highlevel import VOMP, NGram
from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel
from topotorch.highlevel.prior import FrequencyPrior
from topotorch.lowlevel import ClassGMM, ConstantVelocity, LinearExtrapolation, NaiveGMM
from topotorch.lowlevel.adapted import AdaptedGMM
from topotorch.lowlevel.agent_centric import AgentCentric
from topotorch.lowlevel.mdn import ConditionalMDN, NaiveMDN
from topotorch.pipeline.schema import RuleNode, components, schema_for
from topotorch.selection import ExpertChoice


def _classes(*groups: str) -> list:
    """The estimator classes of the packaged config groups (their one registry)."""
    return [pkgutil.resolve_name(path) for group in groups
            for path in components()[group].values()]


HIGH = _classes("highlevel")
LOW = _classes("lowlevel", "baseline")
ESTIMATORS = HIGH + LOW


def test_the_estimators_are_read_from_the_packaged_configs():
    assert set(HIGH) == {VOMP, NGram, FrequencyPrior, AutoregressiveSignatureModel}
    assert set(LOW) == {ClassGMM, NaiveGMM, AdaptedGMM, ConditionalMDN, NaiveMDN,
                        ConstantVelocity, LinearExtrapolation, AgentCentric}


def _new(cls):
    return ExpertChoice({"per_class": ClassGMM()}) if cls is ExpertChoice else cls()


def _prefix(cls) -> str:
    """How a message names a key: the high level's config key, an expert's class."""
    return "highlevel." if cls in HIGH else f"{cls.__name__}: "


def _bad_values(constraints: list) -> list:
    """Values that satisfy none of ``constraints``: scikit-learn's invalid value of each
    constraint where it has one (and no other constraint takes it), an object nothing
    takes, and a boolean wherever no constraint is a boolean one."""
    made = [make_constraint(c) for c in constraints]
    out = [object()]
    for c in made:
        try:
            value = generate_invalid_param_val(c)
        except NotImplementedError:
            continue
        if not any(other.is_satisfied_by(value) for other in made):
            out.append(value)
    if not any(c.is_satisfied_by(True) and not isinstance(c, Interval) for c in made):
        out.append(True)
    return out


def _cases():
    for cls in [*ESTIMATORS, ExpertChoice]:
        for key, constraints in cls._parameter_constraints.items():
            for i, value in enumerate(_bad_values(constraints)):
                yield pytest.param(cls, key, value, id=f"{cls.__name__}-{key}-{i}")


@pytest.mark.parametrize(("cls", "key", "value"), list(_cases()))
def test_a_value_off_the_constraints_is_a_config_error_naming_the_key(cls, key, value):
    est = _new(cls)
    setattr(est, key, value)
    with pytest.raises(ConfigError) as info:
        est._validate_params()
    text = str(info.value)
    where = "ExpertChoice: " if cls is ExpertChoice else _prefix(cls)
    assert text.startswith(f"{where}{key} must be "), text
    assert "\n" not in text
    assert text.endswith(f"got {' '.join(repr(value).split())}"), text


@pytest.mark.parametrize("cls", ESTIMATORS, ids=lambda c: c.__name__)
def test_every_parameter_is_declared_once_and_the_defaults_satisfy_it(cls):
    names = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    assert sorted(cls._parameter_constraints) == sorted(names)
    est = cls()
    est._validate_params()
    twin = clone(est)
    assert type(twin) is cls and twin.get_params() == est.get_params()


def test_expert_choice_declares_its_candidates():
    choice = ExpertChoice({"per_class": ClassGMM(n_components=2), "naive": NaiveGMM()})
    choice._validate_params()
    twin = clone(choice)
    assert list(twin.candidates) == ["per_class", "naive"]
    assert twin.candidates["per_class"].n_components == 2 and \
        twin.candidates["per_class"] is not choice.candidates["per_class"]
    with pytest.raises(ConfigError, match="ExpertChoice: candidates must name at least one"):
        ExpertChoice({})._validate_params()
    with pytest.raises(ConfigError, match=r"ExpertChoice: candidates\.x must be an object "
                                          r"implementing 'fit' and 'posterior', got 3"):
        ExpertChoice({"x": 3})._validate_params()


@pytest.mark.parametrize(("est", "message"), [
    (VOMP(epsilon=-1.0), "highlevel.epsilon must be a finite number >= 0, got -1.0"),
    (VOMP(word_concentration="big"),
     "highlevel.word_concentration must be 'auto' or a number in [0, inf], got 'big'"),
    (VOMP(candidates="bogus"), "highlevel.candidates must be 'observed' or 'all', got 'bogus'"),
    (NGram(n=True), "highlevel.n must be an integer >= 1, got True"),
    (AutoregressiveSignatureModel(num_threads=0),
     "highlevel.num_threads must be an integer >= 1 or None, got 0"),
    (ClassGMM(allocation="bogus"), "ClassGMM: allocation must be one of 'fixed', "
     "'proportional', 'bic' or 'validation', got 'bogus'"),
    (ClassGMM(auto_candidates=("full", "bogus")), "ClassGMM: auto_candidates must be a "
     "non-empty list, each one of 'full', 'diag', 'tied', 'spherical', 'shrunk' or "
     "'lowrank', got ('full', 'bogus')"),
    (NaiveGMM(n_init=0), "NaiveGMM: n_init must be an integer >= 1, got 0"),
    (AdaptedGMM(relevance=-1), "AdaptedGMM: relevance must be 'auto' or a number in "
     "[0, inf], got -1"),
    (ConditionalMDN(absolute="yes"),
     "ConditionalMDN: absolute must be True or False, got 'yes'"),
    (ConditionalMDN(hidden_sizes=(64, 0)), "ConditionalMDN: hidden_sizes must be a "
     "list, each an integer >= 1, got (64, 0)"),
    (LinearExtrapolation(n_fit=1), "LinearExtrapolation: n_fit must be an integer >= 2 or "
     "None, got 1"),
    (ConstantVelocity(random_state=-1),
     "ConstantVelocity: random_state must be an integer in [0, 4294967295], got -1"),
])
def test_the_messages_say_what_the_key_may_be(est, message):
    with pytest.raises(ConfigError) as info:
        est._validate_params()
    assert str(info.value) == message


def test_rules_that_tie_parameters_together_are_checked_after_the_constraints():
    with pytest.raises(ConfigError, match="ClassGMM: n_basis must be >= 4 for basis='bspline'"):
        ClassGMM(basis="bspline", n_basis=2)._validate_params()
    with pytest.raises(ConfigError, match="NaiveGMM: basis='dct' cannot be combined with "
                                          "time_stride=2"):  # the adapted expert's shared fit
        AdaptedGMM(shared=NaiveGMM(basis="dct", time_stride=2))._validate_params()


def test_numpy_scalars_pass_and_booleans_are_no_numbers():
    ClassGMM(n_components=np.int64(2), reg_covar=np.float64(1e-5))._validate_params()
    VOMP(word_concentration=np.inf, epsilon=0)._validate_params()
    for est in (ClassGMM(reg_covar=True), VOMP(max_context=False), NGram(k=np.True_)):
        with pytest.raises(ConfigError, match="must be"):
            est._validate_params()
    VOMP(length_prior=np.False_)._validate_params()  # a boolean where one is declared


# ------------------------------------------------------------------ the constraints read


def test_describe_and_string_options_keep_the_declared_order():
    rules = [StrOptions(ordered(("fixed", "proportional", "bic")))]
    assert describe(rules) == "one of 'fixed', 'proportional' or 'bic'"
    assert string_options(rules) == ("fixed", "proportional", "bic")
    rules = [Interval(Real, 0, None, closed="left"), StrOptions({"auto"}), None]
    assert describe(rules) == "a finite number >= 0, 'auto' or None"
    assert string_options(rules) == ("auto", None)
    assert string_options([Interval(Integral, 1, None, closed="left"), None]) == (None,)
    assert string_options([Interval(Integral, 1, None, closed="left")]) == ()
    assert string_options([StrOptions({"b", "a"})]) == ("a", "b")  # a set: sorted
    assert describe([ListOf(Interval(Integral, 1, None, closed="left"), min_length=0)]) == \
        "a list, each an integer >= 1"


class _Estimator:
    """A component whose string options come from its constraints alone."""

    _parameter_constraints: ClassVar[dict] = {
        "mode": [StrOptions(ordered(("fast", "exact")))],
        "rate": [Interval(Real, 0, None, closed="left"), StrOptions({"auto"})],
        "count": [Interval(Integral, 1, None, closed="left"), None],
    }

    def __init__(self, mode: str = "fast", rate: float | str = "auto", count: int = 1):
        self.mode, self.rate, self.count = mode, rate, count


def test_the_schema_reads_the_string_options_from_the_estimator(monkeypatch):
    schema = schema_for(f"{__name__}:_Estimator", "e")
    cfg = OmegaConf.structured(schema)
    assert rule(schema, "mode").choices == ("fast", "exact")
    cfg.mode = "exact"
    with pytest.raises(Exception, match=r"mode.*'fast', 'exact'"):
        cfg.mode = "slow"
    cfg.rate = 0.5
    cfg.rate = "auto"
    with pytest.raises(Exception, match="rate"):
        cfg.rate = "fast"
    cfg.count = None  # None is declared
    assert cfg.count is None
    # a changed declaration is what the schema then holds: no table of its own
    monkeypatch.setitem(VOMP._parameter_constraints, "candidates",
                        [StrOptions(ordered(("observed", "all", "some")))])
    vomp = schema_for(components()["highlevel"]["vomp"], "v")
    assert rule(vomp, "candidates").choices == ("observed", "all", "some")
    OmegaConf.structured(vomp).candidates = "some"


def _estimator_paths():
    for group in ("highlevel", "lowlevel", "baseline"):
        for option, path in components()[group].items():
            yield pytest.param(path, id=f"{group}/{option}")


@pytest.mark.parametrize("path", list(_estimator_paths()))
def test_every_string_option_of_an_estimator_is_its_schema_choice(path):
    module, _, name = path.partition(":")
    cls = getattr(__import__(module, fromlist=[name]), name)
    schema = schema_for(path, "s")
    cfg = OmegaConf.structured(schema)
    declared = {k: string_options(v) for k, v in cls._parameter_constraints.items()}
    for key, values in declared.items():
        node = made_node(schema, key)
        strings = tuple(v for v in values if v is not None)
        if strings:
            assert isinstance(node, RuleNode) and node.rule.choices == strings, key
        else:
            assert not isinstance(node, RuleNode) or not node.rule.choices, key
        if None in values and not OmegaConf.is_config(cfg[key]):
            cfg[key] = None  # a key that takes None
            assert cfg[key] is None, key


def test_a_bad_string_option_fails_at_composition_listing_the_declared_ones():
    from hydra import compose, initialize_config_dir
    from hydra.errors import ConfigCompositionException

    from topotorch.pipeline import register
    from topotorch.resources import config_dir

    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3",
                               job_name="params"):
        for key, allowed in (("highlevel.candidates", ("observed", "all")),
                             ("highlevel.word_concentration", ("auto",))):
            with pytest.raises(ConfigCompositionException) as info:
                compose("train", overrides=[f"{key}=bogus"])
            err, text = info.value, []
            while err is not None:
                text.append(str(err))
                err = err.__cause__ or err.__context__
            text = "\n".join(text)
            assert key in text and all(repr(v) in text for v in allowed), text
        cfg = compose("train", overrides=["highlevel.word_concentration=inf"])
        assert cfg.highlevel.word_concentration == float("inf")


def test_validate_params_checks_given_params_against_the_declared_ones():
    class Thing:
        _parameter_constraints: ClassVar[dict] = {"n": [Interval(Integral, 1, None,
                                                                 closed="left")],
                                                  "free": "no_validation"}

    validate_params(Thing(), "x.", {"n": 3, "free": object(), "undeclared": -1})
    with pytest.raises(ConfigError, match=r"^x\.n must be an integer >= 1, got 0$"):
        validate_params(Thing(), "x.", {"n": 0})


@pytest.mark.parametrize("low", [None, 0, 1, -5])
def test_is_integer_is_the_integral_interval(low):
    """The letters' and counts' test is an Interval(Integral, low, None) of the
    parameters' rules (a boolean is no number), checked without building one."""
    closed = "neither" if low is None else "left"
    rule = Interval(Integral, low, None, closed=closed)
    for v in (0, 1, -3, 5, 10**30, -10**30, True, False, np.True_, np.int64(4), np.int8(-2),
              np.uint8(3), 3.0, 2.5, np.float64(2.0), "3", None, [1]):
        assert is_integer(v, low) == satisfies(v, rule), (v, low)
