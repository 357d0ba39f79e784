"""Every predictor on real structure: the toy dataset's rays and a known order-2 source."""

import numpy as np
import pytest

from topotorch.data.toy import make_toy_dataset
from topotorch.highlevel import VOMP, AutoregressiveSignatureModel, NGram
from topotorch.highlevel.synthetic import MarkovWordSource
from topotorch.topology import partial_signatures
from topotorch.topology.words import alphabet


def predictors():
    return {
        "vomp": VOMP(),
        "ngram": NGram(),
        "autoregressive": AutoregressiveSignatureModel(embedding_dim=8, hidden_size=16,
                                                       max_epochs=4, batch_size=64),
    }


@pytest.fixture(scope="module")
def toy():
    data = make_toy_dataset(200, seed=0)
    partials = partial_signatures(data.test.trajectories, data.scene)
    return data, [p for row in partials for p in row]


@pytest.mark.parametrize("name", ["vomp", "ngram", "autoregressive"])
def test_toy_rays_decide_the_class(toy, name):
    data, partials = toy
    model = predictors()[name].fit(data.train.words, alphabet=alphabet(len(data.scene.obstacles)))
    assert model.candidates_ == [(), (1,), (1, 2)]
    crossed_1 = [p for p in partials if p[:1] == (1,)]
    crossed_both = [p for p in partials if p == (1, 2)]
    assert crossed_1 and crossed_both and len(crossed_1) > len(crossed_both)
    P = model.predict_proba(crossed_1)
    assert (P[:, model.candidates_.index(())] == 0).all()
    np.testing.assert_allclose(P.sum(1), 1.0, rtol=1e-12)
    P = model.predict_proba(crossed_both)
    assert (P[:, model.candidates_.index((1, 2))] == 1).all()
    P = model.predict_proba([()])
    assert (P > 0).all()
    assert model.n_fallbacks_ == 0


@pytest.fixture(scope="module")
def order2():
    src = MarkovWordSource((1, 2, 3, -1, -2, -3), order=2, concentration=0.3, seed=0)
    return src, src.sample(1500, seed=1), src.sample(500, seed=2)


def test_order2_source_is_learned(order2):
    src, train, test = order2
    order0 = {"vomp": VOMP(epsilon=1.0), "ngram": NGram(n=1), "autoregressive": NGram(n=1)}
    for name, model in predictors().items():
        model.fit(train, alphabet=src.alphabet)
        reference = order0[name].fit(train, alphabet=src.alphabet)
        assert model.score(test) < reference.score(test) - 0.5, name
    # the words' own entropy bounds what a model with an end marker can reach
    assert NGram(n=3).fit(train).score(test) > -src.log_prob(test).mean()
