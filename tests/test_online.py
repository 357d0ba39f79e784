"""OnlinePredictor: equal to the batch posterior on every prefix, incremental signatures,
timestamp checks, off-scene tracks; the fixed-rate toy time base."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest

import topotorch
from tests.conftest import make_scene_a
from topotorch.data.resampling import resample_fixed_rate
from topotorch.data.toy import make_toy_dataset
from topotorch.data.trajectories import Track
from topotorch.errors import ConfigError, DataError, OffSceneWarning
from topotorch.highlevel.ngram import NGram
from topotorch.highlevel.vomp import VOMP
from topotorch.io import ModelBundle
from topotorch.lowlevel.base import LowLevelExpert
from topotorch.lowlevel.gmm import ClassGMM
from topotorch.online import OnlinePredictor
from topotorch.predictor import TopologyInformedPredictor
from topotorch.topology import partial_signatures, signatures
from topotorch.topology.words import reduce

TOL = 1e-8
DT = 0.5


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(300, seed=1, n_steps=25)


@pytest.fixture(scope="module")
def toy_model(toy):
    return TopologyInformedPredictor(VOMP(), ClassGMM(allocation="fixed", covariance="full",
                                                      basis="none", n_components=2)).fit(toy.train)


@pytest.fixture(scope="module")
def fixed_rate_model():
    data = make_toy_dataset(300, seed=2, n_steps=25, time_base="fixed_rate", dt=DT)
    expert = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2)
    model = TopologyInformedPredictor(VOMP(), expert).fit(data.train)
    return model


def fixed_rate(model):
    """What topotorch.load returns for a model trained with time_base: fixed_rate."""
    return ModelBundle(model, time_base="fixed_rate", dt=DT)


def assert_same_posterior(pred, batch):
    mix = pred.mixture
    np.testing.assert_allclose(mix.weights, batch.weights, rtol=0, atol=TOL)
    np.testing.assert_allclose(mix.means, batch.means, rtol=0, atol=TOL)
    np.testing.assert_allclose(mix.covs, batch.covs, rtol=0, atol=TOL)
    np.testing.assert_array_equal(mix.component_class, batch.component_class)
    assert mix.classes == batch.classes


def candidate_posterior(model, batch):
    """P(h | p, Y) over the candidates from a batch mixture's class weights."""
    out = np.zeros(len(model.candidates_))
    probs = np.exp(batch.class_log_probs()[0])
    for c, w in enumerate(batch.classes):
        out[model.candidates_.index(reduce(w))] += probs[c]
    return out / out.sum()


# ------------------------------------------------------------------ batch equality
def test_every_step_equals_the_batch_posterior_on_the_same_prefix(toy, toy_model):
    online = OnlinePredictor(toy_model)
    T = toy.train.n_steps
    for Y in toy.test.trajectories[:4]:
        online.reset()
        for t in range(1, T + 1):
            pred = online.update(Y[t - 1])
            batch = toy_model.posterior(Y[None, :t], t)
            assert pred.step == t and pred.time is None
            assert_same_posterior(pred, batch)
            partial = toy_model.partial_words(Y[None], t)[0]
            assert pred.partial == partial
            np.testing.assert_allclose(pred.prior_probs, toy_model.class_probs([partial])[0])
            posterior = candidate_posterior(toy_model, batch)
            np.testing.assert_allclose(pred.class_probs, posterior, atol=TOL)
            assert pred.top_class == toy_model.candidates_[int(np.argmax(posterior))]
        assert pred.complete
        np.testing.assert_array_equal(pred.future_mean(), np.zeros((0, 2)))


def test_fixed_rate_stream_is_resampled_onto_the_grid_as_it_arrives(fixed_rate_model):
    """Irregular observations: some updates complete no step, some several; every
    prediction equals the batch posterior on the resampled prefix."""
    model = fixed_rate_model
    online = OnlinePredictor(fixed_rate(model))
    assert online.dt == DT
    rng = np.random.default_rng(3)
    gaps = rng.choice([0.1, 0.2, 1.3], size=60)
    times = 2.0 + np.concatenate([[0.0], np.cumsum(gaps)])
    # a smooth walk from the left edge towards the right, 1 m/s
    arc = times - times[0]
    points = np.stack([0.7 * arc, 1.0 + 0.1 * arc + 0.2 * np.sin(arc)], -1)
    keep = points[:, 0] < 9.5
    track = Track("walk", times[keep], points[keep])
    grid, valid = resample_fixed_rate(track, model.n_steps_, DT)
    seen_zero = seen_many = False
    last = 0
    for p, t in zip(track.points, track.times, strict=True):
        pred = online.update(p, t=t)
        expected = int(np.sum(valid & (times[0] + DT * np.arange(model.n_steps_) <= t + 1e-9)))
        assert pred.step == expected
        seen_zero |= pred.step == last
        seen_many |= pred.step > last + 1
        last = pred.step
        np.testing.assert_allclose(pred.time, times[0] + DT * (pred.step - 1))
        assert_same_posterior(pred, model.posterior(grid[None, : pred.step], pred.step))
    assert seen_zero and seen_many
    assert last == valid.sum()


