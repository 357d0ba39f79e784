"""Random text and random arrays through every loader, the signatures and the predictors.

The only exceptions that may escape are topotorch's documented types (DataError for
trajectory files and arrays, SceneError for scenes, ModelFileError for model files;
TypeError only for arguments of the wrong Python type), and whatever is returned is finite.
"""

from __future__ import annotations

import functools
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from topotorch.errors import DataError, ModelFileError, SceneError

# deterministic examples so the suite gives the same verdict on every run
FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
FUZZ_SLOW = settings(FUZZ, max_examples=60)

# values a recording or a query may hold: ordinary, extreme, and not numbers at all
WILD = st.one_of(
    st.floats(-30.0, 30.0),
    st.sampled_from([0.0, np.nan, np.inf, -np.inf, 1e12, -1e12, 1e200, 1e308, 5e-324]),
    st.floats(allow_nan=True, allow_infinity=True),
)


@functools.cache
def _workdir() -> Path:
    # one folder for the whole module: hypothesis examples cannot take tmp_path
    return Path(tempfile.mkdtemp(prefix="topotorch-fuzz-"))


@pytest.fixture(scope="module", autouse=True)
def _remove_workdir():
    yield
    if _workdir.cache_info().currsize:
        shutil.rmtree(_workdir(), ignore_errors=True)
        _workdir.cache_clear()


def _write(name: str, data: bytes | str) -> Path:
    path = _workdir() / name
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        path.write_text(data, encoding="utf-8", errors="surrogatepass")
    else:
        path.write_bytes(data)
    return path


def _finite_tracks(tracks) -> None:
    for t in tracks:
        assert len(t.times) == len(t.points) >= 1
        assert np.isfinite(t.times).all() and np.isfinite(t.points).all()
        assert np.all(np.diff(t.times) > 0)


# --- text for the file loaders ---------------------------------------------------------

_TOKEN = st.one_of(
    st.integers(-5, 400).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e12", "1e400", "x", "", "time", "id", "#",
                     '"', "1,5", "\x00", "é"]),
)
_SEP = st.sampled_from([",", ";", "\t", " ", "|", ",,", "  "])


@st.composite
def table_text(draw) -> str:
    """Rows of delimited tokens, often numeric, sometimes broken."""
    sep = draw(_SEP)
    n_cols = draw(st.integers(0, 6))
    rows = draw(st.lists(st.lists(_TOKEN, min_size=max(0, n_cols - 1), max_size=n_cols + 1),
                         max_size=12))
    lines = [sep.join(r) for r in rows]
    if draw(st.booleans()):
        lines.insert(0, sep.join(["time", "agent", "x", "y"][: max(n_cols, 1)]))
    return "\n".join(lines) + draw(st.sampled_from(["", "\n", "\r\n"]))


TEXT = st.one_of(table_text(), st.text(max_size=200))


@FUZZ
@given(text=TEXT)
def test_csv_reader(text):
    from topotorch.data.csv import read_csv_tracks

    try:
        tracks = read_csv_tracks(_write("t.csv", text))
    except DataError:
        return
    _finite_tracks(tracks)


@FUZZ
@given(text=TEXT)
def test_the_fast_reader_agrees_with_the_line_by_line_one(text):
    from topotorch.data.csv import read_csv_tracks

    path = _write("f.csv", text)

    def read(fast):
        try:
            return [(t.id, t.source, t.times.tolist(), t.points.tolist())
                    for t in read_csv_tracks(path, fast=fast)]
        except DataError as err:
            return ("DataError", str(err))

    assert read(True) == read(False)


@FUZZ
@given(text=TEXT)
def test_atc_reader(text):
    from topotorch.data.atc import read_atc_csv

    try:
        tracks = read_atc_csv(_write("atc.csv", text))
    except DataError:
        return
    _finite_tracks(tracks)


@FUZZ_SLOW
@given(data=st.one_of(table_text().map(lambda s: s.encode("utf-8", "surrogatepass")),
                      st.binary(max_size=200)))
def test_gc_annotation_reader(data):
    import json

    from topotorch.data.gc import read_gc_annotations

    root = _workdir() / "gc"
    (root / "Annotation").mkdir(parents=True, exist_ok=True)
    (root / "H.json").write_text(json.dumps({"homog": [[0, 0.05, 0], [0.05, 0, 0], [0, 0, 1]]}))
    (root / "Annotation" / "000001.txt").write_bytes(data)
    try:
        tracks = read_gc_annotations(root)
    except DataError:
        return
    _finite_tracks(tracks)


# --- scenes ----------------------------------------------------------------------------

_COORD = st.one_of(st.integers(-3, 25), st.floats(-5, 25), st.sampled_from(
    [np.nan, np.inf, 1e300, -1e300, 1e-300, "a", None, True]))
