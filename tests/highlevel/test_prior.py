"""The frequency prior: P(h | p) proportional to training counts over compatible candidates."""

import numpy as np
import pytest

from topotorch.errors import ConfigError
from topotorch.highlevel import FrequencyPrior

WORDS = [(1,)] * 3 + [(1, 2)] * 1 + [()] * 4 + [(-1,)] * 2


def test_rows_are_the_training_frequencies_among_compatible_candidates():
    m = FrequencyPrior().fit(WORDS, alphabet=[1, 2, -1, -2])
    cands = m.candidates_
    assert set(cands) == {(), (1,), (-1,), (1, 2)}
    row = dict(zip(cands, m.predict_proba([()])[0], strict=True))
    assert row[()] == pytest.approx(0.4) and row[(1,)] == pytest.approx(0.3)
    assert row[(1, 2)] == pytest.approx(0.1) and row[(-1,)] == pytest.approx(0.2)
    row = dict(zip(cands, m.predict_proba([(1,)])[0], strict=True))
    assert row[(1,)] == pytest.approx(0.75) and row[(1, 2)] == pytest.approx(0.25)
    assert row[()] == 0.0 and row[(-1,)] == 0.0


def test_add_k_and_next_letters():
    m = FrequencyPrior(k=1.0, candidates="all").fit(WORDS, alphabet=[1, 2, -1, -2])
    assert (m.predict_proba([()]) > 0).all()
    p = FrequencyPrior().fit(WORDS, alphabet=[1, 2, -1, -2])
    nxt = dict(zip(p.alphabet_, p.next_letter_proba([(1,)])[0], strict=True))
    # after (1,): 3 of 4 tracks end, 1 goes on with 2
    assert nxt[2] == pytest.approx(0.25) and nxt[1] == 0.0


def test_bad_k_is_named():
    with pytest.raises(ConfigError, match="highlevel.k"):
        FrequencyPrior(k=-1).fit(WORDS)
    with pytest.raises(ConfigError, match="highlevel.k"):
        FrequencyPrior(k=float("nan")).fit(WORDS)


def test_roundtrip_through_a_file(tmp_path):
    m = FrequencyPrior().fit(WORDS, alphabet=[1, 2, -1, -2])
    m.save(tmp_path / "prior.pt")
    back = FrequencyPrior.load(tmp_path / "prior.pt")
    np.testing.assert_array_equal(back.predict_proba([(), (1,), (-1,)]),
                                  m.predict_proba([(), (1,), (-1,)]))
    assert back.counts_ == m.counts_
