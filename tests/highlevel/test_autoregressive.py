"""AutoregressiveSignatureModel: seeded, isolated from global state, exact, persistent."""

import random

import numpy as np
import pytest
import torch

from topotorch.highlevel import AutoregressiveSignatureModel, HighLevelPredictor
from topotorch.highlevel.autoregressive import WordDataModule
from topotorch.highlevel.synthetic import MarkovWordSource

ALPHABET = (1, 2, -1, -2)
WORDS = MarkovWordSource(ALPHABET, order=2, seed=4).sample(120, seed=4)


def tiny(**kw):
    params = dict(embedding_dim=4, hidden_size=8, max_epochs=3, batch_size=16)
    params.update(kw)
    return AutoregressiveSignatureModel(**params)


@pytest.fixture(scope="module")
def model():
    return tiny().fit(WORDS, alphabet=ALPHABET)


def test_same_seed_same_model_other_seed_other_model(model):
    again = tiny().fit(WORDS, alphabet=ALPHABET)
    np.testing.assert_array_equal(again.log_prob(WORDS), model.log_prob(WORDS))
    other = tiny(random_state=1).fit(WORDS, alphabet=ALPHABET)
    assert not np.allclose(other.log_prob(WORDS), model.log_prob(WORDS))


def test_fit_leaves_global_state_and_cwd_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    random.seed(123)
    np.random.seed(123)  # noqa: NPY002 (the legacy global is what is checked)
    torch.manual_seed(123)
    threads = torch.get_num_threads()
    det = torch.are_deterministic_algorithms_enabled()
    tiny(max_epochs=1).fit(WORDS, alphabet=ALPHABET)
    draws = (random.random(), np.random.random(), torch.rand(1).item())  # noqa: NPY002
    random.seed(123)
    np.random.seed(123)  # noqa: NPY002
    torch.manual_seed(123)
    assert draws == (random.random(), np.random.random(), torch.rand(1).item())  # noqa: NPY002
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == det
    assert list(tmp_path.iterdir()) == []  # no lightning_logs, no checkpoints


def test_next_token_distribution_sums_to_one(model):
    prefixes = [(), (1,), (2, -1), (1, 1, 1, 1, 1, 1)]
    total = model.next_letter_proba(prefixes).sum(1) + model.end_proba(prefixes)
    np.testing.assert_allclose(total, 1.0, rtol=1e-12)


def test_log_prob_is_the_chain_of_next_token_probabilities(model):
    li = {a: i for i, a in enumerate(ALPHABET)}
    for w in [(), (1,), (1, 2, -1), (-2, -2, 1)]:
        steps = [np.log(model.next_letter_proba([w[:t]])[0, li[a]]) for t, a in enumerate(w)]
        want = sum(steps) + np.log(model.end_proba([w])[0])
        assert model.log_prob([w])[0] == pytest.approx(want, abs=1e-10)


def test_keeps_the_weights_with_the_best_held_out_loss(model):
    data = WordDataModule([model.tokens(w) for w in WORDS], pad=len(ALPHABET) + 2,
                          val_fraction=model.val_fraction, seed=model.random_state)
    data.setup()
    held_out = [tuple(ALPHABET[t] for t in x[1:]) for x, _ in data.val_pairs]
    assert model.score(held_out) == pytest.approx(model.best_val_logloss_, rel=1e-5)
    assert 1 <= model.n_epochs_ <= model.max_epochs


def test_file_is_plain_data_with_a_versioned_header(model, tmp_path):
    path = tmp_path / "ar.pt"
    model.save(path)
    blob = torch.load(path, weights_only=True)  # no pickled code
    assert blob["format"] == "topotorch-model" and blob["kind"] == "component"
    d = model.to_dict()
    assert d["format"] == "topotorch.highlevel" and d["class"] == "AutoregressiveSignatureModel"
    assert all(isinstance(v, torch.Tensor) for v in d["fitted"]["state_dict"].values())
    d["fitted"]["state_dict"]["out.weight"] = torch.zeros(3, 3)
    with pytest.raises(ValueError, match="ar.pt"):
        HighLevelPredictor.from_dict(d, str(path))


def test_bad_hyperparameters():
    with pytest.raises(ValueError, match="hidden_size"):
        tiny(hidden_size=0).fit(WORDS)
    with pytest.raises(ValueError, match="val_fraction"):
        tiny(val_fraction=1.5).fit(WORDS)
    with pytest.raises(ValueError, match="num_threads"):
        tiny(num_threads=0).fit(WORDS)


# ---- early stopping on the run's validation split -------------------------------------
SOURCE = MarkovWordSource(ALPHABET, order=2, seed=4)
VALIDATION = SOURCE.sample(60, seed=5)  # same distribution as the training words
POISON = [(-2, -2, -2, -2, -2, -2, -2)] * 20  # a validation set the training words never show


def stopping(**kw):
    return tiny(**{"max_epochs": 10, "patience": 2, **kw})


def _words_of(pairs):
    return [tuple(ALPHABET[t] for t in x[1:]) for x, _ in pairs]