_POLY = st.one_of(st.lists(st.lists(_COORD, min_size=1, max_size=3), max_size=7),
                  _COORD, st.text(max_size=5))
_OBSTACLE = st.one_of(
    st.fixed_dictionaries(
        {"polygon": _POLY},
        optional={"name": st.one_of(st.text(max_size=4), st.integers()),
                  "reference_point": st.one_of(st.lists(_COORD, max_size=3), _COORD),
                  "ray_direction": st.one_of(st.lists(_COORD, max_size=3), _COORD),
                  "colour": st.just("red")},
    ),
    _COORD, st.lists(_COORD, max_size=3),
)
_SCENE = st.fixed_dictionaries(
    {},
    optional={
        "boundary": st.one_of(_POLY, st.just([[0, 0], [20, 0], [20, 20], [0, 20]])),
        "obstacles": st.one_of(st.lists(_OBSTACLE, max_size=3), _COORD),
        "ray_direction": st.one_of(st.lists(_COORD, max_size=3), _COORD),
        "name": st.one_of(st.text(max_size=5), st.integers(), st.none()),
    },
)


@FUZZ
@given(data=st.one_of(_SCENE, st.text(max_size=120)))
def test_scene_loader(data):
    import yaml

    from topotorch.topology.scene import Scene

    text = data if isinstance(data, str) else yaml.safe_dump(data, allow_unicode=True)
    path = _write("scene.yaml", text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # rays through other obstacles only warn
        try:
            scene = Scene.from_yaml(path)
        except SceneError:
            return
    assert np.isfinite(scene.boundary).all() and np.isfinite(scene.ray_lengths).all()
    assert all(np.isfinite(o.polygon).all() for o in scene.obstacles)


# --- model files -----------------------------------------------------------------------


@functools.cache
def toy_models():
    """The toy data, a fitted VOMP + ClassGMM model, its naive baseline and its file."""
    from topotorch.data.toy import make_toy_dataset
    from topotorch.highlevel.vomp import VOMP
    from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
    from topotorch.predictor import NaivePredictor, TopologyInformedPredictor

    data = make_toy_dataset(120, seed=0, n_steps=12)
    expert = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2)
    model = TopologyInformedPredictor(VOMP(), expert).fit(data.train)
    baseline = NaivePredictor(NaiveGMM.matching(model.lowlevel)).fit(data.train)
    path = _workdir() / "good.pt"
    model.save(path, baselines={"naive": baseline})
    return data, model, baseline, path.read_bytes()


@FUZZ_SLOW
@given(
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=4),
    junk=st.binary(max_size=64),
    kind=st.sampled_from(["mutated", "junk"]),
)
def test_model_file_loader(cut, flips, junk, kind):
    import topotorch

    good = toy_models()[3]
    if kind == "junk":
        blob = junk
    else:
        raw = bytearray(good[: max(1, int(round(cut * len(good)))) if cut < 0.98 else None])
        for where, value in flips:
            raw[min(len(raw) - 1, int(where * len(raw)))] = value
        blob = bytes(raw)
    try:
        model = topotorch.load(_write("model.pt", blob)).model
    except ModelFileError:
        return
    # a file that still loads must still predict
    mix = model.posterior(np.full((1, 12, 2), 5.0), 3)
    assert np.isfinite(mix.means).all() and not np.isnan(mix.log_weights).any()


# --- signatures ------------------------------------------------------------------------

TRAJ = st.one_of(
    hnp.arrays(np.float64, st.tuples(st.integers(0, 4), st.integers(0, 12), st.just(2)),
               elements=WILD),
    hnp.arrays(np.float64, st.tuples(st.integers(0, 3), st.integers(0, 6), st.integers(1, 3)),
               elements=st.floats(-10, 10)),
)
RAGGED = st.lists(hnp.arrays(np.float64, st.tuples(st.integers(0, 10), st.just(2)),
                             elements=WILD), max_size=4)


def _scene():
    from topotorch.data.toy import toy_scene

    return toy_scene()


def _valid_word(w, scene) -> bool:
    return isinstance(w, tuple) and all(a in scene.alphabet for a in w)


@FUZZ
@given(trajs=st.one_of(TRAJ, RAGGED))
def test_signatures(trajs):
    from topotorch.topology import partial_signatures, signature, signatures

    scene = _scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # points inside obstacles only warn
        try:
            words = signatures(trajs, scene)
        except DataError:
            words = None
        if words is not None:
            assert len(words) == len(trajs)
            assert all(_valid_word(w, scene) for w in words)
        try:
            partial = partial_signatures(trajs, scene)
        except DataError:
            partial = None
        if partial is not None:
            assert [len(p) for p in partial] == [len(t) for t in trajs]
            assert all(_valid_word(w, scene) for p in partial for w in p)
            if words is not None:  # the last partial is the full word
                assert [p[-1] for p in partial if len(p)] == [
                    w for w, t in zip(words, trajs, strict=True) if len(t)
                ]
        for t in list(trajs)[:2]:
            try:
                w = signature(t, scene)
            except DataError:
                continue
            assert _valid_word(w, scene)


