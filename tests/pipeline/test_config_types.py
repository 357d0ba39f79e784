"""Composition-time type checking: the schemas derived from the components' signatures
type lists, optionals, unions and string choices, so a wrong value fails while Hydra
composes (before any work) with a message naming the key."""

from __future__ import annotations

import pkgutil
import re
import typing
from pathlib import Path
from typing import Literal

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import ListConfig, OmegaConf

from tests.schemas import element, hint, optional, rule
from topotorch.data.eth_ucy import LAYOUTS as ETH_LAYOUTS
from topotorch.data.eth_ucy import SPLITS as ETH_SPLITS
from topotorch.data.splits import SET_SPLITS as SPLITS
from topotorch.pipeline import register
from topotorch.pipeline.schema import (
    CHOICES,
    EvaluationConfig,
    TrainConfig,
    choice_values,
    components,
    schema_for,
)
from topotorch.resources import config_dir

if typing.TYPE_CHECKING:  # a name only type checkers see: get_type_hints fails on it
    from topotorch.topology.scene import Scene

ROOT = Path(__file__).resolve().parents[2]
CONF = config_dir()
STRUCTURES = ("full", "diag", "tied", "spherical", "shrunk", "lowrank")


@pytest.fixture(scope="module")
def train_cfg():
    """compose("train", overrides) inside one Hydra initialisation for the module."""
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="types"):
        yield lambda *overrides: compose("train", overrides=list(overrides))


def _message(err: BaseException) -> str:
    """The text of an exception and everything it was raised from."""
    parts = []
    while err is not None:
        parts.append(str(err))
        err = err.__cause__ or err.__context__
    return "\n".join(parts)


def _schema(option_group: str, option: str) -> type:
    return schema_for(components()[option_group][option], option)


def _structured(option_group: str, option: str):
    return OmegaConf.structured(_schema(option_group, option))


# ------------------------------------------------------------------ typed fields


def test_list_fields_are_typed_lists_of_their_element_type():
    mdn = _structured("lowlevel", "mdn")
    assert isinstance(mdn.hidden_sizes, ListConfig)
    assert OmegaConf.to_container(mdn.hidden_sizes) == [128, 128]  # the tuple, as a list
    assert element(_schema("lowlevel", "mdn"), "hidden_sizes") is int
    mdn.hidden_sizes = ["3"]  # the node converts its elements to the element type
    assert mdn.hidden_sizes == [3] and type(mdn.hidden_sizes[0]) is int
    with pytest.raises(Exception, match="hidden_sizes"):
        mdn.hidden_sizes = ["x"]
    gmm = _structured("lowlevel", "per_class")
    for key in ("auto_candidates", "basis_candidates"):
        assert element(_schema("lowlevel", "per_class"), key) is str
        gmm[key] = [1]
        assert gmm[key] == ["1"] and type(gmm[key][0]) is str
    for option in ("gc", "csv", "toy"):  # SplitSpec.per_class_caps: tuple[int | None, ...]
        split = hint(_schema("dataset", option), "split")
        assert element(split, "per_class_caps") == typing.Optional[int]  # noqa: UP045
        caps = _structured("dataset", option).split
        caps.per_class_caps = [None, "3"]
        assert caps.per_class_caps == [None, 3]
        with pytest.raises(Exception, match="per_class_caps"):
            caps.per_class_caps = ["x"]
    assert element(EvaluationConfig, "snapshot_fractions") is float
    evaluation = OmegaConf.structured(EvaluationConfig)
    evaluation.snapshot_fractions = [1]
    assert type(evaluation.snapshot_fractions[0]) is float
    evaluation.t_obs = [8, "12"]
    assert evaluation.t_obs == [8, 12]
    with pytest.raises(Exception, match="t_obs"):
        evaluation.t_obs = ["eight"]


def test_optional_fields_take_null_and_their_type_only():
    split = hint(_schema("dataset", "toy"), "split")
    assert hint(split, "n_val") == typing.Optional[int]  # noqa: UP045
    toy = _structured("dataset", "toy").split
    toy.n_val = None
    toy.n_val = "16"  # an integer node: the string converted
    assert toy.n_val == 16 and type(toy.n_val) is int
    with pytest.raises(Exception, match="n_val"):
        toy.n_val = "many"
    gmm_schema = _schema("lowlevel", "per_class")
    assert optional(gmm_schema, "total_components")
    assert not optional(gmm_schema, "n_components")
    gmm = _structured("lowlevel", "per_class")
    gmm.total_components = None
    with pytest.raises(Exception, match="n_components"):
        gmm.n_components = None