def test_an_expert_without_incremental_conditioning_is_asked_on_the_whole_prefix(toy, toy_model):
    class PosteriorOnly(LowLevelExpert):
        """Delegates to a fitted ClassGMM but hides its conditioning tables."""

        def __init__(self, inner):
            self.inner = inner
            self.classes_, self.n_steps_ = inner.classes_, inner.n_steps_
            self.n_components_ = inner.n_components_
            self.calls = 0

        def fit(self, X, words):
            return self

        def posterior(self, Y, t_obs, class_probs=None, candidates=None):
            self.calls += 1
            return self.inner.posterior(Y, t_obs, class_probs, candidates)

    wrapped = PosteriorOnly(toy_model.lowlevel)
    model = TopologyInformedPredictor(toy_model.highlevel, wrapped)
    model.scene_, model.n_steps_ = toy_model.scene_, toy_model.n_steps_
    online = OnlinePredictor(model)
    Y = toy.test.trajectories[5]
    for t in range(1, 11):
        pred = online.update(Y[t - 1])
        assert_same_posterior(pred, toy_model.posterior(Y[None, :t], t))
    assert wrapped.calls == 10


def test_points_after_the_last_step_are_checked_but_not_used(toy, toy_model):
    online = OnlinePredictor(toy_model)
    Y = toy.test.trajectories[0]
    T = toy_model.n_steps_
    for p in Y:
        online.update(p)
    again = online.update(Y[-1] + 0.1)
    assert again.step == T and again.complete
    assert_same_posterior(again, toy_model.posterior(Y[None], T))
    with pytest.raises(DataError, match="two finite numbers"):
        online.update([np.nan, 1.0])


# ------------------------------------------------------------------ partial signatures
def scene_a_model(highlevel, n_steps: int = 40):
    """A ClassGMM over Scene A's classes, from given components (no fitting)."""
    scene = make_scene_a()
    words = [(1,), (1,), (1, 2), (), (-1,), (2,), (-2, -1), (1, -2)]
    classes = sorted(set(words), key=lambda w: (len(w), w))
    rng = np.random.default_rng(0)
    tt = np.arange(n_steps)
    kt = np.exp(-0.5 * ((tt[:, None] - tt[None]) / 6.0) ** 2)
    covs = np.array([np.kron(kt, np.eye(2)) + 1e-3 * np.eye(2 * n_steps)] * len(classes))
    means = rng.normal(0, 2, (len(classes), n_steps, 2))
    gmm = ClassGMM.from_components(means, covs, np.arange(len(classes)), classes)
    model = TopologyInformedPredictor(highlevel.fit(words, alphabet=scene.alphabet), gmm)
    model.scene_, model.n_steps_ = scene, n_steps
    return model


WORKED_PATHS = [
    [(-1, 1), (1, 1)],
    [(1, 1), (-1, 1)],
    [(-1, -1), (1, -1)],
    [(-1, 1), (3, 1)],
    [(3, 1), (-1, 1)],
    [(-1, 1), (0, 1), (1, 1)],
    [(-1, 1), (0, 1), (-1, 1)],
    [(-1, 1), (0.5, 1), (-0.5, 2), (1, 1)],
    [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 0)],
    [(0, 1), (0, 3), (1, 3)],  # along the ray, then off it
]


def random_walks(n: int, n_steps: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    start = rng.uniform([-2, -1], [4, 3], (n, 1, 2))
    return list(start + np.cumsum(rng.normal(0, 0.9, (n, n_steps, 2)), axis=1))


@pytest.mark.parametrize("highlevel", [VOMP(), NGram(n=2)], ids=["vomp", "ngram"])
def test_partial_signature_sequence_equals_partial_signatures(highlevel):
    model = scene_a_model(highlevel)
    online = OnlinePredictor(model)
    paths = [np.array(p, dtype=float) for p in WORKED_PATHS] + random_walks(30, 40, seed=4)
    n_letters = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OffSceneWarning)  # random walks may cross obstacles
        for path in paths:
            online.reset()
            got = []
            for p in path:
                pred = online.update(p)
                got.append(pred.partial)
                expected_next = model.highlevel.next_letter_proba([pred.partial])[0]
                np.testing.assert_allclose(pred.next_letter_probs, expected_next, atol=1e-12)
            assert got == partial_signatures(path, model.scene_)
            assert got[-1] == signatures([path], model.scene_, on_collision="ignore")[0]
            n_letters += len(signatures([path], model.scene_, reduce=False,
                                        on_collision="ignore")[0])
    assert n_letters > 50  # the walks do cross rays, in both directions


