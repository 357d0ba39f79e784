"""Behaviour every high-level predictor shares: P(h | p), fallbacks, errors, persistence."""

import json
import math

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from topotorch.errors import ModelFileError
from topotorch.highlevel import (
    VOMP,
    AutoregressiveSignatureModel,
    FrequencyPrior,
    HighLevelPredictor,
    NGram,
)
from topotorch.topology.words import alphabet, is_prefix

WORDS = [(1,), (1, 2), (), (1, 2), (2,), (1,), (-1,), (1, 2, 1), (1, 2), (2, -1), (), (1,)]
ALPHA = alphabet(2)
PARTIALS = [(), (1,), (1, 2), (2,), (1, 2, 1), (2, 2), (1, 2, 2, 1), (-2,), (1, 2, -2), (-1, 1)]


def tiny_autoregressive(**kw):
    params = dict(embedding_dim=4, hidden_size=8, max_epochs=2, batch_size=8)
    params.update(kw)
    return AutoregressiveSignatureModel(**params)


FACTORIES = {
    "vomp": lambda **kw: VOMP(**kw),
    "ngram": lambda **kw: NGram(**kw),
    "prior": lambda **kw: FrequencyPrior(**{"length_prior": True, **kw}),
    "autoregressive": tiny_autoregressive,
}


@pytest.fixture(scope="module", params=sorted(FACTORIES))
def make(request):
    return FACTORIES[request.param]


@pytest.fixture(scope="module")
def fitted(make):
    return make().fit(WORDS, alphabet=ALPHA)


def manual_rows(model, partials, length_prior=True):
    """P(h | p) straight from the definition, with the longest-compatible-prefix fallback.
    A VOMP with a finite word back-off has the lengths in P(h) already (module notes)."""
    if isinstance(model, VOMP) and math.isfinite(model.word_concentration_):
        length_prior = False
    cands = model.candidates_
    logp = model.log_prob(cands)
    w = np.exp(logp - logp.max())
    if length_prior:
        counts = np.array([model.length_counts_[len(h)] for h in cands], dtype=float)
        w = w * counts
    out = []
    for p in partials:
        k = len(p)
        while not any(is_prefix(p[:k], h) and wi > 0 for h, wi in zip(cands, w, strict=True)):
            k -= 1
        mask = np.array([is_prefix(p[:k], h) for h in cands])
        row = np.where(mask, w, 0.0)
        out.append(row / row.sum())
    return np.array(out)


def test_fit_returns_self_and_learns(make):
    m = make()
    assert m.fit(WORDS, alphabet=ALPHA) is m
    assert m.alphabet_ == ALPHA
    assert m.candidates_ == [(), (-1,), (1,), (2,), (1, 2), (2, -1), (1, 2, 1)]
    np.testing.assert_array_equal(m.length_counts_, [2, 5, 4, 1])
    assert m.n_fallbacks_ == 0


def test_rows_sum_to_one_and_match_definition(fitted):
    P = fitted.predict_proba(PARTIALS)
    assert P.shape == (len(PARTIALS), len(fitted.candidates_))
    assert np.isfinite(P).all() and (P >= 0).all()
    np.testing.assert_allclose(P.sum(1), 1.0, rtol=1e-12)
    reduced = [(), (1,), (1, 2), (2,), (1, 2, 1), (2, 2), (1, 2, 2, 1), (-2,), (1,), ()]
    np.testing.assert_allclose(P, manual_rows(fitted, reduced), rtol=1e-9, atol=1e-15)


def test_incompatible_candidates_get_exactly_zero(fitted):
    P = fitted.predict_proba([(1,), (1, 2)])
    for row, p in zip(P, [(1,), (1, 2)], strict=True):
        for h, v in zip(fitted.candidates_, row, strict=True):
            assert (v > 0) == is_prefix(p, h)
    assert P[1, fitted.candidates_.index((1, 2))] > 0