def test_choice_fields_hold_the_library_constants():
    from topotorch.data.pillars import TIME_BASES as PILLARS_TIME_BASES
    from topotorch.data.toy import TIME_BASES as TOY_TIME_BASES
    from topotorch.evaluation.driver import PROTOCOLS
    from topotorch.io import TIME_BASES
    from topotorch.lowlevel.covariance import STRUCTURES as LIBRARY_STRUCTURES
    from topotorch.lowlevel.gmm import ALLOCATIONS

    gmm, naive = _schema("lowlevel", "per_class"), _schema("baseline", "naive_gmm")
    assert rule(gmm, "allocation").choices == ALLOCATIONS
    for schema in (gmm, naive):
        assert rule(schema, "covariance").choices == (*LIBRARY_STRUCTURES, "auto")
    for option in ("gc", "csv", "atc"):
        assert rule(_schema("dataset", option), "time_base").choices == TIME_BASES
    for option in ("gc", "csv", "atc", "toy", "pillars"):  # every TrajectorySet split
        assert rule(hint(_schema("dataset", option), "split"), "method").choices == SPLITS
    eth = _schema("dataset", "eth_ucy")  # windows at the annotation rate: no time base
    assert rule(hint(eth, "split"), "method").choices == ETH_SPLITS
    assert rule(eth, "layout").choices == ETH_LAYOUTS
    assert rule(_schema("dataset", "toy"), "time_base").choices == TOY_TIME_BASES
    assert rule(_schema("dataset", "pillars"), "time_base").choices == PILLARS_TIME_BASES
    assert hint(TrainConfig, "evaluation") is EvaluationConfig
    assert rule(EvaluationConfig, "protocol").choices == PROTOCOLS
    # the structured configs hold those rules: a value off them is refused, naming the key
    structured = OmegaConf.structured(TrainConfig)
    structured.evaluation.protocol = PROTOCOLS[-1]
    with pytest.raises(Exception, match="protocol"):
        structured.evaluation.protocol = "bogus"
    for cfg, key in ((_structured("lowlevel", "per_class"), "allocation"),
                     (_structured("dataset", "eth_ucy"), "layout")):
        with pytest.raises(Exception, match=key):
            cfg[key] = "bogus"


def test_unions_take_their_types_and_only_the_strings_the_code_takes():
    csv = _structured("dataset", "csv")  # monotone: bool | float | str ("auto")
    for value, held in [(True, True), (False, False), ("auto", "auto"), (0.5, 0.5), (1, 1.0)]:
        csv.monotone = value
        assert csv.monotone == held and type(csv.monotone) is type(held)
    with pytest.raises(Exception, match="monotone"):
        csv.monotone = "banana"
    csv.time = "t"  # a column: an index or a header name
    csv.time = 0
    gmm = _structured("lowlevel", "per_class")  # n_basis: int | str ("auto")
    gmm.n_basis = "16"
    assert gmm.n_basis == 16
    with pytest.raises(Exception, match="n_basis"):
        gmm.n_basis = 2.5
    gmm.pooling_kappa = None  # float | str | None
    gmm.pooling_kappa = 3
    assert gmm.pooling_kappa == 3.0


def test_the_splits_are_those_build_dataset_accepts():
    from topotorch.data.from_tracks import build_dataset
    from topotorch.errors import ConfigError

    with pytest.raises(ConfigError, match=r"split\.method must be"):
        build_dataset([], None, [], split="bogus")
    for split in SPLITS:  # past the split check: the empty track list is what fails
        with pytest.raises(Exception) as info:
            build_dataset([], None, [], split=split)
        assert "split.method must be" not in str(info.value)


def test_gmm_choices_are_what_the_gmm_accepts():
    from topotorch.errors import ConfigError
    from topotorch.lowlevel.gmm import ClassGMM

    gmm = _schema("lowlevel", "per_class")
    for key in ("allocation", "covariance"):
        for value in rule(gmm, key).choices:
            ClassGMM(**{key: value})._validate_params()
        with pytest.raises(ConfigError, match=key):
            ClassGMM(**{key: "bogus"})._validate_params()


def test_every_choices_entry_reads_and_names_a_real_parameter(caplog):
    import inspect

    for target, params in CHOICES.items():
        fn = pkgutil.resolve_name(target)  # "module:attribute", as the table names them
        names = inspect.signature(fn.__init__ if inspect.isclass(fn) else fn).parameters
        for key, entries in params.items():
            assert key in names, f"{target} has no parameter {key}"
            with caplog.at_level("WARNING", logger="topotorch.pipeline.schema"):
                values = choice_values(entries)
            assert values and not caplog.records, f"{target} {key}: {caplog.text}"


