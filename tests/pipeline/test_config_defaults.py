"""One set of defaults: every config option that builds a topotorch component gives each
key the value the component's own signature defaults to, so that ``ClassGMM()`` in Python
is ``lowlevel=per_class`` on the command line (and likewise for every estimator and dataset: a
dataset factory's SplitSpec is its config's ``split`` node, each key of it defaulting to
that field of the factory's default split, ``topotorch.data.splits.config_fields``).

Each option of a component group (``conf/<group>/<option>.yaml``) is composed
with Hydra inside ``train.yaml``, so interpolations (``${seed}``, ``${obs_noise}``) are
resolved against the primary config; every ``_target_`` node written out in any other
YAML under ``conf/`` (Hydra callbacks) is read as written. The exceptions are
listed below, each with its reason; an option that pins another recipe on purpose says
which keys it pins, and each of them must really differ.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from topotorch.data.atc import default_atc_scene_path
from topotorch.data.from_tracks import scene_path
from topotorch.data.gc import default_gc_scene_path
from topotorch.data.splits import SplitSpec, config_fields
from topotorch.pipeline import register
from topotorch.pipeline.schema import components
from topotorch.resources import config_dir

CONF = config_dir()

# Keys the pipeline fills in on every run: the component's default has nothing to match.
PIPELINE_SET = {
    "trainer": "the run's Lightning Trainer settings (the primary config's trainer node, "
               "conf/trainer/); the estimator's None means a Trainer of its own settings",
}

# A default of None that stands for the config's value: (target, key) -> (what the
# factory uses for None, why). The config's value must lead to the same thing.
SAME_AS_NONE = {
    ("topotorch.data.gc.make_gc_dataset", "scene"):
        (default_gc_scene_path, "None is the packaged gc scene, which the config names"),
    ("topotorch.data.atc.make_atc_dataset", "scene"):
        (default_atc_scene_path, "None is the packaged atc scene, which the config names"),
}

# Options that pin another recipe than the group's default on purpose (an override, not a
# default): "group/option" -> (the keys pinned to other values, why).
VARIANTS = {
    "lowlevel/gmm_paper": ({"allocation", "covariance", "basis", "pooling"},
                           "the paper's low level, pinned whatever the library's defaults are"),
}

# How each component group is selected on the command line, and where its node lands.
SLOTS = {"dataset": ("dataset", "dataset"), "highlevel": ("highlevel", "highlevel"),
         "lowlevel": ("lowlevel", "lowlevel"), "baseline": ("baseline@baseline.naive",
                                                             "baseline.naive")}


def _options() -> list[str]:
    found = sorted(f"{group}/{p.stem}" for group in components()
                   for p in (CONF / group).glob("*.yaml"))
    return found


def _target(path: str):
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def _parameters(target) -> dict[str, inspect.Parameter]:
    fn = target.__init__ if inspect.isclass(target) else target
    return {p.name: p for p in inspect.signature(fn).parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}


def _same(value, default) -> bool:
    if isinstance(default, tuple):
        default = list(default)
    if isinstance(value, bool) or isinstance(default, bool):
        return type(value) is type(default) and value == default
    return value == default


def mismatches(where: str, node: dict, target_path: str, pinned: set[str] = frozenset(),
               required_given: set[str] = frozenset()) -> list[str]:
    """One line per key of ``node`` that is not its target's signature default (or that
    the target has no parameter for), and per pinned key that is the default after all."""
    target = _target(target_path)
    params = _parameters(target)
    bad = []
    for key, value in node.items():
        if key == "_target_" or key in PIPELINE_SET:
            continue
        if key not in params:
            bad.append(f"{where}: {key}: {target_path} has no parameter of that name")
            continue
        default = params[key].default
        if default is inspect.Parameter.empty:
            continue  # required: the config gives the user's value or ??? (nothing to match)
        if isinstance(value, dict) and "_target_" in value:
            # a nested component (the adapted expert's shared fit): the default None is
            # the component's own default, so the node gives its signature's defaults
            if default is not None:
                bad.append(f"{where}: {key}: a nested node where {target_path} defaults to "
                           f"{default!r}")
            bad += mismatches(f"{where}.{key}", value, value["_target_"])
            continue
        if (target_path, key) in SAME_AS_NONE and default is None:
            used, _ = SAME_AS_NONE[(target_path, key)]
            if scene_path(value).resolve() != Path(used()).resolve():
                bad.append(f"{where}: {key}: {value!r} is not what {target_path} uses for None")
            continue
        if isinstance(default, SplitSpec):  # the split node: field by field
            bad += split_mismatches(f"{where}: {key}", value, default)
            continue
        if key in pinned:
            if _same(value, default):
                bad.append(f"{where}: {key} is listed as pinned but equals the default "
                           f"{default!r}")
            continue
        if not _same(value, default):
            bad.append(f"{where}: {key}: config {value!r}, {target_path} default {default!r}")
    for key, param in params.items():
        if param.default is inspect.Parameter.empty and key not in node \
                and key not in required_given:
            bad.append(f"{where}: {key}: required by {target_path}, missing from the config")
    for key in pinned - set(node):
        bad.append(f"{where}: {key} is listed as pinned but not set")
    return bad


def split_mismatches(where: str, node: dict, default: SplitSpec) -> list[str]:
    """One line per key of a ``split`` node that is not a field the factory's family of
    splits reads, or not the field of its default split."""
    fields = config_fields(default)
    bad = [f"{where}.{k}: not a field the factory's splits read ({', '.join(fields)})"
           for k in node if k not in fields]
    bad += [f"{where}.{k}: config {v!r}, default {getattr(default, k)!r}"
            for k, v in node.items() if k in fields and not _same(v, getattr(default, k))]
    return bad


@pytest.fixture(scope="module")
def composed():
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="defaults"):
        yield lambda *overrides: compose("train", overrides=list(overrides))


def test_every_component_option_is_checked():
    options = _options()
    for group, names in components().items():
        for name in names:
            assert f"{group}/{name}" in options, f"no {group}/{name}.yaml under {CONF}"
    assert set(VARIANTS) <= set(options), set(VARIANTS) - set(options)


@pytest.mark.parametrize("option", _options())
def test_option_keys_are_the_signature_defaults(composed, option):
    group, name = option.split("/")
    choice, where = SLOTS[group]
    cfg = composed(f"{choice}={name}")
    node = OmegaConf.to_container(OmegaConf.select(cfg, where), resolve=True,
                                  throw_on_missing=False)
    target = str(node.get("_target_", ""))
    assert target.startswith("topotorch."), f"{option}: _target_ {target!r}"
    pinned = VARIANTS.get(option, (set(), ""))[0]
    bad = mismatches(option, node, target, pinned)
    assert not bad, "\n".join(bad)


def _target_nodes(data, where: str):
    if isinstance(data, dict):
        if str(data.get("_target_", "")).startswith("topotorch."):
            yield where, data
        for key, value in data.items():
            yield from _target_nodes(value, f"{where}.{key}")
    elif isinstance(data, list):
        for i, value in enumerate(data):
            yield from _target_nodes(value, f"{where}[{i}]")


def test_every_component_option_names_its_target():
    """A reader sees which class or factory a YAML builds: each option of the component
    groups gives its ``_target_`` in the file, the one its schema (``<option>_schema``,
    :func:`components`) is derived from."""
    for option in _options():
        group, name = option.split("/")
        data = yaml.safe_load((CONF / f"{option}.yaml").read_text()) or {}
        target = data.get("_target_")
        assert isinstance(target, str), f"{option}.yaml names no _target_"
        _target(target)  # it imports
        # its own schema, or (a variant of another option) the one it starts from
        names = [name, *(str(d).removesuffix("_schema") for d in data.get("defaults", []))]
        schema = next((components()[group][n] for n in names if n in components()[group]), None)
        if schema is not None:
            assert target == schema.replace(":", "."), (option, target, schema)


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_the_packaged_configs_are_the_registry_of_components(tmp_path, monkeypatch):
    """A config that names its own schema is a component, built by its ``_target_``; one
    that composes another option is not; a component config without a ``_target_`` is
    refused naming its file. Nothing but the YAML files is read."""
    import topotorch.resources
    from topotorch.errors import ConfigError

    target = "topotorch.lowlevel.constant_velocity.ConstantVelocity"
    _write(tmp_path / "lowlevel" / "mine.yaml",
           f"_target_: {target}\ndefaults:\n  - mine_schema\n  - _self_\n")
    _write(tmp_path / "lowlevel" / "alias.yaml",
           f"_target_: {target}\ndefaults:\n  - mine\n  - _self_\n")
    _write(tmp_path / "scenes" / "hall.yaml", "defaults:\n  - hall_schema\n")
    _write(tmp_path / "dataset" / "notes.yaml", "# no config\n")
    monkeypatch.setattr(topotorch.resources, "config_dir", lambda: tmp_path)
    components.cache_clear()
    try:
        assert components() == {
            "lowlevel": {"mine": "topotorch.lowlevel.constant_velocity:ConstantVelocity"}}
        _write(tmp_path / "dataset" / "mine.yaml", "defaults:\n  - mine_schema\n")
        components.cache_clear()
        with pytest.raises(ConfigError, match=r"dataset.mine\.yaml: _target_ None: .*mine_schema"):
            components()
    finally:
        components.cache_clear()


def test_every_component_has_its_schema_in_the_config_store():
    from hydra.core.config_store import ConfigStore

    register()
    stored = ConfigStore.instance().repo
    for group, options in components().items():
        for option, path in options.items():
            node = stored[group][f"{option}_schema.yaml"].node
            assert node._target_ == path.replace(":", "."), (group, option)
    # the options that compose another (a variant, an alias, a wrapper) have no schema
    assert "gmm_paper_schema.yaml" not in stored["lowlevel"]
    assert "adapted_schema.yaml" not in stored["lowlevel"]
    assert set(components()["dataset"]) == {p.stem for p in (CONF / "dataset").glob("*.yaml")}


def test_the_default_expert_is_the_gmm_family_and_adapted_its_alias(composed):
    """``lowlevel=gmm`` (train.yaml's default) is the adapted GMM family; its former name
    ``lowlevel=adapted`` composes to the very same node; ``per_class`` is ClassGMM."""
    family = OmegaConf.to_container(composed().lowlevel)
    assert family["_target_"] == "topotorch.lowlevel.adapted.AdaptedGMM"
    assert family["shared"]["_target_"] == "topotorch.lowlevel.gmm.NaiveGMM"
    for option in ("gmm", "adapted"):
        assert OmegaConf.to_container(composed(f"lowlevel={option}").lowlevel) == family
    per_class = composed("lowlevel=per_class").lowlevel
    assert per_class._target_ == "topotorch.lowlevel.gmm.ClassGMM"


def test_written_target_nodes_are_the_signature_defaults():
    """Nodes that name a topotorch class in the YAML itself (the sweep callbacks; an
    option's own node, whose interpolations resolve in the primary config, is checked
    composed by test_option_keys_are_the_signature_defaults)."""
    options = {f"{option}.yaml" for option in _options()}
    nodes = [found for path in sorted(CONF.rglob("*.yaml"))
             for found in _target_nodes(yaml.safe_load(path.read_text()) or {},
                                        str(path.relative_to(CONF)))
             if found[0] not in options]
    assert nodes, "no _target_ node found: the scan reads nothing"
    bad = []
    for where, node in nodes:
        # a defaults list is Hydra's, not a parameter; an entry placed at "@<param>.<name>"
        # (lowlevel=auto's candidates) fills that parameter from another option, which
        # the composed test above checks with the option's own target
        filled = {str(e).split("@", 1)[1].split(".", 1)[0]
                  for e in node.get("defaults", []) if isinstance(e, str) and "@" in e}
        node = {k: v for k, v in node.items() if k != "defaults"}
        node.update({k: "(from the defaults list)" for k in filled})
        interpolated = [k for k, v in node.items() if isinstance(v, str) and "${" in v
                        and k not in PIPELINE_SET]
        bad += [f"{where}: {k}: an interpolation, not a default" for k in interpolated]
        bad += mismatches(where, {k: v for k, v in node.items()
                                  if k not in interpolated and k not in filled},
                          node["_target_"], required_given=filled)
    assert not bad, "\n".join(bad)


def test_a_changed_default_is_caught():
    """The comparison itself: a config value off the default, an unknown key and a pinned
    key that is the default after all are each reported."""
    node = {"_target_": "topotorch.lowlevel.gmm.ClassGMM", "allocation": "fixed",
            "n_components": 3, "bogus": 1, "pooling": "shrink"}
    bad = mismatches("x", node, node["_target_"], {"pooling"})
    assert len(bad) == 3, bad
    assert any("allocation" in b for b in bad) and any("bogus" in b for b in bad)
    assert any("pooling" in b for b in bad)
    # a dataset's split node, field by field: one off its default, one its splits don't read
    node = {"_target_": "topotorch.data.gc.make_gc_dataset", "root": "r",
            "split": {"method": "random", "n_train": 30, "n_test": 1000, "test_scene": "x"}}
    bad = mismatches("d", node, node["_target_"])
    assert len(bad) == 2, bad
    assert any("split.n_train: config 30" in b for b in bad)
    assert any("split.test_scene: not a field" in b for b in bad)
