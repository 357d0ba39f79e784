"""Numbers stay finite: every combination of levels, the toy and Grand Central test sets,
every horizon. Slow (excluded by default): ``pytest -m slow tests/evaluation/test_finite.py``."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
GC_ROOT = Path(os.environ.get("TOPOTORCH_GC_ROOT", REPO.parent / "shared" / "data" / "gc"))

pytestmark = pytest.mark.slow

HIGHLEVEL = {
    "vomp": ("topotorch.highlevel.vomp", "VOMP", {}),
    "ngram": ("topotorch.highlevel.ngram", "NGram", {}),
    "autoregressive": ("topotorch.highlevel.autoregressive", "AutoregressiveSignatureModel",
                       {"max_epochs": 3, "hidden_size": 16}),
}
LOWLEVEL = {
    "gmm": ("topotorch.lowlevel.gmm", "ClassGMM", {"n_components": 3}),
    "mdn": ("topotorch.lowlevel.mdn", "ConditionalMDN",
            {"n_components": 3, "max_epochs": 3, "hidden_sizes": [32], "patience": 1,
             "frame": "heading", "trainer": {"accelerator": "cpu"}}),
}


def _build(spec):
    import importlib

    module, name, params = spec
    return getattr(importlib.import_module(module), name)(**params)


@functools.cache
def dataset(name: str):
    if name == "toy":
        from topotorch.data.toy import make_toy_dataset

        return make_toy_dataset(400, seed=0, n_steps=50)
    if not (GC_ROOT / "Annotation").is_dir():
        pytest.skip(f"Grand Central data not found at {GC_ROOT} (set TOPOTORCH_GC_ROOT)")
    from topotorch.data.gc import make_gc_dataset

    # the first 3,000 annotation files: 1,678 tracks pass the filters (300 for testing)
    return make_gc_dataset(GC_ROOT, limit=3000, split={"n_train": None, "n_test": 300},
                           n_steps=100)


@functools.cache
def baseline(name: str):
    from topotorch.lowlevel.gmm import NaiveGMM
    from topotorch.predictor import NaivePredictor

    return NaivePredictor(NaiveGMM(covariance="full", basis="none",
                                   n_components=6)).fit(dataset(name).train)


def _finite(name: str, a) -> None:
    a = np.asarray(a, dtype=np.float64)
    bad = np.argwhere(~np.isfinite(a))
    assert bad.size == 0, f"{name}: {len(bad)} non-finite values, first at {bad[0].tolist()}"


@pytest.mark.parametrize("lowlevel", sorted(LOWLEVEL))
@pytest.mark.parametrize("highlevel", sorted(HIGHLEVEL))
@pytest.mark.parametrize("data_name", ["toy", "gc"])
def test_every_number_is_finite(data_name, highlevel, lowlevel):
    from topotorch.evaluation.driver import evaluate
    from topotorch.predictor import TopologyInformedPredictor

    data = dataset(data_name)
    model = TopologyInformedPredictor(_build(HIGHLEVEL[highlevel]), _build(LOWLEVEL[lowlevel]))
    model.fit(data.train)
    T = data.test.n_steps
    horizons = np.arange(1, T + 1)
    result = evaluate(model, {"naive": baseline(data_name)}, data.test, horizons)

    # P(h | p) at every horizon: finite rows that sum to one
    _finite("class_probs", result.class_probs)
    np.testing.assert_allclose(result.class_probs.sum(-1), 1.0, rtol=1e-9)
    for name, values in result.signature.items():
        _finite(f"signature {name}", values)
    for method, metrics in result.methods.items():
        for name, values in metrics.items():
            assert values.shape == (len(data.test), T), (method, name)
            _finite(f"{method} {name}", values)

    # mixture weights at every horizon, and the whole posterior at a few of them
    Y = data.test.trajectories
    log_w, log_w_full, per_horizon = model.lowlevel.iter_posterior_grid(
        Y, horizons, result.class_probs, model.candidates_
    )
    for name, lw in (("log weights", log_w), ("log weights (all T)", log_w_full)):
        assert not np.isnan(lw).any() and (lw < np.inf).all(), name
        np.testing.assert_allclose(np.exp(lw).sum(-1), 1.0, rtol=1e-9)
    for j, means, covs in per_horizon:
        _finite(f"means at t={horizons[j]}", means)
        _finite(f"covariances at t={horizons[j]}", covs)
    for t in (0, 1, T // 2, T):
        mix = model.posterior(Y, t)
        assert not np.isnan(mix.log_weights).any()
        _finite(f"posterior means at t={t}", mix.means)
        _finite(f"posterior covariances at t={t}", mix.covs)
