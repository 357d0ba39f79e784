"""The oracle bound and the high level's log-loss beside every evaluation."""

import math

import numpy as np
import pytest

from topotorch.data.toy import make_toy_dataset
from topotorch.evaluation.driver import ORACLE, evaluate, oracle_class_probs
from topotorch.highlevel import VOMP, FrequencyPrior
from topotorch.lowlevel import AdaptedGMM, NaiveGMM
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor
from topotorch.selection import choose_by_prediction


def test_oracle_rows_are_one_hot_on_the_true_class():
    cands = [(), (1,), (1, 2)]
    fallback = np.full((3, 3), 1 / 3)
    rows = oracle_class_probs([(1,), (2,), (1, 2, -2, 2)], cands, fallback)
    np.testing.assert_array_equal(rows[0], [0, 1, 0])
    np.testing.assert_array_equal(rows[1], fallback[1])  # (2,) was never seen: no model of it
    np.testing.assert_array_equal(rows[2], [0, 0, 1])  # reduced first


@pytest.fixture(scope="module")
def result():
    data = make_toy_dataset(240, seed=0, n_steps=20)
    model = TopologyInformedPredictor(VOMP(), AdaptedGMM(NaiveGMM(obs_noise=0.05),
                                                         n_components=2))
    model.fit(data.train, data.val)
    naive = NaivePredictor.from_fitted(model.lowlevel.naive_twin(), data.train)
    return model, evaluate(model, {"naive": naive}, data.test, [5, 10, 15], n_samples=0)


def test_oracle_is_ours_told_the_class(result):
    model, res = result
    assert ORACLE in res.methods and ORACLE not in res.baselines
    assert res.baselines == ["naive"]
    # same expert: where the high level is already sure of the true class, they agree
    j = 2
    cands = model.candidates_
    truth = np.array([cands.index(w) for w in res.words])
    sure = res.class_probs[np.arange(len(truth)), j, truth] > 1 - 1e-12
    assert sure.any()
    np.testing.assert_allclose(res.methods[ORACLE]["ade"][sure, j],
                               res.methods["ours"]["ade"][sure, j], rtol=1e-9)


def test_summary_splits_the_gap_in_two(result):
    _, res = result
    s = res.summary(n_resamples=200)
    bound = s["oracle"]["bound"]["naive"]["ade"]
    given = s["oracle"]["ours_vs_oracle"]["ade"]
    for label in s["horizons"]:
        assert bound[label]["ours_median"] == pytest.approx(s["methods"][ORACLE]["ade"][label])
        assert bound[label]["baseline_median"] == pytest.approx(s["methods"]["naive"]["ade"][label])
        assert given[label]["baseline_median"] == pytest.approx(s["methods"][ORACLE]["ade"][label])
        assert given[label]["ours_median"] == pytest.approx(s["methods"]["ours"]["ade"][label])


def test_class_log_loss_at_fixed_shares_of_t(result):
    model, res = result
    s = res.summary(n_resamples=50)
    assert list(s["class_log_loss"]) == ["10%", "25%", "50%"]
    # by hand at 50% of T = 10 points
    cands = model.candidates_
    p = model.class_probs([row[1] for row in res.partials])  # horizon 10 is column 1
    truth = [cands.index(w) for w in res.words]
    by_hand = -np.mean(np.log(p[np.arange(len(truth)), truth]))
    assert s["class_log_loss"]["50%"] == pytest.approx(by_hand)


def test_class_log_loss_over_the_named_classes_leaves_out_the_floored_ones():
    data = make_toy_dataset(240, seed=0, n_steps=20)
    # train without one class that the test split holds: its test tracks cannot be named
    dropped = next(w for w in data.train.class_counts() if w in set(data.test.words)
                   and w != ())
    train = data.train.subset(np.flatnonzero([w != dropped for w in data.train.words]))
    model = TopologyInformedPredictor(FrequencyPrior(), NaiveGMM(n_components=2, obs_noise=0.05))
    model.fit(train, data.val)
    res = evaluate(model, {}, data.test, [10], n_samples=0, oracle=False)
    s = res.summary(n_resamples=10)
    named = np.array([w != dropped for w in data.test.words])
    assert (~named).any()
    named_summary = s["class_log_loss_named"]
    assert named_summary["n_tracks"] == named.sum()
    assert named_summary["n_unnamed"] == (~named).sum()
    for j, label in enumerate(["10%", "25%", "50%"]):
        assert named_summary[label] == pytest.approx(res.class_log_loss[named, j].mean())
        assert s["class_log_loss"][label] == pytest.approx(res.class_log_loss[:, j].mean())
        assert s["class_log_loss"][label] > named_summary[label] + 1  # the floor weighs in


def test_a_sequence_model_and_the_prior_are_both_scored():
    data = make_toy_dataset(200, seed=1, n_steps=20)
    out = {}
    for name, high in (("vomp", VOMP()), ("prior", FrequencyPrior())):
        model = TopologyInformedPredictor(high, NaiveGMM(n_components=2, obs_noise=0.05))
        model.fit(data.train, data.val)
        res = evaluate(model, {}, data.test, [10], n_samples=0, oracle=False)
        out[name] = res.summary(n_resamples=10)["class_log_loss"]
        assert ORACLE not in res.methods
    assert all(math.isfinite(v) for row in out.values() for v in row.values())


class _Fixed:
    """An expert whose per-track future log-likelihood is set by the value applied."""

    def __init__(self, table):
        self.table, self.value = table, None

    def future_log_likelihood(self, X, hs, probs, cands):
        return np.repeat(self.table[self.value][:, None], len(hs), axis=1) * 2 * (X.shape[1] - hs)


def test_one_standard_error_rule_prefers_the_simpler_value_within_noise():
    rng = np.random.default_rng(0)
    X = np.zeros((50, 4, 2))
    base = rng.normal(0, 1, 50)
    table = {0.0: base + 0.01 + rng.normal(0, 0.5, 50), math.inf: base}
    expert = _Fixed(table)
    chosen, scores = choose_by_prediction("t", "r", [0.0, math.inf],
                                          lambda v: setattr(expert, "value", v), expert, X, [2],
                                          prefer=lambda v: v)
    assert scores[0.0] > scores[math.inf] and chosen == math.inf  # inside one SE
    table[0.0] = base + 1.0 + rng.normal(0, 0.1, 50)  # far beyond it
    chosen, _ = choose_by_prediction("t", "r", [0.0, math.inf],
                                     lambda v: setattr(expert, "value", v), expert, X, [2],
                                     prefer=lambda v: v)
    assert chosen == 0.0
