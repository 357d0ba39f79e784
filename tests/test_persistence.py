"""One persistence path: every component through to_dict / from_dict and topotorch.io."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import topotorch
from tests.experts import paper, paper_naive
from topotorch.data import make_toy_dataset
from topotorch.errors import ModelFileError
from topotorch.highlevel import VOMP, HighLevelPredictor, NGram
from topotorch.io import (
    FORMAT,
    ModelBundle,
    encode,
    load_component,
    load_file,
    resolve_class,
    save_component,
    save_file,
)
from topotorch.lowlevel import ClassGMM, ConstantVelocity, NaiveGMM
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(150, seed=4, n_steps=20)


@pytest.mark.parametrize("make", [lambda: ClassGMM(**paper(n_components=2)),
                                  lambda: NaiveGMM(**paper_naive()),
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


def test_files_of_the_attribute_dict_format_still_load(toy, tmp_path):
    """Before every expert had to_dict, a ClassGMM was stored as its class name and
    attributes: such a file must still load."""
    expert = ClassGMM(**paper(n_components=2)).fit(toy.train.trajectories, toy.train.words)
    old = {"__estimator__": "topotorch.lowlevel.gmm:ClassGMM",
           "state": encode(dict(vars(expert)))}
    blob = {"format": FORMAT, "format_version": 1, "topotorch_version": "0.1.0",
            "kind": "test", "payload": {"__dict__": {"expert": old}}}
    torch.save(blob, tmp_path / "old.pt")
    back = load_file(tmp_path / "old.pt", "test")["expert"]
    np.testing.assert_array_equal(back.means_, expert.means_)


def test_high_levels_are_stored_by_module_with_no_class_registry(tmp_path):
    assert not hasattr(HighLevelPredictor, "_registry")
    words = [(1,), (1, 2), (), (-1,)] * 5
    for model in (VOMP(epsilon=0.01).fit(words), NGram().fit(words)):
        save_component(tmp_path / "h.pt", model)
        back = HighLevelPredictor.load(tmp_path / "h.pt")
        assert type(back) is type(model)
        np.testing.assert_allclose(back.log_prob(words), model.log_prob(words), rtol=1e-12)
        # an earlier version's JSON file
        (tmp_path / "h.json").write_text(json.dumps(model.to_dict()))
        assert type(HighLevelPredictor.load(tmp_path / "h.json")) is type(model)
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


def test_a_model_file_is_a_bundle(toy, tmp_path):
    model = TopologyInformedPredictor(VOMP(), ClassGMM(**paper(n_components=2))).fit(toy.train)
    naive = NaivePredictor(NaiveGMM(**paper_naive())).fit(toy.train)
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
