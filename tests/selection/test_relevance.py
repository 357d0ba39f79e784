"""The adapted expert's relevance factors: given, defaulted or chosen by prediction."""

import math
from types import SimpleNamespace

from topotorch.selection.relevance import DEFAULT_RELEVANCES, choose_relevances


def expert(**settings):
    return SimpleNamespace(relevance_grid=[0.0, 10.0, math.inf], **settings)


def test_given_relevances_are_kept_without_adapting():
    calls = []
    e = expert(relevance=3.0, covariance_relevance=math.inf)
    pair = choose_relevances(e, [], lambda r, rc: calls.append((r, rc)), [], None, [2],
                             None, None)
    assert pair == (3.0, math.inf) and calls == []
    assert (e.relevance_source_, e.covariance_relevance_source_) == ("given", "given")
    assert e.relevance_scores_ == {}


def test_without_tracks_to_choose_on_the_defaults_are_used():
    e = expert(relevance="auto", covariance_relevance="auto")
    pair = choose_relevances(e, ["relevance", "covariance_relevance"], lambda r, rc: None, [],
                             None, [2], None, None)
    assert pair == (DEFAULT_RELEVANCES["relevance"], DEFAULT_RELEVANCES["covariance_relevance"])
    assert e.relevance_source_ == e.covariance_relevance_source_ == "default"