def test_log_proba_is_log_of_proba(fitted):
    P = fitted.predict_proba(PARTIALS)
    LP = fitted.predict_log_proba(PARTIALS)
    assert not np.isnan(LP).any()
    np.testing.assert_array_equal(np.isneginf(LP), P == 0)
    np.testing.assert_allclose(np.exp(LP), P, rtol=1e-12)


def test_fallbacks_are_counted_per_row(make):
    m = make().fit(WORDS, alphabet=ALPHA)
    # (2, 2), (1, 2, 2, 1), (-2,) have no compatible candidate; asked twice, cached the second
    m.predict_proba(PARTIALS)
    assert m.n_fallbacks_ == 3
    m.predict_proba([(2, 2), (1,), (-2,)])
    assert m.n_fallbacks_ == 5
    P = m.predict_proba([(2, 2), (2,), (-2,), ()])
    np.testing.assert_array_equal(P[0], P[1])  # longest prefix with candidates: (2,)
    np.testing.assert_array_equal(P[2], P[3])  # none at all: the row of ()


def test_partials_are_reduced_and_any_sequence_type_works(fitted):
    P = fitted.predict_proba([(1, 2, -2), [1], np.array([1, 2, -2]), (1.0,)])
    for row in P[1:]:
        np.testing.assert_array_equal(row, P[0])


def test_returned_rows_do_not_alias_the_cache(fitted):
    P = fitted.predict_proba([(1,)])
    P[:] = -5.0
    assert (fitted.predict_proba([(1,)]) >= 0).all()


def test_letter_outside_alphabet_is_a_clear_error(fitted):
    with pytest.raises(ValueError, match=r"partial 1 .*\(1, 3\).*outside the alphabet"):
        fitted.predict_proba([(1,), (1, 3)])
    with pytest.raises(ValueError, match="alphabet"):
        fitted.log_prob([(4,)])
    with pytest.raises(TypeError, match="int"):
        fitted.predict_proba([("a",)])
    with pytest.raises(ValueError, match="0 is not a letter"):
        fitted.predict_proba([(0,)])


def test_training_letter_outside_given_alphabet(make):
    with pytest.raises(ValueError, match=r"training word 1 .*outside the alphabet"):
        make().fit([(1,), (3,)], alphabet=ALPHA)


def test_alphabet_is_inferred(make):
    m = make().fit([(2,), (1, -2)])
    assert m.alphabet_ == (1, 2, -1, -2)
    with pytest.raises(ValueError, match="alphabet"):
        make().fit([(), ()])


def test_unfitted_predictor_says_so(make):
    with pytest.raises(NotFittedError, match="not fitted"):
        make().predict_proba([()])


def test_score_is_mean_log_loss(fitted):
    assert fitted.score(WORDS) == pytest.approx(-fitted.log_prob(WORDS).mean(), rel=1e-12)
    assert fitted.score(WORDS) > 0


def test_training_words_are_reduced(make):
    a = make().fit([(1, 2, -2), (1, -1)] + WORDS, alphabet=ALPHA)
    b = make().fit([(1,), ()] + WORDS, alphabet=ALPHA)
    assert a.candidates_ == b.candidates_
    np.testing.assert_allclose(a.log_prob(a.candidates_), b.log_prob(b.candidates_), rtol=1e-9)


def test_without_length_prior(make):
    m = make(length_prior=False).fit(WORDS, alphabet=ALPHA)
    P = m.predict_proba(PARTIALS[:5])
    np.testing.assert_allclose(P, manual_rows(m, PARTIALS[:5], length_prior=False), rtol=1e-9)


def test_uniform_at_start(make):
    m = make(uniform_at_start=True).fit(WORDS, alphabet=ALPHA)
    P = m.predict_proba([(), (1,)])
    np.testing.assert_allclose(P[0], 1 / len(m.candidates_))
    np.testing.assert_allclose(P[1], manual_rows(m, [(1,)])[0], rtol=1e-9)