# ------------------------------------------------------------------ signatures read


def _component(
    mode: Literal["fast", "exact"] = "fast",
    sizes: tuple[int, ...] = (8, 4),
    scene: Scene | str | None = None,
    limit: int | None = None,
    column: int | str = 0,
    names: list[str] | None = None,
    mapping: dict[str, float] | None = None,
    thing: Scene | None = None,
):
    """A component whose annotations ``typing.get_type_hints`` cannot evaluate."""


def _literal_component(level: Literal["low", "high"] | None = "low", rate: float = 1.0):
    """A component whose annotations ``typing.get_type_hints`` reads."""


def test_string_annotations_that_do_not_evaluate_are_read_leniently():
    with pytest.raises(NameError):
        typing.get_type_hints(_component)
    schema = schema_for(f"{__name__}:_component", "c")
    cfg = OmegaConf.structured(schema)
    assert rule(schema, "mode").choices == ("fast", "exact")
    with pytest.raises(Exception, match="mode"):
        cfg.mode = "slow"
    assert element(schema, "sizes") is int and cfg.sizes == [8, 4]
    cfg.sizes = ["2"]
    assert cfg.sizes == [2]
    cfg.scene = "hall.yaml"  # the Scene object is no config value; the path is
    cfg.scene = None  # optional
    with pytest.raises(Exception, match="limit"):
        cfg.limit = "x"
    cfg.column = "time"
    cfg.column = 3
    cfg.names = ["a"]
    assert element(schema, "names") is str
    cfg.names = [1]
    assert cfg.names == ["1"]
    cfg.mapping = {"a": 1}
    assert cfg.mapping.a == 1.0
    assert hint(schema, "thing") is typing.Any  # no config value is a Scene
    cfg.thing = 3
    cfg.thing = "anything"  # an untyped node: whatever the code gets, it checks itself
    assert cfg.thing == "anything"


def test_literal_annotations_become_checked_choices():
    schema = schema_for(f"{__name__}:_literal_component", "l")
    cfg = OmegaConf.structured(schema)
    assert rule(schema, "level").choices == ("low", "high")
    cfg.level = None
    cfg.level = "high"
    with pytest.raises(Exception, match=r"level.*'low', 'high'"):
        cfg.level = "medium"


# ------------------------------------------------------------------ at composition

WRONG_TYPES = [
    (["lowlevel=mdn", "lowlevel.hidden_sizes=abc"], "lowlevel.hidden_sizes"),
    (["lowlevel=mdn", "lowlevel.hidden_sizes=[64,x]"], "lowlevel.hidden_sizes"),
    (["lowlevel=mdn", "lowlevel.devices=xyz"], "lowlevel.devices"),  # now trainer.devices
    (["trainer.devices=xyz"], "trainer.devices"),
    (["trainer.devices=0"], "trainer.devices"),
    (["trainer.devices=[0,x]"], "trainer.devices"),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y", "dataset.monotone=banana"],
     "dataset.monotone"),
    (["dataset=atc", "dataset.monotone=banana"], "dataset.monotone"),
    (["dataset=gc", "dataset.monotone=banana"], "dataset.monotone"),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y", "dataset.boundary_eps=far"],
     "dataset.boundary_eps"),
    (["dataset=gc", "dataset.split.per_class_caps=[100,many]"],
     "dataset.split.per_class_caps"),
    (["dataset.n=abc"], "dataset.n"),
    (["lowlevel.n_basis=abc"], "lowlevel.n_basis"),
    (["lowlevel.tau=x"], "lowlevel.tau"),
    (["lowlevel.pooling_kappa=x"], "lowlevel.pooling_kappa"),
    (["lowlevel.auto_candidates=full"], "lowlevel.auto_candidates"),
    (["evaluation.t_obs=[a]"], "evaluation.t_obs"),
    (["evaluation.cv_folds=five"], "evaluation.cv_folds"),
]


@pytest.mark.parametrize(("overrides", "key"), WRONG_TYPES, ids=[o[-1] for o, _ in WRONG_TYPES])
def test_a_wrong_type_fails_at_composition_naming_the_key(train_cfg, overrides, key):
    with pytest.raises(ConfigCompositionException) as info:
        train_cfg(*overrides)
    assert key in _message(info.value)


