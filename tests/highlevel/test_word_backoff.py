"""VOMP's word-level back-off: its two ends (the paper's VOMP, the frequency prior), the
choice on validation words, the next-letter rows it implies, and its model file."""

import itertools
import math

import numpy as np
import pytest
from sklearn.model_selection import KFold

from topotorch.errors import ConfigError, ModelFileError
from topotorch.highlevel import VOMP, FrequencyPrior
from topotorch.highlevel.vomp import WORD_CONCENTRATION_GRID

ALPHABET = (1, 2, -1, -2)
# a Markov source over two obstacles: after +1 mostly +2, words end often
TRAIN = [(1, 2)] * 6 + [(1,)] * 3 + [(2, 1)] * 2 + [(2,)] * 2 + [()] * 4 + [(1, 2, 1)]
VALID = [(1, 2), (1,), (2, 1, 2), (), (1, 2)]


def prefixes(words):
    return [w[:k] for w in words for k in range(len(w) + 1)]


def test_infinite_concentration_is_the_papers_vomp():
    paper = VOMP(word_concentration=math.inf).fit(TRAIN, alphabet=ALPHABET)
    # auto with neither validation words nor folds
    no_val = VOMP(word_concentration_folds=0).fit(TRAIN, alphabet=ALPHABET)
    assert no_val.word_concentration_ == math.inf
    assert "no validation word" in no_val.word_concentration_source_
    words = sorted(set(TRAIN)) + [(2, 1, 2)]
    np.testing.assert_allclose(no_val.log_prob(words), paper.log_prob(words), rtol=0, atol=0)
    # the paper's P(h): the product of the automaton's next-letter probabilities
    for w in words:
        rows = paper.next_letter_proba([w[:k] for k in range(len(w))])
        expect = sum(math.log(rows[k, ALPHABET.index(a)]) for k, a in enumerate(w))
        assert paper.log_prob([w])[0] == pytest.approx(expect, rel=1e-12)


@pytest.mark.parametrize("candidates", ["observed", "all"])
def test_zero_concentration_is_the_frequency_prior(candidates):
    backoff = VOMP(word_concentration=0, candidates=candidates).fit(TRAIN, alphabet=ALPHABET)
    prior = FrequencyPrior(candidates=candidates).fit(TRAIN, alphabet=ALPHABET)
    assert backoff.candidates_ == prior.candidates_
    ps = prefixes(TRAIN) + [(2, 2)]
    np.testing.assert_allclose(backoff.predict_proba(ps), prior.predict_proba(ps),
                               rtol=1e-12, atol=1e-15)
    # next letters: the count ratios of the training words extending the prefix
    np.testing.assert_allclose(backoff.next_letter_proba([(1,)])[0], [0, 7 / 10, 0, 0],
                               atol=1e-15)


def test_finite_concentration_mixes_counts_and_the_sequence_model():
    beta, n = 3.0, len(TRAIN)
    paper = VOMP(word_concentration=math.inf).fit(TRAIN, alphabet=ALPHABET)
    backoff = VOMP(word_concentration=beta).fit(TRAIN, alphabet=ALPHABET)
    lengths = np.bincount([len(w) for w in TRAIN]) / n
    for w in [(1, 2), (2, 1, 2), (-1,)]:
        c = TRAIN.count(w)
        base = math.exp(paper.log_prob([w])[0]) * lengths[len(w)]
        assert math.exp(backoff.log_prob([w])[0]) == pytest.approx((c + beta * base) / (n + beta),
                                                                   rel=1e-12)
    # an unseen word gets mass, the more the larger beta; a seen one moves toward B(h)
    unseen = [(2, 1, 2)]
    assert backoff.log_prob(unseen)[0] > VOMP(word_concentration=0.3).fit(
        TRAIN, alphabet=ALPHABET).log_prob(unseen)[0]


def test_next_letters_follow_the_word_probabilities():
    """P(a | p) = mass of the words extending p.a / mass of those extending p, summed by
    brute force over every letter sequence up to the longest training length."""
    beta = 2.0
    m = VOMP(word_concentration=beta).fit(TRAIN, alphabet=ALPHABET)
    paper = VOMP(word_concentration=math.inf).fit(TRAIN, alphabet=ALPHABET)
    n, max_len = len(TRAIN), max(len(w) for w in TRAIN)
    lengths = np.bincount([len(w) for w in TRAIN], minlength=max_len + 1) / n
    seqs = [s for k in range(max_len + 1) for s in itertools.product(ALPHABET, repeat=k)]

    def prob(s):  # the back-off's P over letter sequences, reduced or not
        rows = paper.next_letter_proba([s[:k] for k in range(len(s))]) if s else None
        p_v = math.prod(rows[k, ALPHABET.index(a)] for k, a in enumerate(s)) if s else 1.0
        return (TRAIN.count(s) + beta * p_v * lengths[len(s)]) / (n + beta)

    mass = {s: prob(s) for s in seqs}
    assert sum(mass.values()) == pytest.approx(1.0, rel=1e-12)
    for p in [(), (1,), (2,), (1, 2), (-2,)]:
        ext = sum(v for s, v in mass.items() if s[:len(p)] == p)
        expect = [sum(v for s, v in mass.items() if s[:len(p) + 1] == p + (a,)) / ext
                  for a in ALPHABET]
        np.testing.assert_allclose(m.next_letter_proba([p])[0], expect, rtol=1e-10)
        tracker = m.tracker()
        for a in p:
            tracker.push(a)
        np.testing.assert_allclose(tracker.next_letter_proba(), expect, rtol=1e-10)