def test_all_candidates(make):
    m = make(candidates="all").fit(WORDS, alphabet=ALPHA)
    n = [1, 4, 4 * 3, 4 * 9]
    assert len(m.candidates_) == sum(n)
    assert m.candidates_[:5] == [(), (-2,), (-1,), (1,), (2,)]
    keys = [(len(h), h) for h in m.candidates_]
    assert keys == sorted(keys)
    assert all(not (h[i] == -h[i + 1]) for h in m.candidates_ for i in range(len(h) - 1))
    P = m.predict_proba([(2, 2), (1, 2, 2, 1)])
    np.testing.assert_allclose(P.sum(1), 1.0)
    with pytest.raises(ValueError, match="max_candidates"):
        make(candidates="all", max_candidates=20).fit(WORDS, alphabet=ALPHA)
    with pytest.raises(ValueError, match="'observed' or 'all'"):
        make(candidates="some").fit(WORDS)


def test_get_params_and_clone(fitted):
    c = clone(fitted)
    assert c.get_params() == fitted.get_params()
    assert not hasattr(c, "candidates_")


def test_next_letter_proba(fitted):
    P = fitted.next_letter_proba([(), (1,), (1, 2, -2)])
    assert P.shape == (3, 4)
    assert (P.sum(1) <= 1 + 1e-12).all()
    if isinstance(fitted, FrequencyPrior):  # no smoothing: a continuation never seen is 0
        assert (P >= 0).all() and (P > 0).any(axis=1).all()
    else:
        assert (P > 0).all()
    np.testing.assert_allclose(P[1], P[2])


def test_save_load_roundtrip(fitted, tmp_path):
    path = tmp_path / "model.bin"
    fitted.save(path)
    loaded = HighLevelPredictor.load(path)
    assert type(loaded) is type(fitted)
    assert loaded.get_params() == fitted.get_params()
    assert loaded.candidates_ == fitted.candidates_ and loaded.alphabet_ == fitted.alphabet_
    np.testing.assert_allclose(loaded.predict_proba(PARTIALS), fitted.predict_proba(PARTIALS),
                               rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(loaded.log_prob(WORDS), fitted.log_prob(WORDS), rtol=1e-12)
    assert type(fitted).load(path).candidates_ == fitted.candidates_


def test_to_dict_from_dict(fitted):
    again = HighLevelPredictor.from_dict(fitted.to_dict())
    np.testing.assert_allclose(again.log_prob(WORDS), fitted.log_prob(WORDS), rtol=1e-12)


def test_bad_files_raise_model_file_error(fitted, tmp_path):
    good = tmp_path / "good"
    fitted.save(good)
    data = good.read_bytes()
    cases = {
        "truncated": data[: len(data) // 2],
        "garbage": b"\x00\x01 not a model",
        "empty": b"",
        "foreign": json.dumps({"format": "something-else", "version": 1}).encode(),
    }
    for name, content in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(ModelFileError, match=name):
            HighLevelPredictor.load(p)


def test_mismatched_version_and_class(tmp_path):
    m = VOMP().fit(WORDS, alphabet=ALPHA)
    d = m.to_dict()
    with pytest.raises(ModelFileError, match="v.pt: format version 99"):
        VOMP.from_dict({**d, "version": 99}, "v.pt")
    p = tmp_path / "v.pt"
    m.save(p)
    with pytest.raises(ModelFileError, match="holds a VOMP, not a NGram"):
        NGram.load(p)
    broken = {**d, "fitted": {**d["fitted"], "tree_counts": [[1, 2]]}}
    with pytest.raises(ModelFileError, match="v.pt"):
        VOMP.from_dict(broken, "v.pt")
    with pytest.raises(ModelFileError, match="epsilon"):
        VOMP.from_dict({**d, "params": {**d["params"], "epsilon": -1}}, "v.pt")


@pytest.mark.parametrize("name", ["vomp", "ngram"])
def test_models_that_choose_nothing_ignore_validation_words(name):
    plain = FACTORIES[name]().fit(WORDS, alphabet=ALPHA)
    given = FACTORIES[name]().fit(WORDS, alphabet=ALPHA, validation_words=[(2, 2, 2), (-2,)])
    np.testing.assert_array_equal(given.predict_proba(PARTIALS), plain.predict_proba(PARTIALS))
    assert given.to_dict() == plain.to_dict()
