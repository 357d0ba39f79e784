"""AutoregressiveSignatureModel: seeded, isolated from global state, exact, persistent."""

import random

import numpy as np
import pytest
import torch

from topotorch.highlevel import AutoregressiveSignatureModel, HighLevelPredictor
from topotorch.highlevel._datamodule import WordDataModule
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
    other = tiny(seed=1).fit(WORDS, alphabet=ALPHABET)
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
    data = WordDataModule([model._tokens(w) for w in WORDS], pad=len(ALPHABET) + 2,
                          val_fraction=model.val_fraction, seed=model.seed)
    data.setup()
    held_out = [tuple(ALPHABET[t] for t in x[1:]) for x, _ in data.val_pairs]
    assert model.score(held_out) == pytest.approx(model.best_val_logloss_, rel=1e-5)
    assert 1 <= model.n_epochs_ <= model.max_epochs


def test_file_is_a_torch_state_dict_with_metadata(model, tmp_path):
    path = tmp_path / "ar.pt"
    model.save(path)
    d = torch.load(path, weights_only=True)
    assert d["format"] == "topotorch.highlevel" and d["class"] == "AutoregressiveSignatureModel"
    assert all(isinstance(v, torch.Tensor) for v in d["fitted"]["state_dict"].values())
    d["fitted"]["state_dict"]["out.weight"] = torch.zeros(3, 3)
    torch.save(d, path)
    with pytest.raises(ValueError, match="ar.pt"):
        HighLevelPredictor.load(path)


def test_bad_hyperparameters():
    with pytest.raises(ValueError, match="hidden_size"):
        tiny(hidden_size=0).fit(WORDS)
    with pytest.raises(ValueError, match="val_fraction"):
        tiny(val_fraction=1.5).fit(WORDS)
    with pytest.raises(ValueError, match="num_threads"):
        tiny(num_threads=0).fit(WORDS)
