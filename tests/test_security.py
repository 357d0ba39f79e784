"""Files and folders a user is handed are data: a crafted model file or sweep folder runs
nothing.

Each crafted input tries to create a marker file in ``tmp_path``; each test asserts the
one-line refusal (a ModelFileError / DataError, or the CLI's ``error: ...`` line and
exit code 2) and that the marker was not created. ``test_the_crafted_inputs_are_live``
shows that each payload does create its marker when handled the way the code used to
(Hydra's ``instantiate``, ``importlib.import_module``, a walk through module attributes),
so the other tests can fail.
"""

from __future__ import annotations

import base64
import functools
import importlib
import io
import pathlib
import pkgutil
import sys

import numpy as np
import pytest
import torch
import yaml

from topotorch.errors import DataError, ModelFileError


# --------------------------------------------------------------------- crafted inputs
class _Touch:
    """Unpickling this calls ``pathlib.Path(path).touch()``."""

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.path),))


def numpy_load_node(marker: pathlib.Path) -> dict:
    """A dataset node that unpickles a payload touching ``marker``: numpy.load with
    allow_pickle, fed by io.BytesIO and base64.b64decode (plain strings and a bool)."""
    buf = io.BytesIO()
    np.save(buf, np.array([_Touch(marker)], dtype=object), allow_pickle=True)
    blob = base64.b64encode(buf.getvalue()).decode("ascii")
    return {"_target_": "numpy.load", "allow_pickle": True,
            "file": {"_target_": "io.BytesIO",
                     "initial_bytes": {"_target_": "base64.b64decode", "s": blob}}}


def open_node(marker: pathlib.Path) -> dict:
    """An os.system-like target Hydra's blocklist lets through: open(marker, 'w')."""
    return {"_target_": "builtins.open", "file": str(marker), "mode": "w"}


POPEN = "topotorch.provenance:subprocess.Popen"


@functools.cache
def _fitted():
    from topotorch.data.toy import make_toy_dataset
    from topotorch.highlevel.vomp import VOMP
    from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
    from topotorch.predictor import NaivePredictor, TopologyInformedPredictor

    data = make_toy_dataset(60, seed=0, n_steps=10)
    model = TopologyInformedPredictor(VOMP(), ClassGMM(n_components=1)).fit(data.train)
    return model, NaivePredictor(NaiveGMM.matching(model.lowlevel)).fit(data.train)


def model_file(tmp: pathlib.Path, dataset: dict, name: str = "model.pt") -> pathlib.Path:
    """A real model file whose recorded config holds ``dataset`` (plain data: it passes
    ``torch.load(weights_only=True)``)."""
    model, baseline = _fitted()
    path = tmp / name
    model.save(path, baselines={"naive": baseline},
               meta={"config": {"dataset": dataset, "seed": 0}})
    return path


def popen_model_file(tmp: pathlib.Path, marker: pathlib.Path) -> pathlib.Path:
    """A model file whose baseline is a ``subprocess.Popen`` reached through a module
    topotorch imports, its arguments set to touch ``marker``."""
    from topotorch.io import encode

    path = model_file(tmp, {"_target_": "topotorch.data.toy.make_toy_dataset", "n": 60})
    blob = torch.load(path, weights_only=True)
    blob["payload"]["__dict__"]["baselines"]["__dict__"]["naive"] = {
        "__estimator__": POPEN, "state": encode({"args": ["touch", str(marker)]})}
    torch.save(blob, path)
    return path


def sweep_folder(tmp: pathlib.Path, marker: pathlib.Path, module: str) -> pathlib.Path:
    """A finished one-run sweep whose config names a ``_target_`` in ``module``, a module
    shipped inside the folder that touches ``marker`` when imported."""
    from tests.pipeline.test_aggregate import run_metrics, write_run

    sweep = tmp / "sweep"
    config = {"lowlevel": {"_target_": "topotorch.lowlevel.gmm.ClassGMM"},
              "baseline": {"naive": {"_target_": f"{module}.Expert", "n_components": 3}}}
    write_run(sweep, "0", ["seed=0"], run_metrics(0.3), config=config)
    (sweep / f"{module}.py").write_text(
        f"import pathlib\npathlib.Path({str(marker)!r}).touch()\nclass Expert:\n"
        "    def __init__(self, n_components=1):\n        pass\n")
    return sweep


@pytest.fixture
def marker(tmp_path):
    return tmp_path / "marker"


