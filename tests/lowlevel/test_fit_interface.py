"""Every expert's ``fit`` takes the same arguments, and the predictor hands it all of them."""

from __future__ import annotations

import inspect
import pkgutil

import numpy as np
import pytest

import topotorch.lowlevel.mdn  # its experts load lazily: imported, they are subclasses
from topotorch.data.toy import make_toy_dataset
from topotorch.highlevel import VOMP
from topotorch.lowlevel import ConstantVelocity
from topotorch.lowlevel.base import LowLevelExpert
from topotorch.pipeline.schema import components
from topotorch.predictor import TopologyInformedPredictor, fit_expert

ARGUMENTS = ["X", "words", "valid", "X_val", "words_val", "class_probs_val", "candidates",
             "horizons_val", "class_probs_train", "horizons_train"]


def _experts() -> list[type]:
    """The experts of the packaged configs and every LowLevelExpert subclass of the
    library (the GMMs' common base among them)."""
    found = {pkgutil.resolve_name(path) for group in ("lowlevel", "baseline")
             for path in components()[group].values()}
    todo = [LowLevelExpert]
    while todo:
        for sub in todo.pop().__subclasses__():
            if sub.__module__.startswith("topotorch.lowlevel"):
                found.add(sub)
            todo.append(sub)
    return sorted(found, key=lambda c: c.__qualname__)


def _shape(fn) -> list[tuple]:
    return [(p.name, p.kind, p.default) for p in inspect.signature(fn).parameters.values()
            if p.name != "self"]


def test_the_common_arguments_are_declared_once_on_the_base():
    assert [name for name, _, _ in _shape(LowLevelExpert.fit)] == ARGUMENTS
    assert _shape(LowLevelExpert.fit)[0] == ("X", inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                             inspect.Parameter.empty)
    assert all(default is None for _, _, default in _shape(LowLevelExpert.fit)[1:])


@pytest.mark.parametrize("cls", _experts(), ids=lambda c: c.__qualname__)
def test_every_expert_fit_takes_the_common_arguments(cls):
    assert _shape(cls.fit) == _shape(LowLevelExpert.fit), cls


def test_the_experts_checked_are_every_library_expert():
    names = {c.__name__ for c in _experts()}
    assert {"ClassGMM", "NaiveGMM", "AdaptedGMM", "ConditionalMDN", "NaiveMDN",
            "ConstantVelocity", "LinearExtrapolation", "_ConditionedGaussianMixture"} <= names
    assert topotorch.lowlevel.mdn.NaiveMDN in _experts()


class Recorder(ConstantVelocity):
    """Constant velocity that remembers what its fit was given."""

    def fit(self, X, words=None, *, valid=None, X_val=None, words_val=None,
            class_probs_val=None, candidates=None, horizons_val=None,
            class_probs_train=None, horizons_train=None):
        self.given_ = dict(words=words, valid=valid, X_val=X_val, words_val=words_val,
                           class_probs_val=class_probs_val, candidates=candidates,
                           horizons_val=horizons_val, class_probs_train=class_probs_train,
                           horizons_train=horizons_train)
        return super().fit(X, words, valid=valid, X_val=X_val, words_val=words_val)


class TrainingReader(Recorder):
    reads_training_class_probs = True


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(120, seed=0)


def test_fit_expert_hands_every_expert_every_argument(toy):
    train, val = toy.train, toy.val
    m, h, c = len(val), 2, 3
    probs_val = np.full((m, h, c), 1.0 / c)
    probs_train = np.full((len(train), h, c), 1.0 / c)
    words = [(), (1,), (1, 2)]
    expert = fit_expert(Recorder(), train, val, probs_val, words, [5, 10], probs_train,
                        [5, 10])
    got = expert.given_
    assert set(got) == set(ARGUMENTS) - {"X"}
    assert got["words"] == train.words and got["valid"] is train.valid
    assert got["X_val"] is val.trajectories and got["words_val"] == list(val.words)
    assert got["class_probs_val"] is probs_val and got["candidates"] is words
    assert got["horizons_val"] == [5, 10] and got["horizons_train"] == [5, 10]
    assert got["class_probs_train"] is probs_train


@pytest.mark.parametrize("reads", [False, True])
def test_the_training_tracks_class_probs_are_computed_for_an_expert_that_reads_them(toy,
                                                                                   reads):
    expert = TrainingReader() if reads else Recorder()
    model = TopologyInformedPredictor(VOMP(), expert).fit(toy.train, toy.val)
    got = expert.given_
    hs = got["horizons_val"]
    assert got["class_probs_val"].shape == (len(toy.val), len(hs), len(model.candidates_))
    if reads:
        assert got["horizons_train"] == hs
        assert got["class_probs_train"].shape == (len(toy.train), len(hs),
                                                  len(model.candidates_))
        np.testing.assert_allclose(got["class_probs_train"],
                                   model.horizon_class_probs(toy.train, hs))
    else:
        assert got["class_probs_train"] is None and got["horizons_train"] is None
