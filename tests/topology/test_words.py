import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topotorch.topology.words import (
    alphabet,
    compatible,
    format_word,
    inverse,
    is_prefix,
    parse_word,
    reduce,
)

letters = st.integers(min_value=-4, max_value=4).filter(lambda a: a != 0)
words = st.lists(letters, max_size=30).map(tuple)


@pytest.mark.parametrize(
    "word, expected",
    [((1, 2, -2, -1, 3), (3,)), ((1, -1, 1), (1,)), ((1, 2, -1), (1, 2, -1)), ((), ())],
)
def test_reduce_worked_examples(word, expected):
    assert reduce(word) == expected


def test_reduce_rejects_zero():
    with pytest.raises(ValueError, match="0 is not a letter"):
        reduce((1, 0))


@settings(max_examples=500, deadline=None)
@given(words)
def test_reduce_is_idempotent_and_has_no_cancelling_pair(word):
    r = reduce(word)
    assert reduce(r) == r
    assert all(r[i] != -r[i + 1] for i in range(len(r) - 1))


@settings(max_examples=500, deadline=None)
@given(words, words)
def test_reduce_of_concatenation_and_inverse(a, b):
    assert reduce(a + b) == reduce(reduce(a) + reduce(b))
    assert reduce(a + inverse(a)) == ()
    assert inverse(inverse(a)) == a


def test_prefix_and_compatible():
    cands = [(), (1,), (1, 2), (2,)]
    assert is_prefix((), (1, 2)) and is_prefix((1,), (1, 2)) and not is_prefix((2,), (1, 2))
    assert not is_prefix((1, 2, 3), (1, 2))
    assert compatible(cands, (1,)) == [(1,), (1, 2)]
    assert compatible(cands, ()) == cands
    assert compatible(cands, (3,)) == []


def test_alphabet():
    assert alphabet(3) == (1, 2, 3, -1, -2, -3)
    assert alphabet(0) == ()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-20, 20).filter(lambda a: a != 0), max_size=10).map(tuple))
def test_text_form_round_trips_and_keeps_multidigit_labels_apart(word):
    assert parse_word(format_word(word)) == word
    assert format_word(()) == "" and parse_word("") == ()
    assert parse_word("12") == (12,) and parse_word("1 2") == (1, 2)


def test_parse_word_errors_name_the_token():
    with pytest.raises(ValueError, match="'x'"):
        parse_word("1 x")
