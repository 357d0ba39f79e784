"""signature_metrics on the reference notes' VOMP example, where every number is known."""

import numpy as np
import pytest

from topotorch.evaluation.signature_metrics import FLOOR_PROBABILITY, signature_metrics
from topotorch.highlevel import VOMP


@pytest.fixture(scope="module")
def model():
    return VOMP().fit([(1, 2), (1, 2), (1, 2), (2, 1)], alphabet=(1, 2, -1, -2))


def test_metrics_per_horizon(model):
    a = (2 / 7) / (2 / 7 + 1 / 10)  # P((1, 2) | ()) from the worked example
    truth = [(1, 2), (2, 1), (1,), (1, 2, 1, -1)]  # (1,) is no candidate; the last reduces
    partials = [[(), (1,)], [(), (2,)], [(), (1,)], [(), (-1,)]]
    m = signature_metrics(model, truth, partials)
    floor = -np.log(FLOOR_PROBABILITY)
    np.testing.assert_allclose(
        m["log_loss_per_query"],
        [[-np.log(a), 0.0], [-np.log(1 - a), 0.0], [floor, floor], [-np.log(a), -np.log(a)]],
        rtol=1e-12,
    )
    np.testing.assert_allclose(m["log_loss"], m["log_loss_per_query"].mean(0))
    np.testing.assert_allclose(m["top1_accuracy"], [0.5, 0.75])
    right = (a - 1) ** 2 + (1 - a) ** 2  # the row of () when the truth is (1, 2)
    b0 = [right, a**2 + a**2, a**2 + (1 - a) ** 2 + 1, right]
    b1 = [0.0, 0.0, 2.0, right]  # (-1,) fell back to the row of ()
    np.testing.assert_allclose(m["brier"], [np.mean(b0), np.mean(b1)], rtol=1e-12)
    np.testing.assert_allclose(m["fallback_rate"], [0.0, 0.25])
    np.testing.assert_array_equal(m["outside_candidates"], [1, 1])
    np.testing.assert_array_equal(m["zero_probability"], [1, 1])
    assert np.isfinite(m["log_loss_per_query"]).all()


def test_shape_errors(model):
    with pytest.raises(ValueError, match="one row per word"):
        signature_metrics(model, [(1, 2)], [[()], [()]])
    with pytest.raises(ValueError, match="same number of horizons"):
        signature_metrics(model, [(1, 2), (2, 1)], [[()], [(), (1,)]])
