"""One persistence path: every component through to_dict / from_dict and topotorch.io."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

import topotorch
from topotorch.data import make_toy_dataset
from topotorch.errors import ModelFileError
from topotorch.highlevel import VOMP, HighLevelPredictor, NGram
from topotorch.io import (
    COMPONENT,
    FORMAT,
    FORMAT_VERSION,
    READABLE_VERSIONS,
    ModelBundle,
    encode,
    load_component,
    load_file,
    resolve_class,
    save_component,
    save_file,
)
from topotorch.lowlevel import AdaptedGMM, ClassGMM, ConstantVelocity, NaiveGMM
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(150, seed=4, n_steps=20)


@pytest.mark.parametrize("make", [lambda: ClassGMM(allocation="fixed", covariance="full",
                                                   basis="none", n_components=2),
                                  lambda: NaiveGMM(covariance="full", basis="none"),
                                  ConstantVelocity])
def test_every_expert_round_trips_through_to_dict(make, toy, tmp_path):
    expert = make().fit(toy.train.trajectories, toy.train.words)
    twin = type(expert).from_dict(expert.to_dict())
    assert twin.get_params() == expert.get_params()
    save_file(tmp_path / "e.pt", "test", {"expert": expert})
    back = load_file(tmp_path / "e.pt", "test")["expert"]
    Y = toy.test.trajectories[:5]
    for other in (twin, back):
        a, b = expert.posterior(Y, 8), other.posterior(Y, 8)
        np.testing.assert_array_equal(a.log_weights, b.log_weights)
        np.testing.assert_array_equal(a.means, b.means)
        np.testing.assert_array_equal(a.covs, b.covs)


def _write(path, version, kind, stored) -> None:
    """A file of format ``version`` holding ``stored`` (a payload in its stored form)."""
    torch.save({"format": FORMAT, "format_version": version, "topotorch_version": "0.1.0",
                "kind": kind, "payload": stored}, path)


def _same_posteriors(a, b, Y, t) -> None:
    pa, pb = a.posterior(Y, t), b.posterior(Y, t)
    np.testing.assert_array_equal(pa.log_weights, pb.log_weights)
    np.testing.assert_array_equal(pa.means, pb.means)
    np.testing.assert_array_equal(pa.covs, pb.covs)


def test_the_versions_read_are_the_current_one_and_those_with_an_upgrade_step(tmp_path):
    assert READABLE_VERSIONS == (1, 2, 3, 4) and FORMAT_VERSION == 4
    save_file(tmp_path / "f.pt", "test", {"x": 1})
    assert torch.load(tmp_path / "f.pt", weights_only=True)["format_version"] == FORMAT_VERSION


def test_a_version_1_model_file_loads_as_the_current_one(toy, tmp_path):
    """Version 1: one ``baseline``, the time base in the recorded config, a VOMP written
    before the word back-off and its dictionary without its module."""
    model = TopologyInformedPredictor(VOMP(word_concentration=math.inf),
                                      ClassGMM(allocation="fixed", covariance="full",
                                               basis="none", n_components=2)).fit(toy.train)
    naive = NaivePredictor(NaiveGMM(covariance="full", basis="none")).fit(toy.train)
    config = {"dataset": {"time_base": "fixed_rate", "dt": 0.4}}
    model.save(tmp_path / "v2.pt", baselines={"naive": naive}, meta={"config": config},
               time_base="fixed_rate", dt=0.4)
    high = model.highlevel.to_dict()
    del high["module"]
    for key in ("word_concentration", "words", "word_counts"):
        del high["fitted"][key]
    stored = encode({"scene": model.scene_.to_dict(), "n_steps": model.n_steps_,
                     "lowlevel": model.lowlevel, "baseline": naive.expert,
                     "meta": {"config": config}})
    stored["__dict__"]["highlevel"] = {"__object__": "topotorch.highlevel.vomp:VOMP",
                                       "data": encode(high)}
    _write(tmp_path / "v1.pt", 1, "TopologyInformedPredictor", stored)
    old, new = topotorch.load(tmp_path / "v1.pt"), topotorch.load(tmp_path / "v2.pt")
    assert (old.time_base, old.dt, sorted(old.baselines)) == ("fixed_rate", 0.4, ["naive"])
    assert old.model.highlevel.word_concentration_ == math.inf
    assert old.model.highlevel.get_params() == new.model.highlevel.get_params()
    Y = toy.test.trajectories[:5]
    np.testing.assert_array_equal(old.model.highlevel.predict_proba([(), (1,)]),
                                  new.model.highlevel.predict_proba([(), (1,)]))
    _same_posteriors(old.model, new.model, Y, 8)
    _same_posteriors(old.baselines["naive"], new.baselines["naive"], Y, 8)


def test_a_version_1_file_without_a_time_base_anywhere_is_normalized(toy, tmp_path):
    model = TopologyInformedPredictor(VOMP(), ClassGMM(allocation="fixed", covariance="full",
                                                       basis="none", n_components=2)).fit(toy.train)
    _write(tmp_path / "v1.pt", 1, "TopologyInformedPredictor",
           encode({"scene": model.scene_.to_dict(), "n_steps": model.n_steps_,
                   "highlevel": model.highlevel, "lowlevel": model.lowlevel}))
    bundle = topotorch.load(tmp_path / "v1.pt")
    assert (bundle.time_base, bundle.dt, bundle.baselines) == ("normalized", None, {})


def test_a_version_1_gmm_stored_as_its_attributes_without_a_basis_loads(toy, tmp_path):
    """Before every expert had to_dict a ClassGMM was stored as its class name and
    attributes; before the basis existed those held none (``basis="none"``)."""
    expert = ClassGMM(allocation="fixed", covariance="full", basis="none",
                      n_components=2).fit(toy.train.trajectories, toy.train.words)
    state = {k: v for k, v in vars(expert).items()
             if k not in ("basis", "n_basis", "basis_candidates")}
    old = {"__estimator__": "topotorch.lowlevel.gmm:ClassGMM", "state": encode(state)}
    _write(tmp_path / "old.pt", 1, "test", {"__dict__": {"expert": old}})
    back = load_file(tmp_path / "old.pt", "test")["expert"]
    assert back.get_params() == expert.get_params()
    _same_posteriors(back, expert, toy.test.trajectories[:5], 8)
    assert NaiveGMM.matching(back).get_params() == NaiveGMM.matching(expert).get_params()


@pytest.mark.parametrize("make", [lambda: ClassGMM(allocation="fixed", covariance="full",
                                                   basis="none", n_components=2),
                                  lambda: NaiveGMM(covariance="full", basis="none")])
def test_a_file_holding_the_conditioning_table_under_its_old_name_loads(make, toy, tmp_path):
    """The table of factors that conditioning reads (L below the diagonal, L^-1 on and
    above it) is built on first use, not at every fit a choice on validation makes.
    Files written before hold it, built, under the name ``_pt``: they predict as the
    expert they were written from, and so does an expert stored before its first use."""
    expert = make().fit(toy.train.trajectories, toy.train.words)
    Y = toy.test.trajectories[:5]
    unbuilt = dict(vars(expert))
    expert.posterior(Y, 8)  # builds the table
    built = dict(vars(expert))
    # the (K, T, 2, 2T) table, unset until the posterior needed it
    table = [k for k in unbuilt if unbuilt[k] is None and np.ndim(built[k]) == 4]
    assert len(table) == 1
    old = {("_pt" if k == table[0] else k): v for k, v in built.items()}
    stored = {"__estimator__": f"topotorch.lowlevel.gmm:{type(expert).__name__}",
              "state": encode(old)}
    _write(tmp_path / "old.pt", 1, "test", {"__dict__": {"expert": stored}})
    _same_posteriors(load_file(tmp_path / "old.pt", "test")["expert"], expert, Y, 8)
    save_file(tmp_path / "new.pt", "test", {"expert": type(expert).from_dict(
        {"params": expert.get_params(deep=False), "state": unbuilt})})
    _same_posteriors(load_file(tmp_path / "new.pt", "test")["expert"], expert, Y, 8)


@pytest.mark.parametrize("version", [0, 5, 99, "2", None, True])
def test_a_version_not_read_is_one_line_naming_the_file_and_the_versions(version, toy,
                                                                         tmp_path):
    path = tmp_path / "m.pt"
    _write(path, version, "TopologyInformedPredictor", encode({"n_steps": 3}))
    with pytest.raises(ModelFileError) as err:
        topotorch.load(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text and f"version {version!r}" in text, text
    assert "reads format versions 1, 2, 3, 4" in text, text
    if version in (5, 99):
        assert "newer than this topotorch" in text, text
    _write(path, version, "component", encode({"component": None}))
    with pytest.raises(ModelFileError, match=r"m\.pt.*reads format versions 1, 2, 3"):
        load_component(path, VOMP)


def test_a_file_without_the_header_is_refused(tmp_path):
    words = [(1,), (1, 2), (), (-1,)] * 5
    d = VOMP().fit(words).to_dict()
    torch.save(d, tmp_path / "bare.pt")
    with pytest.raises(ModelFileError, match=r"bare\.pt' is not a topotorch model file"):
        HighLevelPredictor.load(tmp_path / "bare.pt")
    (tmp_path / "h.json").write_text(json.dumps(d))
    with pytest.raises(ModelFileError, match=r"h\.json' is not a readable topotorch model"):
        HighLevelPredictor.load(tmp_path / "h.json")


def test_high_levels_are_stored_by_module_with_no_class_registry(tmp_path):
    assert not hasattr(HighLevelPredictor, "_registry")
    words = [(1,), (1, 2), (), (-1,)] * 5
    for model in (VOMP(epsilon=0.01).fit(words), NGram().fit(words)):
        save_component(tmp_path / "h.pt", model)
        back = HighLevelPredictor.load(tmp_path / "h.pt")
        assert type(back) is type(model)
        np.testing.assert_allclose(back.log_prob(words), model.log_prob(words), rtol=1e-12)
    with pytest.raises(ModelFileError, match="holds a NGram, not a VOMP"):
        load_component(tmp_path / "h.pt", VOMP)


def test_only_trusted_modules_are_imported():
    assert resolve_class("topotorch.highlevel.vomp", "VOMP", "f") is VOMP
    # an imported module is trusted only for a subclass of what the caller expects
    with pytest.raises(ModelFileError, match="refusing to restore class 'subprocess:Popen'"):
        resolve_class("subprocess", "Popen", "f")
    with pytest.raises(ModelFileError, match="is not a HighLevelPredictor"):
        resolve_class("subprocess", "Popen", "f", base=HighLevelPredictor)
    with pytest.raises(ModelFileError, match="import its module first"):
        resolve_class("some_module_nobody_imported", "Thing", "f", base=HighLevelPredictor)
    with pytest.raises(ModelFileError, match="does not exist in this version"):
        resolve_class("topotorch.highlevel.vomp", "Gone", "f")


def _renamed(stored, old: str, new: str):
    """``stored`` with every string starting ``old`` starting ``new`` instead."""
    if isinstance(stored, dict):
        return {k: _renamed(v, old, new) for k, v in stored.items()}
    if isinstance(stored, (list, tuple)):
        return type(stored)(_renamed(v, old, new) for v in stored)
    if isinstance(stored, str) and stored.startswith(old):
        return new + stored[len(old):]
    return stored


def test_a_version_1_file_naming_the_old_constant_velocity_module_loads(toy, tmp_path):
    model = TopologyInformedPredictor(VOMP(), ClassGMM(allocation="fixed", covariance="full",
                                                       basis="none", n_components=2)).fit(toy.train)
    cv = NaivePredictor(ConstantVelocity()).fit(toy.train)
    stored = encode({"scene": model.scene_.to_dict(), "n_steps": model.n_steps_,
                     "highlevel": model.highlevel, "lowlevel": model.lowlevel,
                     "baselines": {"constant_velocity": cv.expert}, "time_base": "normalized"})
    old = _renamed(stored, "topotorch.lowlevel.constant_velocity:",
                   "topotorch.lowlevel.baselines:")
    assert "topotorch.lowlevel.baselines:ConstantVelocity" in repr(old)
    _write(tmp_path / "v1.pt", 1, "TopologyInformedPredictor", old)
    back = topotorch.load(tmp_path / "v1.pt").baselines["constant_velocity"]
    assert isinstance(back.expert, ConstantVelocity)
    _same_posteriors(back, cv, toy.test.trajectories[:4], 8)
    # the current version names only the module the class lives in
    with pytest.raises(ModelFileError):
        resolve_class("topotorch.lowlevel.baselines", "ConstantVelocity", "f")


def test_a_model_file_is_a_bundle(toy, tmp_path):
    model = TopologyInformedPredictor(VOMP(), ClassGMM(allocation="fixed", covariance="full",
                                                       basis="none", n_components=2)).fit(toy.train)
    naive = NaivePredictor(NaiveGMM(covariance="full", basis="none")).fit(toy.train)
    model.save(tmp_path / "m.pt", baselines={"naive": naive}, meta={"note": "x"},
               time_base="fixed_rate", dt=0.4)
    bundle = topotorch.load(tmp_path / "m.pt")
    assert isinstance(bundle, ModelBundle) and topotorch.ModelBundle is ModelBundle
    assert (bundle.time_base, bundle.dt, bundle.meta, bundle.n_steps) == (
        "fixed_rate", 0.4, {"note": "x"}, 20)
    assert bundle.scene.to_dict() == toy.train.scene.to_dict()
    Y = toy.test.trajectories[:3]
    np.testing.assert_array_equal(bundle.model.posterior(Y, 5).means, model.posterior(Y, 5).means)
    np.testing.assert_array_equal(bundle.baselines["naive"].posterior(Y, 5).means,
                                  naive.posterior(Y, 5).means)
    header = torch.load(tmp_path / "m.pt", weights_only=True)
    assert {"topotorch_version", "torch_version", "numpy_version"} <= set(header)


def test_a_version_3_adapted_expert_with_flat_shared_settings_loads(toy, tmp_path):
    """Version 3: the adapted expert held its shared fit's 15 settings as its own
    parameters; they move into its nested ``shared`` NaiveGMM, and it predicts alike."""
    shared = NaiveGMM(covariance="diag", basis="none", pooling="none", obs_noise=0.05)
    expert = AdaptedGMM(shared=shared, shared_components=2, relevance=3.0,
                        covariance_relevance=30.0).fit(toy.train.trajectories, toy.train.words)
    data = expert.to_dict()
    flat = data["params"].pop("shared").get_params()
    flat.pop("n_components")
    data["params"].update(flat)  # the version-3 layout
    _write(tmp_path / "old.pt", 3, COMPONENT, {"__dict__": {"component": {
        "__object__": "topotorch.lowlevel.adapted:AdaptedGMM", "data": encode(data)}}})
    stored = torch.load(tmp_path / "old.pt", weights_only=True)["payload"]
    assert "covariance" in stored["__dict__"]["component"]["data"]["__dict__"]["params"][
        "__dict__"]
    back = load_component(tmp_path / "old.pt", AdaptedGMM)
    assert back.shared.get_params() == {**shared.get_params(), "n_components": 2}
    assert "covariance" not in back.get_params(deep=False)
    _same_posteriors(expert, back, toy.test.trajectories[:5], 8)