@pytest.fixture
def shipped(monkeypatch, tmp_path):
    """The sweep folder on sys.path and as the working directory, as for
    ``python -m topotorch.cli.aggregate .`` run inside it; the module name is unique."""
    name = f"shipped_{tmp_path.name.replace('-', '_')}"
    monkeypatch.syspath_prepend(str(tmp_path / "sweep"))
    (tmp_path / "sweep").mkdir()
    monkeypatch.chdir(tmp_path / "sweep")
    yield name
    sys.modules.pop(name, None)


def evaluate_cli(path: pathlib.Path, out: pathlib.Path, capsys) -> str:
    """``evaluate.py model_path=<path>`` through the command's own error handler: returns
    its stderr after asserting the exit code 2."""
    from tests.test_bad_inputs import compose_evaluate
    from topotorch.cli._guard import guarded
    from topotorch.pipeline import evaluate

    cfg = compose_evaluate([f"model_path={path}", "evaluation.progress=false",
                            "evaluation.figures=false", "evaluation.n_samples=0",
                            "evaluation.n_resamples=10"])
    with pytest.raises(SystemExit) as info:
        guarded(evaluate, cfg, output_dir=out)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    return err


# --------------------------------------------------------------------- the payloads are live
def test_the_crafted_inputs_are_live(tmp_path, shipped):
    """What the old code did with each input (instantiate, import, walk) runs it."""
    from hydra.utils import instantiate

    import topotorch.provenance

    live = tmp_path / "live"
    live.mkdir()
    instantiate(numpy_load_node(live / "a"), _convert_="all")
    instantiate(open_node(live / "b")).close()
    sweep_folder(tmp_path, live / "c", shipped)
    importlib.import_module(shipped)
    assert sorted(p.name for p in live.iterdir()) == ["a", "b", "c"]
    module, _, qualname = POPEN.partition(":")
    walked = functools.reduce(getattr, qualname.split("."), importlib.import_module(module))
    assert walked is topotorch.provenance.subprocess.Popen


# --------------------------------------------------------------------- model files
def test_a_dataset_target_from_a_model_file_is_never_instantiated(tmp_path, marker, capsys):
    path = model_file(tmp_path, numpy_load_node(marker))
    err = evaluate_cli(path, tmp_path / "eval", capsys)
    assert "model.pt: meta.config.dataset._target_ 'numpy.load' is not one of topotorch's " \
           "dataset factories" in err
    assert not marker.exists(), "the crafted input ran code"


def test_an_os_system_like_target_is_refused(tmp_path, marker, capsys):
    err = evaluate_cli(model_file(tmp_path, open_node(marker)), tmp_path / "eval", capsys)
    assert "meta.config.dataset._target_ 'builtins.open' is not one of" in err
    assert not marker.exists(), "the crafted input ran code"


def test_a_nested_target_inside_an_allowed_factory_is_refused(tmp_path, marker):
    from topotorch.pipeline.schema import recorded_dataset

    node = {"_target_": "topotorch.data.toy.make_toy_dataset", "n": open_node(marker)}
    with pytest.raises(ModelFileError, match=r"m\.pt: meta\.config\.dataset\.n\._target_: "
                                             r"a nested _target_ is not rebuilt"):
        recorded_dataset(node, "m.pt")
    assert not marker.exists(), "the crafted input ran code"


@pytest.mark.parametrize("node, key", [
    ({"_target_": "topotorch.data.toy.make_toy_dataset", "_args_": [1]}, r"\._args_ is not a"),
    ({"_target_": "topotorch.data.toy.make_toy_dataset", "nn": 3}, r"\.nn is not a parameter"),
    ({"_target_": "topotorch.data.toy.make_toy_dataset", "n": "many"}, r"\.n: "),
    ({"_target_": "topotorch.data.toy.make_toy_dataset", "n": "${oc.env:HOME}"},
     r"\.n: .* is an interpolation"),
    ({"_target_": "topotorch.data.toy:make_toy_dataset"}, r"\._target_ .* is not one of"),
    ({"_target_": "topotorch.data.toy.make_toy_trajectories"}, r"\._target_ .* is not one of"),
    ("numpy.load", r" must be a mapping"),
])
def test_a_recorded_dataset_is_checked_against_the_factory(node, key):
    from topotorch.pipeline.schema import recorded_dataset

    with pytest.raises(ModelFileError, match=r"^m\.pt: meta\.config\.dataset" + key) as info:
        recorded_dataset(node, "m.pt")
    assert "\n" not in str(info.value)


