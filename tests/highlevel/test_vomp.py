"""VOMP: the worked example of the reference notes, tree = automaton, normalisation, order 0."""

import itertools

import numpy as np
import pytest

from topotorch.highlevel import VOMP
from topotorch.highlevel.vomp import START

EXAMPLE = [(1, 2), (1, 2), (1, 2), (2, 1)]
ALPHABET = (1, 2, -1, -2)


def random_words(n, seed, max_letter=3, p_stop=0.25, max_len=7):
    rng = np.random.default_rng(seed)
    letters = [a for k in range(1, max_letter + 1) for a in (k, -k)]
    out = []
    for _ in range(n):
        w = []
        while len(w) < max_len and rng.random() > p_stop:
            a = int(rng.choice(letters))
            if not (w and w[-1] == -a):
                w.append(a)
        out.append(tuple(w))
    return out


@pytest.fixture(scope="module")
def example():
    return VOMP(epsilon=0.001, max_context=2).fit(EXAMPLE, alphabet=ALPHABET)


def test_example_next_letter_probabilities(example):
    P = example.next_letter_proba([(), (1,), (2,)])
    np.testing.assert_allclose(P[0], [0.5, 0.25, 0.125, 0.125], rtol=1e-12)
    assert P[1, 1] == pytest.approx(4 / 7, rel=1e-12)
    assert P[2, 0] == pytest.approx(2 / 5, rel=1e-12)
    np.testing.assert_allclose(P.sum(1), 1.0, rtol=1e-12)


def test_example_word_probabilities(example):
    np.testing.assert_allclose(np.exp(example.log_prob([(1, 2), (2, 1)])), [2 / 7, 0.1],
                               rtol=1e-12)


def test_example_conditionals(example):
    assert example.candidates_ == [(1, 2), (2, 1)]
    P = example.predict_proba([(), (1,)])
    assert P[0, 0] == pytest.approx((2 / 7) / (2 / 7 + 1 / 10), rel=1e-12)
    np.testing.assert_array_equal(P[1], [1.0, 0.0])


def test_example_root_counts_every_position(example):
    root = example.tree_.index[()]
    np.testing.assert_array_equal(example.tree_.counts[root], [4, 4, 0, 0])
    start = example.tree_.index[(START,)]
    np.testing.assert_array_equal(example.tree_.counts[start], [3, 1, 0, 0])


@pytest.mark.parametrize("n", [1, 2, 3])
def test_sum_over_all_sequences_of_fixed_length_is_one(example, n):
    total = sum(np.exp(example.automaton_.log_prob(s)) for s in itertools.product(ALPHABET,
                                                                                  repeat=n))
    assert total == pytest.approx(1.0, rel=1e-12)


def test_sum_is_one_for_a_deeper_model():
    m = VOMP(epsilon=1e-4, max_context=3).fit(random_words(400, seed=3, max_letter=2),
                                              alphabet=ALPHABET)
    assert max(len(c) for c in m.tree_.contexts) >= 2
    for n in (2, 4):
        total = sum(np.exp(m.automaton_.log_prob(s)) for s in itertools.product(ALPHABET,
                                                                                repeat=n))
        assert total == pytest.approx(1.0, rel=1e-10)


@pytest.mark.parametrize("eps,L", [(0.001, 2), (1e-4, 3), (0.0, 4)])
def test_tree_and_automaton_agree_on_every_training_word(eps, L):
    words = random_words(300, seed=7)
    m = VOMP(epsilon=eps, max_context=L).fit(words)
    via_tree = np.array([m.tree_.log_prob(w) for w in words])
    via_automaton = np.array([m.automaton_.log_prob(w) for w in words])
    np.testing.assert_allclose(via_tree, via_automaton, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.log_prob(words), via_tree, rtol=0, atol=1e-12)
    # completion added states beyond the grown tree, yet predictions did not change
    assert set(m.tree_.contexts) <= set(m.automaton_.states)