CHOICE_KEYS = [
    (["lowlevel=per_class"], "lowlevel.allocation", ("fixed", "proportional", "bic", "validation")),
    (["lowlevel=per_class"], "lowlevel.covariance", (*STRUCTURES, "auto")),
    ([], "baseline.naive.covariance", (*STRUCTURES, "auto")),
    (["lowlevel=gmm"], "lowlevel.shared.covariance", (*STRUCTURES, "auto")),
    (["lowlevel=auto"], "lowlevel.candidates.per_class.allocation",
     ("fixed", "proportional", "bic", "validation")),
    (["lowlevel=per_class"], "lowlevel.basis", ("none", "bspline", "dct", "auto")),
    (["lowlevel=per_class"], "lowlevel.pooling", ("none", "shrink")),
    (["lowlevel=per_class"], "lowlevel.class_weighting", ("joint", "paper", "tempered")),
    ([], "dataset.time_base", ("normalized", "fixed_rate")),
    (["dataset=gc"], "dataset.time_base", ("normalized", "index", "fixed_rate")),
    (["dataset=pillars"], "dataset.time_base", ("normalized",)),
    (["dataset=gc"], "dataset.split.method", SPLITS),
    (["dataset=atc"], "dataset.split.method", SPLITS),
    (["dataset=eth_ucy"], "dataset.split.method", ETH_SPLITS),
    (["dataset=eth_ucy"], "dataset.layout", ETH_LAYOUTS),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y"], "dataset.split.method", SPLITS),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y"], "dataset.filters",
     ("scene", "paper", "none")),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y"], "dataset.crop",
     ("longest_run", "drop")),
    ([], "evaluation.protocol", ("paper", "future")),
    (["lowlevel=mdn"], "lowlevel.objective", ("marginal", "joint")),
    (["lowlevel=mdn"], "lowlevel.frame", ("auto", "heading", "world")),
    ([], "trainer.logger", ("csv", "tensorboard", "none")),
]
_IDS = [f"{o[0] if o else 'default'}:{k}" for o, k, _ in CHOICE_KEYS]


@pytest.mark.parametrize(("base", "key", "allowed"), CHOICE_KEYS, ids=_IDS)
def test_a_wrong_choice_fails_at_composition_listing_the_allowed_values(
        train_cfg, base, key, allowed):
    with pytest.raises(ConfigCompositionException) as info:
        train_cfg(*base, f"{key}=bogus")
    text = _message(info.value)
    assert key in text and "'bogus'" in text
    for value in allowed:
        assert repr(value) in text
    # the message lists exactly the allowed values, in order
    leaf = key.rpartition(".")[2]
    said = re.search(rf"{leaf}='bogus': {leaf} must be one of ([^\n]*)", text)
    assert said is not None, text
    assert tuple(re.findall(r"'([^']*)'", said.group(1))) == allowed, said.group(0)


@pytest.mark.parametrize(("base", "key", "allowed"), CHOICE_KEYS, ids=_IDS)
def test_every_allowed_choice_composes(train_cfg, base, key, allowed):
    for value in allowed:
        cfg = train_cfg(*base, f"{key}={value}")
        assert OmegaConf.select(cfg, key) == value


VALID = [
    (["lowlevel=per_class", "lowlevel.n_basis=16"], "lowlevel.n_basis", 16),
    (["lowlevel=per_class", "lowlevel.n_basis=auto"], "lowlevel.n_basis", "auto"),
    (["lowlevel=per_class", "lowlevel.tau=0.5"], "lowlevel.tau", 0.5),
    (["lowlevel=per_class", "lowlevel.pooling_kappa=null"], "lowlevel.pooling_kappa", None),
    (["lowlevel=per_class", "lowlevel.auto_candidates=[full,diag]"], "lowlevel.auto_candidates",
     ["full", "diag"]),
    (["lowlevel=mdn", "lowlevel.hidden_sizes=[64,32]"], "lowlevel.hidden_sizes", [64, 32]),
    (["lowlevel=mdn", "lowlevel.rank=4"], "lowlevel.rank", 4),
    (["lowlevel=gmm", "lowlevel.relevance=inf"], "lowlevel.relevance", float("inf")),
    (["lowlevel=adapted", "lowlevel.relevance=inf"], "lowlevel.relevance", float("inf")),
    (["lowlevel=auto", "lowlevel.candidates.gmm.relevance=3"],
     "lowlevel.candidates.gmm.relevance", 3.0),
    (["trainer.devices=auto"], "trainer.devices", "auto"),
    (["trainer.devices=-1"], "trainer.devices", -1),
    (["trainer.devices=2"], "trainer.devices", 2),
    (["trainer.devices=[0,1]"], "trainer.devices", [0, 1]),
    (["trainer.devices='0,1'"], "trainer.devices", "0,1"),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y", "dataset.monotone=auto"],
     "dataset.monotone", "auto"),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y", "dataset.monotone=true"],
     "dataset.monotone", True),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y", "dataset.monotone=0.5"],
     "dataset.monotone", 0.5),
    (["dataset=csv", "dataset.path=[a.csv,b.csv]", "dataset.scene=y", "dataset.crop=null"],
     "dataset.crop", None),
    (["dataset=csv", "dataset.path=x", "dataset.scene=y", "dataset.time=t"], "dataset.time",
     "t"),
    (["dataset=gc", "dataset.crop=null"], "dataset.crop", None),
    (["dataset=eth_ucy", "dataset.frame_step=10"], "dataset.frame_step", 10.0),
    (["dataset=atc", "dataset.monotone=0.2"], "dataset.monotone", 0.2),
    (["evaluation.t_obs=[8]"], "evaluation.t_obs", [8]),
]