def walked_state(vomp, word) -> int:
    """The state of the fitted VOMP's automaton after reading ``word`` from its start."""
    automaton = vomp.automaton_
    state = automaton.start
    for letter in word:
        state = automaton.transitions[state, vomp.alphabet_.index(letter)]
    return int(state)


def test_automaton_state_follows_the_reduced_partial_through_cancellations():
    model = scene_a_model(VOMP(max_context=2, epsilon=0.0))
    online = OnlinePredictor(model)
    # across ray 1 and back (cancels), across ray 1 and ray 2
    path = np.array([(-1, 1), (0.5, 1), (-0.5, 1.5), (0.5, 2), (3, 2)], dtype=float)
    partials = []
    for p in path:
        online.update(p)
        partials.append(online.partial)
        assert online.automaton_state == walked_state(model.highlevel, online.partial)
    assert partials == [(), (1,), (), (1,), (1, 2)]


# ------------------------------------------------------------------ bad input
def test_out_of_order_repeated_and_mixed_timestamps_are_clear_errors(fixed_rate_model):
    online = OnlinePredictor(fixed_rate(fixed_rate_model))
    online.update([0.5, 2.0], t=10.0)
    online.update([0.8, 2.0], t=10.6)
    with pytest.raises(DataError, match=r"time 10\.6 s repeats the previous time"):
        online.update([0.9, 2.0], t=10.6)
    with pytest.raises(DataError, match=r"time 9\.0 s is before the previous time 10\.6 s"):
        online.update([0.9, 2.0], t=9.0)
    with pytest.raises(DataError, match="no timestamp after timed updates"):
        online.update([0.9, 2.0])
    with pytest.raises(DataError, match="not finite"):
        online.update([0.9, 2.0], t=float("inf"))
    # a rejected update changes nothing: the next good one continues the track
    pred = online.update([1.1, 2.0], t=11.1)
    grid, _ = resample_fixed_rate(
        Track("t", np.array([10.0, 10.6, 11.1]), np.array([[0.5, 2.0], [0.8, 2.0], [1.1, 2.0]])),
        fixed_rate_model.n_steps_, DT,
    )
    assert pred.step == 3
    assert_same_posterior(pred, fixed_rate_model.posterior(grid[None, :3], 3))
    online.reset()
    with pytest.raises(DataError, match="not finite"):
        online.update([0.5, 2.0], t=float("nan"))
    online.update([0.5, 2.0])  # the rejected timestamp did not make the track timed
    with pytest.raises(DataError, match="a timestamp after untimed updates"):
        online.update([0.6, 2.0], t=1.0)


def test_dt_comes_from_the_model_file_or_the_caller(toy_model, fixed_rate_model, tmp_path):
    assert OnlinePredictor(toy_model).dt is None
    assert OnlinePredictor(fixed_rate_model).dt is None  # a bare predictor has no time base
    fixed_rate_model.save(tmp_path / "m.pt", time_base="fixed_rate", dt=DT)
    bundle = topotorch.load(tmp_path / "m.pt")
    assert (bundle.time_base, bundle.dt) == ("fixed_rate", DT)
    assert OnlinePredictor(bundle).dt == DT
    assert OnlinePredictor(bundle, dt=0.2).dt == 0.2
    toy_model.save(tmp_path / "n.pt")
    assert OnlinePredictor(topotorch.load(tmp_path / "n.pt")).dt is None
    with pytest.raises(ConfigError, match="needs dt > 0"):
        toy_model.save(tmp_path / "bad.pt", time_base="fixed_rate")
    with pytest.raises(ConfigError, match="dt must be a positive"):
        OnlinePredictor(toy_model, dt=-1.0)
    with pytest.raises(ConfigError, match="fitted TopologyInformedPredictor"):
        OnlinePredictor(TopologyInformedPredictor(VOMP(), ClassGMM()))
    assert topotorch.OnlinePredictor is OnlinePredictor