def test_automaton_is_closed_and_complete():
    m = VOMP(epsilon=0.0, max_context=3).fit(random_words(200, seed=1))
    states = set(m.automaton_.states)
    for s in states:
        assert s[:-1] in states and s[1:] in states
    T = m.automaton_.transitions
    assert T.shape == (len(states), len(m.alphabet_))
    assert T.min() >= 0 and T.max() < len(states)
    # each transition lands on the longest suffix of s + a that is a state
    for i, s in enumerate(m.automaton_.states):
        for j, a in enumerate(m.alphabet_):
            full = (*s, a)
            want = next(full[k:] for k in range(len(full) + 1) if full[k:] in states)
            assert m.automaton_.states[T[i, j]] == want


def test_epsilon_one_gives_order_zero():
    words = random_words(300, seed=5)
    m = VOMP(epsilon=1.0, max_context=3).fit(words)
    assert m.tree_.contexts == [()]
    assert m.automaton_.states == [()]
    counts = np.zeros(len(m.alphabet_))
    for w in words:
        for a in w:
            counts[m.alphabet_.index(a)] += 1
    p0 = (counts + 1) / (counts.sum() + len(counts))
    want = [sum(np.log(p0[m.alphabet_.index(a)]) for a in w) for w in words[:20]]
    np.testing.assert_allclose(m.log_prob(words[:20]), want, rtol=1e-12)


def test_max_context_zero_is_order_zero():
    m = VOMP(epsilon=0.0, max_context=0).fit(random_words(100, seed=2))
    assert m.automaton_.states == [()]


def test_online_advance_matches_batch():
    words = random_words(200, seed=11)
    m = VOMP(epsilon=1e-4, max_context=3).fit(words)
    for w in words[:30]:
        s = m.initial_state()
        total = 0.0
        for a in w:
            total += np.log(m.state_next_letter_proba(s)[m.alphabet_.index(a)])
            s = m.advance(s, a)
        assert total == pytest.approx(m.log_prob([w])[0], abs=1e-12)
        np.testing.assert_allclose(m.state_next_letter_proba(s), m.next_letter_proba([w])[0])


def test_advance_rejects_bad_input(example):
    with pytest.raises(ValueError, match="alphabet"):
        example.advance(example.initial_state(), 7)
    with pytest.raises(ValueError, match="state"):
        example.advance(999, 1)


def test_start_marker_uses_first_letters_of_all_words():
    # one-letter words alone would give the start context no counts of letter 2
    m = VOMP(epsilon=0.0, max_context=1).fit([(2, 1), (2, 1), (1,)], alphabet=ALPHABET)
    p = m.next_letter_proba([()])[0]
    np.testing.assert_allclose(p, np.array([2, 3, 1, 1]) / 7, rtol=1e-12)


def test_bad_hyperparameters():
    with pytest.raises(ValueError, match="epsilon"):
        VOMP(epsilon=-1).fit(EXAMPLE)
    with pytest.raises(ValueError, match="max_context"):
        VOMP(max_context=-1).fit(EXAMPLE)
    with pytest.raises(ValueError, match="too long"):
        VOMP(max_context=40).fit(EXAMPLE)


def test_completion_adds_states_without_changing_probabilities():
    from topotorch.highlevel.synthetic import MarkovWordSource

    words = MarkovWordSource(ALPHABET, order=3, concentration=0.5, seed=2).sample(300, seed=2)
    m = VOMP(epsilon=0.01, max_context=3).fit(words, alphabet=ALPHABET)
    tree, auto = m.tree_, m.automaton_
    added = set(auto.states) - set(tree.contexts)
    assert added  # this data needs completion: a node whose shorter prefix was not grown
    for s in added:
        i = auto.states.index(s)
        suffix = next(s[k:] for k in range(len(s) + 1) if s[k:] in tree.index)
        np.testing.assert_array_equal(auto.log_probs[i], tree.log_probs[tree.index[suffix]])
    via_tree = np.array([tree.log_prob(w) for w in words])
    np.testing.assert_allclose([auto.log_prob(w) for w in words], via_tree, rtol=0, atol=1e-12)
    total = sum(np.exp(auto.log_prob(s)) for s in itertools.product(ALPHABET, repeat=4))
    assert total == pytest.approx(1.0, rel=1e-10)