# --- predict_proba ---------------------------------------------------------------------


@functools.cache
def highlevel_models():
    from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel
    from topotorch.highlevel.ngram import NGram
    from topotorch.highlevel.vomp import VOMP

    words = [(), (1,), (1, 2), (1,), (), (1, 2), (2,), (1,), ()] * 4
    alphabet = (1, 2, -1, -2)
    return [
        VOMP().fit(words, alphabet=alphabet),
        NGram().fit(words, alphabet=alphabet),
        AutoregressiveSignatureModel(max_epochs=2, hidden_size=8).fit(words, alphabet=alphabet),
    ]


PARTIALS = st.lists(
    st.one_of(st.lists(st.integers(-4, 4), max_size=6), st.tuples(st.integers(-9, 9))),
    min_size=1, max_size=6,
)


@FUZZ
@given(partials=PARTIALS, which=st.integers(0, 2))
def test_predict_proba(partials, which):
    model = highlevel_models()[which]
    try:
        probs = model.predict_proba(partials)
    except DataError:
        bad = [a for p in partials for a in p if a not in model.alphabet_]
        assert bad  # only letters outside the alphabet (or 0) are refused
        return
    assert probs.shape == (len(partials), len(model.candidates_))
    assert np.isfinite(probs).all() and (probs >= 0).all()
    np.testing.assert_allclose(probs.sum(1), 1.0, rtol=1e-9)


# --- posterior -------------------------------------------------------------------------

CLASS_PROB = st.one_of(st.floats(0.0, 5.0), st.sampled_from([0.0, -0.5, np.nan, np.inf, 1e300]))


@st.composite
def posterior_inputs(draw):
    b = draw(st.integers(1, 3))
    t = draw(st.integers(0, 13))
    y = draw(hnp.arrays(np.float64, (b, t, 2), elements=st.one_of(st.floats(0, 10), WILD)))
    t_obs = draw(st.integers(-2, 14))
    n_cand = draw(st.integers(1, 4))
    probs = draw(st.one_of(st.none(), hnp.arrays(np.float64, (b, n_cand), elements=CLASS_PROB)))
    candidates = draw(st.lists(st.sampled_from([(), (1,), (1, 2), (2,), (1, -1)]),
                               min_size=n_cand, max_size=n_cand))
    return y, t_obs, probs, candidates


def _check_mixture(mix, b) -> None:
    assert mix.log_weights.shape[0] == b
    assert not np.isnan(mix.log_weights).any()
    assert (mix.log_weights < np.inf).all()
    np.testing.assert_allclose(np.exp(mix.log_weights).sum(1), 1.0, rtol=1e-9)
    assert np.isfinite(mix.means).all() and np.isfinite(mix.covs).all()


@FUZZ
@given(inputs=posterior_inputs(), naive=st.booleans())
def test_posterior(inputs, naive):
    y, t_obs, probs, candidates = inputs
    _, model, baseline, _ = toy_models()
    expert = baseline.expert if naive else model.lowlevel
    try:
        mix = expert.posterior(y, t_obs, probs, candidates if probs is not None else None)
    except DataError:
        return
    _check_mixture(mix, len(y))


@FUZZ_SLOW
@given(y=hnp.arrays(np.float64, (2, 12, 2), elements=WILD), t_obs=st.integers(0, 12))
def test_predictor_posterior(y, t_obs):
    _, model, _, _ = toy_models()
    try:
        mix = model.posterior(y, t_obs)
    except DataError:
        assert not np.isfinite(y[:, :t_obs]).all() or np.abs(y[:, :t_obs]).max() > 1e100
        return
    _check_mixture(mix, 2)


def test_invalid_class_probs_are_refused_and_unnormalised_rows_renormalised():
    _, model, _, _ = toy_models()
    gmm = model.lowlevel
    y = np.full((2, 12, 2), 5.0)
    c = len(gmm.classes_)
    for bad in (-0.1, np.nan, np.inf):
        probs = np.ones((2, c))
        probs[1, 0] = bad
        with pytest.raises(DataError, match=r"rows \[1\]"):
            gmm.posterior(y, 4, probs)
    p = np.arange(1.0, c + 1.0)[None].repeat(2, 0)
    a, b = gmm.posterior(y, 4, p), gmm.posterior(y, 4, 7.0 * p)
    np.testing.assert_allclose(a.log_weights, b.log_weights, atol=1e-12)