@pytest.mark.parametrize(
    "bad_point, flag",
    [((-3.0, 5.0), "outside_region"), ((4.0, 4.0), "in_obstacle")],
    ids=["leaves-region", "enters-obstacle"],
)
def test_off_scene_track_is_flagged_and_the_next_track_is_clean(toy, toy_model, bad_point, flag):
    online = OnlinePredictor(toy_model)
    Y = toy.test.trajectories[1]
    online.update(Y[0])
    online.update(Y[1])
    with pytest.warns(OffSceneWarning, match="outside the scene's region|inside an obstacle"):
        pred = online.update(bad_point)
    assert getattr(pred, flag) and pred.step == 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once per track, not at every point
        pred = online.update(Y[3])
    assert getattr(pred, flag)
    online.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for t in range(1, 6):
            pred = online.update(Y[t - 1])
    assert not pred.outside_region and not pred.in_obstacle
    assert_same_posterior(pred, toy_model.posterior(Y[None, :5], 5))


def test_points_on_the_region_boundary_are_inside(toy, toy_model):
    online = OnlinePredictor(toy_model)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pred = online.update([0.0, 5.0])  # toy tracks start on the left edge
    assert not pred.outside_region


# ------------------------------------------------------------------ toy time bases
def test_fixed_rate_toy_points_are_dt_apart_and_held_at_the_exit():
    speed, dt = 1.3, 0.25
    fixed = make_toy_dataset(120, seed=4, n_steps=50, time_base="fixed_rate", dt=dt)
    norm = make_toy_dataset(120, seed=4, n_steps=50)
    for split in ("train", "test"):
        data = getattr(fixed, split)
        n_valid = data.valid_mask.sum(axis=1)
        assert data.ids == getattr(norm, split).ids
        ref = getattr(norm, split).trajectories  # the same paths, spaced along their length
        step = np.linalg.norm(np.diff(data.trajectories, axis=1), axis=2)
        for X, R, k, d, s in zip(data.trajectories, ref, n_valid, data.durations, step,
                                 strict=True):
            assert k == min(50, int(np.floor(d / dt + 1e-9)) + 1)
            # a chord of the path is no longer than the walk along it
            assert np.all(s[: k - 1] <= speed * dt + 1e-9)
            # after the exit, the exit point (the path's end) is held
            np.testing.assert_array_equal(X[k:], np.repeat(R[-1:], 50 - k, axis=0))
            np.testing.assert_array_equal(X[0], R[0])
        assert data.words == signatures(data.trajectories, data.scene)
    assert fixed.info["time_base"] == "fixed_rate" and norm.info["time_base"] == "normalized"
    with pytest.raises(ValueError, match="time_base must be one of"):
        make_toy_dataset(20, time_base="index")
    with pytest.raises(ValueError, match="dt > 0"):
        make_toy_dataset(20, time_base="fixed_rate", dt=0.0)


GC_ROOT = Path(os.environ.get("TOPOTORCH_GC_ROOT",
                              Path(__file__).resolve().parents[2] / "shared" / "data" / "gc"))


@pytest.mark.skipif(not (GC_ROOT / "Annotation").is_dir(),
                    reason=f"Grand Central data not found at {GC_ROOT} (set TOPOTORCH_GC_ROOT)")
def test_grand_central_fixed_rate_model_streams_like_the_batch_posterior():
    from topotorch.data.gc import make_gc_dataset

    dt = 2.0
    data = make_gc_dataset(GC_ROOT, limit=600, n_steps=20, time_base="fixed_rate", dt=dt,
                           split={"n_train": 150, "n_test": 30})
    valid = data.test.valid_mask.sum(axis=1)
    assert valid.min() >= 1 and valid.max() <= 20
    expert = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2)
    model = TopologyInformedPredictor(VOMP(), expert).fit(data.train)
    online = OnlinePredictor(model, dt=dt)
    Y = data.test.trajectories[int(np.argmax(valid))]
    for k in range(20):
        pred = online.update(Y[k], t=1000.0 + dt * k)  # one observation per grid step
        assert pred.step == k + 1
        assert_same_posterior(pred, model.posterior(Y[None, : k + 1], k + 1))


def test_far_away_points_still_give_weights_that_sum_to_one(toy, toy_model):
    online = OnlinePredictor(toy_model)
    Y = toy.test.trajectories[2] + 1e9  # far outside the region and every component
    with pytest.warns(OffSceneWarning):
        for t in range(1, 4):
            pred = online.update(Y[t - 1])
            batch = toy_model.posterior(Y[None, :t], t)
            assert pred.mixture.weights.sum() == pytest.approx(1.0, abs=1e-12)
            np.testing.assert_allclose(pred.mixture.weights, batch.weights, atol=TOL)
            assert np.isfinite(pred.mixture.means).all() and np.isfinite(pred.class_probs).all()


