"""NGram: add-k interpolated with lower orders, start and end markers."""

import itertools

import numpy as np
import pytest

from topotorch.highlevel import NGram

ALPHABET = (1, 2, -1, -2)
DATA = [(1,), (1, 2)]


def interpolate(counts, lower, k):
    """One level of the documented smoothing: (F + k|V| P_lower) / (sum F + k|V|)."""
    counts = np.asarray(counts, dtype=float)
    kv = k * len(counts)
    return (counts + kv * lower) / (counts.sum() + kv)


def test_unigram_is_add_k():
    m = NGram(n=1, k=0.5).fit(DATA, alphabet=ALPHABET)
    p0 = interpolate([2, 1, 0, 0, 2], np.full(5, 0.2), 0.5)  # tokens 1, 2, -1, -2, $
    np.testing.assert_allclose(np.exp(m.log_prob([(1,), (1, 2), ()])),
                               [p0[0] * p0[4], p0[0] * p0[1] * p0[4], p0[4]], rtol=1e-12)


def test_bigram_interpolates_with_unigram():
    m = NGram(n=2, k=0.5).fit(DATA, alphabet=ALPHABET)
    p0 = interpolate([2, 1, 0, 0, 2], np.full(5, 0.2), 0.5)
    after_start = interpolate([2, 0, 0, 0, 0], p0, 0.5)
    after_1 = interpolate([0, 1, 0, 0, 1], p0, 0.5)
    after_2 = interpolate([0, 0, 0, 0, 1], p0, 0.5)
    want = [after_start[0] * after_1[4], after_start[0] * after_1[1] * after_2[4]]
    np.testing.assert_allclose(np.exp(m.log_prob([(1,), (1, 2)])), want, rtol=1e-12)
    # an unseen context predicts like the shorter one
    np.testing.assert_allclose(m.next_letter_proba([(-1,)])[0], p0[:4], rtol=1e-12)
    assert m.end_proba([(-1,)])[0] == pytest.approx(p0[4], rel=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_next_token_distribution_sums_to_one(n):
    m = NGram(n=n).fit([(1, 2), (2, -1, 2), (), (1,)], alphabet=ALPHABET)
    prefixes = [(), (1,), (2, -1), (1, 2, 1), (-2, -2, -2)]
    total = m.next_letter_proba(prefixes).sum(1) + m.end_proba(prefixes)
    np.testing.assert_allclose(total, 1.0, rtol=1e-12)


def test_mass_over_all_finite_words_is_one():
    m = NGram(n=2, k=1.0).fit([(1, 2), (2, -1, 2), (), (1,), ()], alphabet=ALPHABET)
    li = {a: i for i, a in enumerate(ALPHABET)}
    K = 3

    def step(seq, t):
        """P(token t of seq | the tokens before it): a bigram's context is the last letter
        (the start marker first), which the one-letter prefix gives the public methods."""
        context = [seq[t - 1:t]]
        if t == len(seq):
            return m.end_proba(context)[0]
        return m.next_letter_proba(context)[0, li[seq[t]]]

    def chain(seq, end: bool):
        return np.prod([step(seq, t) for t in range(len(seq) + end)])

    # every letter sequence, reduced or not (the model is one over letter sequences): the
    # words of length <= K plus the sequences that go on past K letters hold all the mass
    finished = sum(chain(s, end=True) for n in range(K + 1)
                   for s in itertools.product(ALPHABET, repeat=n))
    going_on = sum(chain(s, end=False) for s in itertools.product(ALPHABET, repeat=K + 1))
    assert finished + going_on == pytest.approx(1.0, rel=1e-12)
    assert 0 < going_on < 1
    # and log_prob is that chain: on the reduced words, which it takes
    reduced = [(), (1,), (1, 2), (2, -1, 2), (-2, -2, 1)]
    np.testing.assert_allclose(m.log_prob(reduced), [np.log(chain(w, end=True)) for w in reduced],
                               rtol=1e-12)


def test_bad_hyperparameters():
    with pytest.raises(ValueError, match="n must be"):
        NGram(n=0).fit(DATA)
    with pytest.raises(ValueError, match="k must be"):
        NGram(k=0).fit(DATA)