def test_datamodule_with_validation_words_trains_on_all_and_validates_on_exactly_them(model):
    train = [model.tokens(w) for w in WORDS]
    val = [model.tokens(w) for w in VALIDATION]
    data = WordDataModule(train, pad=len(ALPHABET) + 2, val_fraction=0.3, seed=0,
                          val_pairs=val)
    data.setup()
    assert data.validation_source == "validation"
    assert data.train_pairs == train  # nothing held out
    assert data.val_pairs == val
    assert _words_of(data.val_pairs) == list(VALIDATION)
    held = WordDataModule(train, pad=len(ALPHABET) + 2, val_fraction=0.3, seed=0,
                          val_pairs=[])  # empty: the internal hold-out
    held.setup()
    assert held.validation_source == "holdout"
    assert len(held.val_pairs) == 36 and len(held.train_pairs) == 84
    assert sorted(held.val_pairs + held.train_pairs) == sorted(train)


def test_checkpoint_is_chosen_on_the_given_validation_words():
    m = stopping().fit(WORDS, alphabet=ALPHABET, validation_words=VALIDATION)
    assert m.validation_source_ == "validation"
    assert m.score(VALIDATION) == pytest.approx(m.best_val_logloss_, rel=1e-5)
    assert 0 <= m.best_epoch_ < m.n_epochs_ <= m.max_epochs


def test_without_validation_words_the_holdout_chooses_and_says_so(caplog):
    with caplog.at_level("INFO", logger="topotorch.highlevel.autoregressive"):
        m = stopping(max_epochs=2).fit(WORDS, alphabet=ALPHABET)
    assert m.validation_source_ == "holdout"
    assert any("held-out" in r.getMessage() and "no validation words" in r.getMessage()
               for r in caplog.records)
    caplog.clear()
    with caplog.at_level("INFO", logger="topotorch.highlevel.autoregressive"):
        stopping(max_epochs=2).fit(WORDS, alphabet=ALPHABET, validation_words=VALIDATION)
    assert not any("held-out" in r.getMessage() for r in caplog.records)


def test_validation_words_choose_the_stop_and_the_same_ones_give_the_same_model():
    clean = stopping().fit(WORDS, alphabet=ALPHABET, validation_words=VALIDATION)
    poisoned = stopping().fit(WORDS, alphabet=ALPHABET, validation_words=POISON)
    # identical training words, different validation words: a different stop and model
    assert poisoned.validation_source_ == clean.validation_source_ == "validation"
    assert poisoned.best_epoch_ == 0  # the poison only gets worse as training goes on
    assert poisoned.n_epochs_ == poisoned.patience + 1 < clean.n_epochs_
    assert poisoned.score(POISON) == pytest.approx(poisoned.best_val_logloss_, rel=1e-5)
    assert not np.allclose(poisoned.log_prob(WORDS), clean.log_prob(WORDS))
    # the same validation words (seeded) give the identical model
    again = stopping().fit(WORDS, alphabet=ALPHABET, validation_words=list(POISON))
    assert again.n_epochs_ == poisoned.n_epochs_ and again.best_epoch_ == poisoned.best_epoch_
    for (k, v), (k2, v2) in zip(again.network_.state_dict().items(),
                                poisoned.network_.state_dict().items(), strict=True):
        assert k == k2
        torch.testing.assert_close(v, v2, rtol=0, atol=0)


def test_validation_source_survives_save_and_load(tmp_path):
    m = stopping(max_epochs=2).fit(WORDS, alphabet=ALPHABET, validation_words=VALIDATION)
    m.save(tmp_path / "ar.pt")
    back = HighLevelPredictor.load(tmp_path / "ar.pt")
    assert back.validation_source_ == "validation" and back.best_epoch_ == m.best_epoch_
    d = m.to_dict()
    d["fitted"]["validation_source"] = "test"
    with pytest.raises(ValueError, match="validation_source"):
        HighLevelPredictor.from_dict(d, "bad.pt")


def test_bad_validation_words_are_named():
    with pytest.raises(ValueError, match="validation word 1"):
        tiny(max_epochs=1).fit(WORDS, alphabet=ALPHABET, validation_words=[(1,), (3,)])
    with pytest.raises(TypeError, match="validation_words"):
        tiny(max_epochs=1).fit(WORDS, alphabet=ALPHABET, validation_words="12")


def test_a_version_1_file_loads(model, tmp_path):
    """Version 1 files may name the package as the module (before the split), store
    ``seed`` and ``accelerator`` (before the rename and the trainer mapping) and lack
    ``best_epoch`` and ``validation_source``."""
    from topotorch.io import FORMAT, encode

    d = model.to_dict()
    assert d["module"] == "topotorch.highlevel.autoregressive.estimator"
    params = {("seed" if k == "random_state" else k): v for k, v in d["params"].items()
              if k != "trainer"}
    fitted = {k: v for k, v in d["fitted"].items()
              if k not in ("best_epoch", "validation_source")}
    old = {**d, "module": "topotorch.highlevel.autoregressive",
           "params": {**params, "accelerator": "cpu"}, "fitted": fitted}
    component = {"__object__": "topotorch.highlevel.autoregressive:"
                               "AutoregressiveSignatureModel", "data": encode(old)}
    torch.save({"format": FORMAT, "format_version": 1, "kind": "component",
                "payload": {"__dict__": {"component": component}}}, tmp_path / "old.pt")
    back = HighLevelPredictor.load(tmp_path / "old.pt")
    assert back.get_params() == {**model.get_params(), "trainer": {"accelerator": "cpu"}}
    assert (back.best_epoch_, back.validation_source_) == (-1, "holdout")
    np.testing.assert_array_equal(back.log_prob(WORDS), model.log_prob(WORDS))