# -- one crossing kernel online and offline, per-obstacle ray directions included ---------


def _mixed_direction_scene():
    from topotorch.topology.scene import Obstacle, Scene

    return Scene(
        boundary=[[0, 0], [16, 0], [16, 10], [0, 10]],
        obstacles=[
            Obstacle([[3, 4], [4, 4], [4, 5], [3, 5]]),
            Obstacle([[7, 4.5], [9, 4.5], [9, 5.5], [7, 5.5]], ray_direction=[1, 0]),
            Obstacle([[11, 2], [12, 2], [12, 3], [11, 3]], ray_direction=[-0.6, -0.8]),
        ],
    )


def test_signature_tracker_follows_the_batch_kernel_with_mixed_ray_directions():
    from topotorch.topology import SignatureTracker

    scene = _mixed_direction_scene()
    tracker = SignatureTracker(scene)
    # the issue's example: obstacle 2's ray points right, the path passes right of it
    for p in ([8.0, 1.0], [8.0, 9.0]):
        tracker.update(p)
    assert tracker.word == signatures(np.array([[[8.0, 1.0], [8.0, 9.0]]]), scene)[0] == (-2,)
    rng = np.random.default_rng(0)
    for _ in range(60):
        n = int(rng.integers(2, 40))
        path = np.cumsum(rng.normal(0, 1.5, (n, 2)), axis=0) + [8.0, 5.0]
        path = np.clip(path, 0.1, [15.9, 9.9])
        expected = partial_signatures(path[None], scene)[0]
        tracker.reset()
        got = []
        for p in path:
            tracker.update(p)
            got.append(tracker.word)
        assert got == list(expected)


def test_online_partials_equal_the_batch_ones_with_mixed_ray_directions():
    scene = _mixed_direction_scene()
    rng = np.random.default_rng(1)
    n, t = 120, 20
    starts = np.column_stack([rng.uniform(0.5, 2, n), rng.uniform(0.5, 9.5, n)])
    ends = np.column_stack([rng.uniform(14, 15.5, n), rng.uniform(0.5, 9.5, n)])
    s = np.linspace(0, 1, t)[None, :, None]
    mid = np.column_stack([rng.uniform(5, 11, n), rng.uniform(0.5, 9.5, n)])[:, None]
    X = (1 - s) ** 2 * starts[:, None] + 2 * (1 - s) * s * mid + s**2 * ends[:, None]
    from topotorch.data.trajectories import TrajectorySet

    data = TrajectorySet(X, signatures(X, scene, on_collision="ignore"), scene)
    model = TopologyInformedPredictor(VOMP(), ClassGMM(allocation="fixed", covariance="full",
                                                       basis="none", n_components=1)).fit(data)
    online = OnlinePredictor(model)
    for i in range(10):
        online.reset()
        expected = partial_signatures(X[i][None], scene)[0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            got = [online.update(p, t=k * 1.0).partial for k, p in enumerate(X[i])]
        assert got == list(expected), i


def test_points_and_times_the_batch_path_refuses_are_refused_and_change_nothing(
        toy, toy_model, fixed_rate_model):
    Y = toy.test.trajectories[0]
    online = OnlinePredictor(toy_model)
    online.update(Y[0])
    # squared residuals of such a point overflow: every weight would be NaN
    with pytest.raises(DataError, match=r"update 2 of this track: point .* beyond 1e\+12 m"):
        online.update([1e200, -1e200])
    pred = online.update(Y[1])
    assert pred.step == 2
    assert_same_posterior(pred, toy_model.posterior(Y[None, :2], 2))
    # the CSV reader's span check: -1e308 s to 1e308 s would complete every step at once
    online = OnlinePredictor(fixed_rate(fixed_rate_model))
    online.update([1.0, 5.0], t=-1e308)
    with pytest.raises(DataError, match=r"a time span too large to compute \(not finite\)"):
        online.update([2.0, 5.0], t=1e308)
    assert online.step == 1


@pytest.mark.parametrize("tolerance", [float("nan"), -1.0, "far"])
def test_region_tolerance_is_a_finite_distance(toy_model, tolerance):
    with pytest.raises(ConfigError, match=r"region_tolerance must be a finite number of metres"):
        OnlinePredictor(toy_model, region_tolerance=tolerance)