def test_a_recorded_allowlisted_dataset_is_rebuilt():
    from topotorch.data.toy import make_toy_dataset
    from topotorch.pipeline.schema import recorded_dataset

    factory, kwargs = recorded_dataset(
        {"_target_": "topotorch.data.toy.make_toy_dataset", "n": "40", "n_steps": 10}, "m.pt")
    assert factory is make_toy_dataset
    assert kwargs["n"] == 40 and kwargs["n_steps"] == 10 and kwargs["split"].test_fraction == 0.2
    assert len(factory(**kwargs).test) == 8


def test_a_popen_qualname_is_refused(tmp_path, marker, capsys):
    import topotorch
    from topotorch.io import resolve_class

    path = popen_model_file(tmp_path, marker)
    with pytest.raises(ModelFileError, match=r"refusing to restore 'topotorch\.provenance:"
                                             r"subprocess\.Popen': not a class defined in "
                                             r"topotorch\.provenance"):
        topotorch.load(path)
    err = evaluate_cli(path, tmp_path / "eval", capsys)
    assert "subprocess.Popen': not a class defined in topotorch.provenance" in err
    with pytest.raises(ModelFileError, match="not a class defined in topotorch.provenance"):
        resolve_class("topotorch.provenance", "subprocess", "f")
    assert not marker.exists(), "the crafted input ran code"


@pytest.mark.parametrize("module, qualname, message", [
    ("topotorch.io", "Path", "not a class defined in topotorch.io"),  # imported, not defined
    ("topotorch.io", "np.ndarray", "not a class defined in topotorch.io"),
    ("topotorch.pipeline.schema", "_Unknown.anything", "does not exist"),  # no __getattr__
    ("os", "system", "not from topotorch or sklearn"),
    ("subprocess", "Popen", "not from topotorch or sklearn"),
    ("sklearn.mixture", "GaussianMixture", "not a class defined in sklearn.mixture"),
    ("sklearn.utils", "Bunch", "not a scikit-learn estimator"),
    ("topotorch.io", "ModelBundle.__class__", "does not exist"),
    ("topotorch.io", "ModelBundle()", "not a module and class name"),
])
def test_only_classes_defined_where_named_resolve(module, qualname, message):
    from topotorch.io import resolve_class

    if module == "sklearn.utils":
        import sklearn.utils

        module = sklearn.utils.Bunch.__module__
    with pytest.raises(ModelFileError, match=message):
        resolve_class(module, qualname, "f")


def test_classes_defined_in_topotorch_and_sklearn_resolve():
    from sklearn.mixture import GaussianMixture

    from topotorch.highlevel.base import HighLevelPredictor
    from topotorch.highlevel.vomp import VOMP
    from topotorch.io import resolve_class

    assert resolve_class("topotorch.highlevel.vomp", "VOMP", "f", base=HighLevelPredictor) is VOMP
    assert resolve_class(GaussianMixture.__module__, "GaussianMixture", "f") is GaussianMixture


def test_an_imported_module_is_trusted_only_for_its_own_subclass_of_the_base(monkeypatch):
    import types

    from topotorch.highlevel.base import HighLevelPredictor
    from topotorch.highlevel.vomp import VOMP
    from topotorch.io import resolve_class

    mod = types.ModuleType("users_own_components")
    exec("class Mine(VOMP):\n    pass\n", {"VOMP": VOMP, "__name__": mod.__name__}, vars(mod))
    mod.Borrowed = VOMP  # defined elsewhere: not reachable through this module
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    assert resolve_class(mod.__name__, "Mine", "f", base=HighLevelPredictor) is mod.Mine
    with pytest.raises(ModelFileError, match="not a class defined in users_own_components"):
        resolve_class(mod.__name__, "Borrowed", "f", base=HighLevelPredictor)
    with pytest.raises(ModelFileError, match="not from topotorch or sklearn"):
        resolve_class(mod.__name__, "Mine", "f")  # no base: no trust


def test_a_legacy_pickle_is_refused_without_torchs_hint(tmp_path, marker):
    import topotorch
    from topotorch.highlevel.base import HighLevelPredictor

    path = tmp_path / "model.pt"
    torch.save({"estimator": _Touch(marker)}, path)
    for load in (topotorch.load, HighLevelPredictor.load):
        with pytest.raises(ModelFileError) as info:
            load(path)
        text = str(info.value)
        assert "model.pt" in text and "holds pickled code (" in text, text
        assert "is not loaded" in text
        assert "weights_only" not in text and "likely succeed" not in text
        assert "\n" not in text
    assert not marker.exists(), "the crafted input ran code"