def one_standard_error_beta(losses):
    """The largest beta whose per-prefix loss is within one standard error (of the paired
    difference) of the best mean loss: the rule every choice applies."""
    best = min(losses, key=lambda b: (losses[b].mean(), -b))
    for b in sorted(losses, reverse=True):
        diff = losses[b] - losses[best]
        if b == best or (np.isfinite(diff).all() and diff.mean() <= np.std(diff, ddof=1)
                         / math.sqrt(len(diff))):
            return b
    raise AssertionError("unreachable: the best is within reach of itself")


def test_auto_chooses_by_the_one_standard_error_rule():
    m = VOMP(candidates="all", word_concentration_folds=0).fit(
        TRAIN, alphabet=ALPHABET, validation_words=VALID)
    scores = m.word_concentration_scores_
    assert set(scores) == set(WORD_CONCENTRATION_GRID)
    assert "validation" in m.word_concentration_source_
    # (2, 1, 2) is no training word: beta = 0 gives it nothing and cannot be chosen
    assert scores[0.0] == math.inf
    # each score is the mean -log P(h | h[:k]) over the validation words' prefixes
    losses = {}
    for beta in WORD_CONCENTRATION_GRID:
        fixed = VOMP(word_concentration=beta, candidates="all").fit(TRAIN, alphabet=ALPHABET)
        losses[beta] = held_out_losses(fixed, VALID)
        assert scores[beta] == pytest.approx(losses[beta].mean(), rel=1e-10)
    # the largest beta within one standard error of the best, not the best itself
    assert m.word_concentration_ == one_standard_error_beta(losses)


def held_out_losses(model, words):
    """-log P(h | h[:k]) over the prefixes of the words the fitted model has as candidates."""
    words = [w for w in words if w in model.candidates_]
    rows = model.predict_proba(prefixes(words))
    truth = [model.candidates_.index(w) for w in words for _ in range(len(w) + 1)]
    return -np.log(rows[np.arange(len(truth)), truth])


@pytest.mark.parametrize("candidates", ["observed", "all"])
def test_folds_score_every_training_word_held_out(candidates):
    m = VOMP(candidates=candidates, random_state=3).fit(
        TRAIN, alphabet=ALPHABET, validation_words=VALID)
    assert m.word_concentration_folds_ == 5
    assert "training words, each held out of one of 5 refits" in m.word_concentration_source_
    split = KFold(5, shuffle=True, random_state=3).split(np.arange(len(TRAIN)))
    folds = [([TRAIN[i] for i in a], [TRAIN[i] for i in b]) for a, b in split]
    losses = {}
    for beta in WORD_CONCENTRATION_GRID:
        # the validation words under the whole fit, each fold's words under a fit without them
        loss = [held_out_losses(VOMP(word_concentration=beta, candidates=candidates).fit(
            TRAIN, alphabet=ALPHABET), VALID)]
        loss += [held_out_losses(VOMP(word_concentration=beta, candidates=candidates).fit(
            fit, alphabet=ALPHABET), out) for fit, out in folds]
        losses[beta] = np.concatenate(loss)
        assert m.word_concentration_scores_[beta] == pytest.approx(losses[beta].mean(),
                                                                   rel=1e-10)
    # every held-out prefix is one sample of the rule, validation and folds alike
    assert m.word_concentration_ == one_standard_error_beta(losses)
    if candidates == "all":  # 100 predicts best, by less than its noise: the rule takes inf
        scores = m.word_concentration_scores_
        assert (min(scores, key=scores.get), m.word_concentration_) == (100.0, math.inf)


def test_folds_alone_choose_without_validation_words():
    m = VOMP(candidates="all").fit(TRAIN, alphabet=ALPHABET)
    assert m.word_concentration_source_.startswith("folds:")
    # the rule leans to the larger beta: never below the best-scoring one
    assert m.word_concentration_ >= min(
        m.word_concentration_scores_, key=lambda b: (m.word_concentration_scores_[b], -b))
    # too few words for 5 folds of two: the validation words alone, here none
    few = VOMP().fit(TRAIN[:9], alphabet=ALPHABET)
    assert few.word_concentration_folds_ == 0 and few.word_concentration_ == math.inf


def test_model_file_keeps_the_backoff(tmp_path):
    m = VOMP(candidates="all").fit(TRAIN, alphabet=ALPHABET, validation_words=VALID)
    path = tmp_path / "vomp.pt"
    m.save(path)
    back = VOMP.load(path)
    assert back.word_concentration_ == m.word_concentration_
    ps = prefixes(VALID)
    np.testing.assert_allclose(back.predict_proba(ps), m.predict_proba(ps), rtol=0, atol=0)
    # the back-off's state is part of the stored dictionary (files written before the
    # back-off are version 1: tests/test_persistence.py)
    d = m.to_dict()
    del d["fitted"]["word_concentration"]
    with pytest.raises(ModelFileError, match="word_concentration"):
        VOMP.from_dict(d)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "big", True])
def test_bad_concentration_is_a_config_error(bad):
    with pytest.raises(ConfigError, match="word_concentration"):
        VOMP(word_concentration=bad).fit(TRAIN, alphabet=ALPHABET)