@pytest.mark.parametrize(("overrides", "key", "value"), VALID, ids=[o[-1] for o, _, _ in VALID])
def test_valid_values_compose_as_their_type(train_cfg, overrides, key, value):
    cfg = train_cfg(*overrides)
    held = OmegaConf.select(cfg, key)
    held = OmegaConf.to_container(held) if OmegaConf.is_config(held) else held
    assert held == value and type(held) is type(value)


def test_a_device_list_reaches_the_neural_models_through_the_interpolation(train_cfg):
    cfg = train_cfg("lowlevel=mdn", "highlevel=autoregressive", "trainer.devices=[0,1]")
    for key in ("lowlevel", "highlevel"):
        assert OmegaConf.to_container(cfg[key], resolve=True)["trainer"]["devices"] == [0, 1]


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


@pytest.mark.parametrize("group", ["dataset", "highlevel", "lowlevel", "trainer"])
def test_every_option_composes_and_resolves(train_cfg, group):
    base = {"csv": ["dataset.path=x", "dataset.scene=y"],
            "eth_ucy": ["dataset.path=x", "dataset.scene=y"], "atc": ["dataset.paths=x"]}
    for option in _options(group):
        cfg = train_cfg(f"{group}={option}", *base.get(option, []))
        for key in ("dataset", "highlevel", "lowlevel", "baseline", "trainer", "evaluation"):
            OmegaConf.to_container(cfg[key], resolve=True)


def test_every_experiment_and_recipe_composes(train_cfg):
    for option in _options("experiment"):
        cfg = train_cfg(f"experiment={option}")
        OmegaConf.to_container(cfg.lowlevel, resolve=True)
    for option in _options("recipe"):
        train_cfg(f"+recipe={option}")


def test_the_defaults_instantiate_with_plain_values(train_cfg):
    from hydra.utils import instantiate

    cfg = train_cfg("lowlevel.shared.n_basis=16")  # the default expert, the GMM family
    gmm = instantiate(cfg.lowlevel, _convert_="all")
    assert gmm.shared.n_basis == 16 and type(gmm.shared.covariance) is str
    assert type(gmm.shared.auto_candidates) is list and type(gmm.relevance_grid) is list
    per_class = instantiate(train_cfg("lowlevel=per_class", "lowlevel.n_basis=16").lowlevel,
                            _convert_="all")
    assert per_class.n_basis == 16 and type(per_class.covariance) is str
    assert type(per_class.auto_candidates) is list
    naive = instantiate(cfg.baseline.naive, _convert_="all", n_components=7)
    assert naive.n_components == 7


# ------------------------------------------------------------------ --help


def _help(command: str, capsys) -> str:
    """``<command> --help``, run by the command's entry point in this process (test_install
    runs the installed commands' --help each in its own)."""
    from tests.pipeline.test_run import main_in_process

    capsys.readouterr()
    with pytest.raises(SystemExit) as done:
        main_in_process(command, "--help")
    out, err = capsys.readouterr()
    assert done.value.code in (0, None), err
    return out.split("== Config ==")[0]


def test_train_help_lists_the_real_groups_and_options_only(capsys):
    text = _help("train", capsys)
    assert "_schema" not in text
    assert "scenes" not in text
    lines = {line.split(":")[0]: line for line in text.splitlines() if ": " in line}
    groups = [p.name for p in CONF.iterdir() if p.is_dir() and p.name not in ("scenes", "hydra")]
    for group in groups:
        for option in _options(group):
            assert option in lines[group].split(": ")[1].split(", "), (group, option)
    launchers = lines["hydra/launcher"].split(": ")[1].split(", ")
    assert "basic" in launchers and set(_options("hydra/launcher")) <= set(launchers)


def test_evaluate_help_lists_the_dataset_group_only(capsys):
    text = _help("evaluate", capsys)
    assert "_schema" not in text and "scenes" not in text
    assert "dataset: " in text and "lowlevel:" not in text