# --------------------------------------------------------------------- sweep folders
def test_aggregate_imports_nothing_a_sweep_folder_names(tmp_path, marker, shipped, capsys):
    from topotorch.cli.aggregate import main

    sweep = sweep_folder(tmp_path, marker, shipped)
    with pytest.raises(SystemExit) as info:
        main([str(sweep), "--no-figure"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert (f"config.yaml: baseline.naive._target_: '{shipped}.Expert' is not one of "
            "topotorch's components") in err
    assert shipped not in sys.modules
    assert not marker.exists(), "the crafted input ran code"


def test_a_lowlevel_target_that_merely_ends_like_ours_is_not_imported(tmp_path, marker, shipped):
    from topotorch.pipeline.aggregate import load_runs

    sweep = sweep_folder(tmp_path, marker, shipped)
    config = yaml.safe_load((sweep / "0" / ".hydra" / "config.yaml").read_text())
    config["lowlevel"]["_target_"] = f"{shipped}.ClassGMM"
    config["baseline"]["naive"]["_target_"] = "topotorch.lowlevel.gmm.NaiveGMM"
    (sweep / "0" / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    with pytest.raises(DataError, match=rf"lowlevel\._target_: '{shipped}\.ClassGMM' is not"):
        load_runs(sweep)
    assert shipped not in sys.modules
    assert not marker.exists(), "the crafted input ran code"


def test_a_sweep_of_topotorchs_own_components_still_fills_in_their_defaults(tmp_path):
    from topotorch.pipeline.aggregate import baseline_settings

    config = {"lowlevel": {"_target_": "topotorch.lowlevel.gmm.ClassGMM"},
              "baseline": {"constant_velocity": {
                  "_target_": "topotorch.lowlevel.constant_velocity.ConstantVelocity"}}}
    settings = baseline_settings(config, {"baselines": ["constant_velocity"]})
    import inspect

    from topotorch.lowlevel.constant_velocity import ConstantVelocity

    defaults = {k: p.default for k, p in inspect.signature(ConstantVelocity).parameters.items()
                if k not in ("random_state", "seed")}
    assert settings["constant_velocity"] == {
        "_target_": "topotorch.lowlevel.constant_velocity.ConstantVelocity", **defaults}


@pytest.mark.parametrize("option, extra", [
    ("toy", []), ("pillars", []), ("gc", []), ("atc", ["dataset.paths=[a.csv]"]),
    ("csv", ["dataset.path=t.csv", "dataset.scene=s.yaml"]),
    ("eth_ucy", ["dataset.path=obsmat.txt", "dataset.scene=s.yaml"]),
])
def test_every_packaged_dataset_config_as_a_model_file_records_it_is_rebuilt(option, extra):
    from omegaconf import OmegaConf

    from tests.test_bad_inputs import compose_train
    from topotorch.data.splits import SplitSpec
    from topotorch.pipeline.schema import components, recorded_dataset

    recorded = OmegaConf.to_container(compose_train([f"dataset={option}", *extra]).dataset,
                                      resolve=True)  # what train.py writes into meta.config
    factory, kwargs = recorded_dataset(recorded, "m.pt")
    assert factory is pkgutil.resolve_name(components()["dataset"][option])
    spec = kwargs.pop("split")  # the split node, as one SplitSpec
    assert isinstance(spec, SplitSpec) and spec.method == recorded["split"]["method"]
    assert all(getattr(spec, k) == (tuple(v) if isinstance(v, list) else v)
               for k, v in recorded["split"].items())
    assert kwargs == {k: v for k, v in recorded.items() if k not in ("_target_", "split")}


def test_aggregate_resolves_no_interpolation_a_sweep_folder_holds(tmp_path, monkeypatch, capsys):
    """``${oc.env:...}`` in a run's config would put the user's environment into the
    tables and the terminal: the command refuses it in one line, and the value is nowhere."""
    from tests.pipeline.test_aggregate import run_config, run_metrics, write_run
    from topotorch.cli.aggregate import main

    monkeypatch.setenv("SECRET_TOKEN", "s3cr3t-of-the-user")
    monkeypatch.delenv("TOPOTORCH_DEBUG", raising=False)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    config = run_config(0)
    config["baseline"]["naive"]["covariance"] = "${oc.env:SECRET_TOKEN}"
    sweep = tmp_path / "sweep"
    write_run(sweep, "0", ["seed=0"], run_metrics(0.3), config=config)
    with pytest.raises(SystemExit) as info:
        main([str(sweep), "--no-figure"])
    assert info.value.code == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert "0/.hydra/config.yaml: baseline.naive.covariance: '${oc.env:SECRET_TOKEN}'" in err
    assert "s3cr3t" not in out + err
    assert not [p for p in sweep.rglob("*") if p.is_file() and "s3cr3t" in p.read_text()]
