"""Every kind of bad input, with its documented outcome: a specific error or a logged repair.

The table ``CASES`` is the documentation: each case builds its bad input in a temporary
folder and runs the real code path. ``python -m tests.test_bad_inputs --table`` prints it
as Markdown (name | input | outcome).
"""

from __future__ import annotations

import functools
import json
import logging
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from topotorch.resources import config_dir

ROOT = Path(__file__).resolve().parents[1]
CONF = config_dir()

# --- inputs ---------------------------------------------------------------------------

REGION = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]
BOX = [[8.0, 8.0], [12.0, 8.0], [12.0, 12.0], [8.0, 12.0]]
# pixels (row, column) to metres: x = 0.05 * column, y = 0.05 * row
H_GC = [[0.0, 0.05, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, 1.0]]


def write_scene(tmp: Path, name: str = "scene.yaml", **changes) -> Path:
    """A 20 m square with one 4 m box in the middle (ray up), with keys replaced."""
    data = {"name": "box", "boundary": REGION, "obstacles": [{"name": "box", "polygon": BOX}]}
    data.update(changes)
    data = {k: v for k, v in data.items() if v is not None}
    path = tmp / name
    path.write_text(yaml.safe_dump(data))
    return path


def walk(agent: int, n: int = 20) -> list[tuple[float, int, float, float]]:
    """(time, agent, x, y) rows of a left-to-right walk, below the box (even agents) or
    above it (odd agents, crossing the box's ray)."""
    y = 3.0 + 0.3 * agent if agent % 2 == 0 else 15.0 + 0.3 * agent
    return [(0.5 * i, agent, 0.5 + 19.0 * i / (n - 1), y) for i in range(n)]


def good_rows(n_agents: int = 10, n: int = 20) -> list[tuple]:
    return [r for a in range(1, n_agents + 1) for r in walk(a, n)]


def write_csv(path: Path, rows: list[tuple], header: str = "time,agent,x,y") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [header] + [",".join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def csv_with(tmp: Path, extra_lines: list[str]) -> Path:
    """Good tracks followed by some raw lines."""
    path = write_csv(tmp / "tracks.csv", good_rows())
    with path.open("a") as f:
        f.write("\n".join(extra_lines) + "\n")
    return path


def csv_dataset(tmp: Path, rows: list[tuple], **kwargs):
    from topotorch.data.csv import make_csv_dataset

    path = write_csv(tmp / "tracks.csv", rows)
    split = {"n_test": 2, **{k: kwargs.pop(k) for k in ("n_test", "test_fraction")
                             if k in kwargs}}  # SplitSpec fields
    return make_csv_dataset(path, write_scene(tmp), n_steps=kwargs.pop("n_steps", 20),
                            split=split, **kwargs)


def gc_root(tmp: Path, files: dict[str, str]) -> Path:
    """A Grand Central layout: H.json and one annotation file per track."""
    root = tmp / "gc"
    (root / "Annotation").mkdir(parents=True)
    (root / "H.json").write_text(json.dumps({"homog": H_GC}))
    for name, text in files.items():
        (root / "Annotation" / name).write_text(text)
    return root


def gc_track(agent: int, n: int = 20) -> str:
    """The annotation text of :func:`walk` (x_px y_px frame triplets)."""
    return "".join(f"{20 * x:g} {20 * y:g} {10 * i}\n" for i, (_, _, x, y)
                   in enumerate(walk(agent, n)))


def gc_files(**bad: str) -> dict[str, str]:
    files = {f"{a:06d}.txt": gc_track(a) for a in range(1, 11)}
    files.update({f"{name}.txt": text for name, text in bad.items()})
    return files


def read_gc(tmp: Path, text: str):
    from topotorch.data.gc import read_gc_annotations

    return read_gc_annotations(gc_root(tmp, {"000077.txt": text}))


def gc_dataset(tmp: Path, **bad: str):
    from topotorch.data.gc import make_gc_dataset

    return make_gc_dataset(gc_root(tmp, gc_files(**bad)), write_scene(tmp), n_steps=20,
                           split={"n_train": None, "n_test": 2})


@functools.cache
def toy():
    """A small fitted model on the toy data: (data, model, baseline)."""
    from topotorch.data.toy import make_toy_dataset
    from topotorch.highlevel.vomp import VOMP
    from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
    from topotorch.predictor import NaivePredictor, TopologyInformedPredictor

    data = make_toy_dataset(120, seed=0, n_steps=20)
    expert = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2)
    model = TopologyInformedPredictor(VOMP(), expert).fit(data.train)
    baseline = NaivePredictor(NaiveGMM.matching(model.lowlevel)).fit(data.train)
    return data, model, baseline


def toy_model_file(tmp: Path) -> Path:
    _, model, baseline = toy()
    path = tmp / "model.pt"
    model.save(path, baselines={"naive": baseline})
    return path


def load_model(path: Path):
    import topotorch

    return topotorch.load(path)


def evaluate_on(model, baseline, test):
    from topotorch.evaluation.driver import evaluate

    return evaluate(model, {"naive": baseline}, test, [5, 10, 20])


# scored over the unobserved steps whatever the protocol: NaN (nothing to score) at t = T
FUTURE_ONLY = ("coverage_50", "coverage_90", "energy_score")


def finite_result(result) -> bool:
    arrays = [result.class_probs, *result.signature.values()]
    arrays += [v for m in result.methods.values() for k, v in m.items() if k not in FUTURE_ONLY]
    open_future = np.asarray(result.horizons) < result.n_steps
    for m in result.methods.values():
        for name in FUTURE_ONLY:
            if name in m:
                arrays.append(m[name][:, open_future])
                if not np.isnan(m[name][:, ~open_future]).all():
                    return False
    return all(np.isfinite(np.asarray(a, dtype=np.float64)).all() for a in arrays)


def compose_train(overrides: list[str]):
    from hydra import compose, initialize_config_dir

    from tests.pipeline.test_run import registered

    registered()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="bad"):
        return compose("train", overrides=overrides)


def compose_evaluate(overrides: list[str]):
    from hydra import compose, initialize_config_dir

    from tests.pipeline.test_run import registered

    registered()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="bad"):
        return compose("evaluate", overrides=overrides)


# --- the cases ------------------------------------------------------------------------


def _data_error():
    from topotorch.errors import DataError

    return DataError


def _scene_error():
    from topotorch.errors import SceneError

    return SceneError


def _model_error():
    from topotorch.errors import ModelFileError

    return ModelFileError


@dataclass(frozen=True)
class Case:
    """One bad input. ``error`` (a zero-argument callable giving the exception type) and
    ``match`` (a regex on its message), or no error and ``match`` on the log (a repair);
    ``check`` asserts on the result of ``run`` where an outcome also has a value."""

    name: str
    input: str
    outcome: str
    run: Callable[[Path], object]
    error: Callable[[], type[BaseException]] | None = None
    match: str = ""
    check: Callable[[object], bool] | None = None
    pending: str = ""  # why the library does not do this yet (an expected failure)
    after: Callable[[Path], bool] | None = None  # on the folder afterwards, error or not


def _case_csv_missing(tmp):
    from topotorch.data.csv import read_csv_tracks

    return read_csv_tracks(tmp / "nowhere.csv")


def _case_csv(text_lines):
    def run(tmp):
        from topotorch.data.csv import read_csv_tracks

        return read_csv_tracks(csv_with(tmp, text_lines))

    return run


def _case_csv_empty(tmp):
    from topotorch.data.csv import read_csv_tracks

    (tmp / "tracks.csv").write_text("\n  \n")
    return read_csv_tracks(tmp / "tracks.csv")


def _case_csv_out_of_order(tmp):
    rows = good_rows()
    rows[3], rows[7] = rows[7], rows[3]  # agent 1's rows 4 and 8 swapped
    return csv_dataset(tmp, rows)


def _case_csv_duplicate_ids(tmp):
    from topotorch.data.csv import make_csv_dataset

    a = write_csv(tmp / "day1" / "tracks.csv", good_rows())
    return make_csv_dataset([a, a], write_scene(tmp), n_steps=20, split={"n_test": 2})


def _case_gc_missing(tmp):
    from topotorch.data.gc import read_gc_annotations

    return read_gc_annotations(tmp / "no_such_root")


def _case_scene_missing(tmp):
    from topotorch.data.csv import make_csv_dataset

    return make_csv_dataset(write_csv(tmp / "tracks.csv", good_rows()), tmp / "nope.yaml")


def _load_scene(**changes):
    def run(tmp):
        from topotorch.topology.scene import Scene

        return Scene.from_yaml(write_scene(tmp, **changes))

    return run


def _case_no_obstacles(tmp):
    from topotorch.pipeline import evaluate, train

    csv = write_csv(tmp / "tracks.csv", good_rows(12))
    scene = write_scene(tmp, obstacles=[])
    overrides = ["name=no_obstacles", "dataset=csv", f"dataset.path={csv}",
                 f"dataset.scene={scene}", "dataset.n_steps=20", "dataset.split.n_test=3",
                 "lowlevel=per_class", "lowlevel.n_components=2",
                 "evaluation.step_fraction=0.25", "evaluation.progress=false",
                 "evaluation.figures=false"]
    train(compose_train(overrides), output_dir=tmp / "run")
    evaluate(compose_evaluate([f"run_dir={tmp / 'run'}", "evaluation.progress=false",
                               "evaluation.figures=false", "evaluation.step_fraction=0.25"]),
             output_dir=tmp / "eval")
    return json.loads((tmp / "eval" / "metrics.json").read_text())


def _no_obstacle_metrics_ok(metrics) -> bool:
    ours = metrics["methods"]["ours"]
    # KLD is undefined (null) for a one-component mixture: its weights cannot move
    one = metrics["n_components"]["ours"] == 1
    return metrics["n_classes"] == 1 and all(
        (v is None) if (name == "kld" and one) else np.isfinite(v)
        for name, m in ours.items() for v in m.values()
    )


def _case_unseen_signature(tmp):
    data, _, baseline = toy()
    from topotorch.highlevel.vomp import VOMP
    from topotorch.lowlevel.gmm import ClassGMM
    from topotorch.predictor import TopologyInformedPredictor

    seen = [i for i, w in enumerate(data.train.words) if w != (1, 2)]
    unseen = [i for i, w in enumerate(data.train.words) if w == (1, 2)]
    model = TopologyInformedPredictor(VOMP(), ClassGMM(allocation="fixed", covariance="full",
                                                       basis="none", n_components=2))
    model.fit(data.train.subset(seen))
    return evaluate_on(model, baseline, data.train.subset(unseen))


def _case_letter_outside(tmp):
    _, model, _ = toy()
    return model.highlevel.predict_proba([(1,), (1, 7)])


def _case_small_class(min_class_size):
    def run(tmp):
        from topotorch.lowlevel.gmm import ClassGMM

        data, _, _ = toy()
        keep = [i for i, w in enumerate(data.train.words) if w != (1, 2)]
        keep += [i for i, w in enumerate(data.train.words) if w == (1, 2)][:2]
        sub = data.train.subset(sorted(keep))
        gmm = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=3,
                       min_class_size=min_class_size).fit(
            sub.trajectories, sub.words
        )
        return gmm.posterior(data.test.trajectories, 10)

    return run


def _case_one_track_class(tmp):
    from topotorch.lowlevel.gmm import ClassGMM

    data, _, _ = toy()
    keep = [i for i, w in enumerate(data.train.words) if w != (1, 2)]
    one = [i for i, w in enumerate(data.train.words) if w == (1, 2)][0]
    sub = data.train.subset(sorted([*keep, one]))
    gmm = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=3,
                   min_class_size=1, pooling="shrink").fit(
        sub.trajectories, sub.words)
    return gmm, data.train.trajectories[one], gmm.posterior(data.test.trajectories, 10)


def _one_track_class_ok(out) -> bool:
    gmm, track, mix = out
    k = np.flatnonzero(gmm.component_class_ == gmm.classes_.index((1, 2)))
    return bool(
        len(k) == 1 and np.array_equal(gmm.means_[k[0]], track.ravel())
        and np.array_equal(gmm.covariances_[k[0]], gmm.pooled_covariance_)
        and _mixture_ok(mix)
    )


def _mixture_ok(mix) -> bool:
    w = np.exp(mix.log_weights)
    return bool(
        np.isfinite(mix.means).all() and np.isfinite(mix.covs).all()
        and np.allclose(w.sum(1), 1.0)
    )


def _case_one_class(tmp):
    from topotorch.highlevel.vomp import VOMP
    from topotorch.lowlevel.gmm import ClassGMM
    from topotorch.predictor import TopologyInformedPredictor

    data, _, baseline = toy()
    one = [i for i, w in enumerate(data.train.words) if w == (1,)]
    model = TopologyInformedPredictor(VOMP(), ClassGMM(allocation="fixed", covariance="full",
                                                       basis="none", n_components=2))
    model.fit(data.train.subset(one))
    test = data.test.subset([i for i, w in enumerate(data.test.words) if w == (1,)])
    return model.candidates_, evaluate_on(model, baseline, test)


def _one_class_ok(out) -> bool:
    candidates, result = out
    return candidates == [(1,)] and np.all(result.class_probs == 1.0) and finite_result(result)


def _case_upsample(tmp):
    return csv_dataset(tmp, good_rows(10, n=8), n_steps=50)


def _case_query_too_long(tmp):
    _, model, _ = toy()
    return model.posterior(np.zeros((2, 25, 2)) + 5.0, 10)


def _case_t_obs_beyond(tmp):
    _, model, _ = toy()
    return model.posterior(np.zeros((2, 20, 2)) + 5.0, 21)


def _case_other_scene(tmp):
    from topotorch.data.trajectories import TrajectorySet
    from topotorch.topology.scene import Scene

    data, model, baseline = toy()
    other = Scene.from_yaml(write_scene(tmp))
    test = TrajectorySet(data.test.trajectories, data.test.words, other, data.test.ids)
    return evaluate_on(model, baseline, test)


def _case_scene_moved(tmp):
    from topotorch.data.trajectories import TrajectorySet
    from topotorch.topology.scene import Scene

    data, model, baseline = toy()
    moved = model.scene_.to_dict()
    moved["obstacles"][0]["polygon"] = [[x, y - 3.0] for x, y in moved["obstacles"][0]["polygon"]]
    moved["obstacles"][0].pop("reference_point", None)
    other = Scene.from_dict(moved)
    test = TrajectorySet(data.test.trajectories, data.test.words, other, data.test.ids)
    return evaluate_on(model, baseline, test)


def _case_agent_ids_text(tmp):
    from topotorch.data.csv import read_csv_tracks

    path = write_csv(tmp / "ids.csv", [(t, a, x, y) for a in ("1", "01", "1.0")
                                       for t, x, y in ((0.0, 1.0, 1.0), (1.0, 2.0, 1.0))])
    return read_csv_tracks(path)


def _case_concave_obstacle(tmp):
    from topotorch.topology import geometry as geo
    from topotorch.topology.scene import Obstacle

    u_shape = [[0, 0], [6, 0], [6, 5], [4, 5], [4, 1], [2, 1], [2, 5], [0, 5]]
    o = Obstacle(u_shape)
    return geo.contains(o.polygon, o.reference_point[None])[0]


def _tiny_train(extra=()):
    # the GMM's covariance and basis pinned: a run folder's checks do not need them chosen
    return compose_train(["name=folder", "lowlevel=per_class", "lowlevel.covariance=full",
                          "lowlevel.basis=none", "dataset.n=120", "evaluation.n_samples=0",
                          "evaluation.n_resamples=50", "evaluation.progress=false",
                          "evaluation.figures=false", *extra])


def _case_run_folder_held(tmp):
    from topotorch.pipeline import train
    from topotorch.pipeline.outputs import run_folder_lock

    with run_folder_lock(tmp / "run"):
        return train(_tiny_train(), output_dir=tmp / "run")


def _case_rerun_other_config(tmp):
    from topotorch.pipeline import train

    train(_tiny_train(), output_dir=tmp / "run")
    return train(_tiny_train(["lowlevel.n_components=2"]), output_dir=tmp / "run")


def _case_evaluate_into_training_folder(tmp):
    from topotorch.pipeline import evaluate, train

    train(_tiny_train(), output_dir=tmp / "run")
    before = (tmp / "run" / "metrics.json").read_text()
    evaluate(compose_evaluate([f"run_dir={tmp / 'run'}", "evaluation.n_samples=0",
                               "evaluation.n_resamples=50", "evaluation.progress=false",
                               "evaluation.figures=false"]), output_dir=tmp / "run")
    return (before == (tmp / "run" / "metrics.json").read_text()
            and len(list((tmp / "run" / "evaluations").glob("*/metrics.json"))) == 1)


def _saved_toy_model(tmp):
    data, model, baseline = toy()
    model.save(tmp / "model.pt", baselines={"naive": baseline}, time_base="fixed_rate", dt=0.5)
    rows = [(0.5 * i, a, 0.3 + 0.45 * i, 2.0 + a) for a in (1, 2) for i in range(20)]
    return tmp / "model.pt", write_csv(tmp / "tracks.csv", rows)


def _case_predict_into_input(tmp):
    from topotorch.cli.predict import parse_args, run

    model, tracks = _saved_toy_model(tmp)
    return run(parse_args([f"model_path={model}", f"input={tracks}", f"output={tracks}"]))


def _recording_unchanged_same_path(tmp: Path) -> bool:
    _, tracks = _saved_toy_model(tmp / "again")
    return (tmp / "tracks.csv").read_bytes() == tracks.read_bytes() and _no_temporary_left(tmp)


def _case_predict_past_t(tmp):
    import contextlib
    import io

    from topotorch.cli.predict import parse_args, run

    model, tracks = _saved_toy_model(tmp)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        run(parse_args([f"model_path={model}", f"input={tracks}",
                        f"output={tmp / 'p.jsonl'}", "dt=0.01"]))
    return err.getvalue()


# --- issue 21: no input is ever written, every write is atomic, stale locks ---------------


def _predict_onto(tmp, make_output):
    """Predict the toy tracks onto the output ``make_output(tracks)`` makes; a copy of the
    recording is kept in ``recording.orig`` to compare with afterwards."""
    from topotorch.cli.predict import parse_args, run

    model, tracks = _saved_toy_model(tmp)
    (tmp / "recording.orig").write_bytes(tracks.read_bytes())
    output = make_output(tracks)
    return run(parse_args([f"model_path={model}", f"input={tracks}", f"output={output}"]))


def _hard_link(tracks):
    import os

    os.link(tracks, tracks.with_name("p.jsonl"))
    return tracks.with_name("p.jsonl")


def _symlink(tracks):
    tracks.with_name("p.jsonl").symlink_to(tracks)
    return tracks.with_name("p.jsonl")


def _no_temporary_left(tmp: Path) -> bool:
    return not list(tmp.rglob(".*.tmp"))


def _recording_unchanged(tmp: Path) -> bool:
    return ((tmp / "tracks.csv").read_bytes() == (tmp / "recording.orig").read_bytes()
            and _no_temporary_left(tmp))


def _hard_link_kept(tmp: Path) -> bool:
    import os

    out = tmp / "p.jsonl"
    return (_recording_unchanged(tmp) and out.read_bytes() == (tmp / "tracks.csv").read_bytes()
            and os.path.samefile(out, tmp / "tracks.csv"))


def _symlink_kept(tmp: Path) -> bool:
    out = tmp / "p.jsonl"
    return _recording_unchanged(tmp) and out.is_symlink() and out.resolve() == tmp / "tracks.csv"


PREVIOUS = b'{"track": "the previous predictions"}\n'


def _case_predict_fails_onto_output(tmp):
    from unittest import mock

    from topotorch.online import OnlinePredictor

    calls, update = [], OnlinePredictor.update

    def stopped_on_the_third(*args, **kwargs):  # SIGTERM part way (the guard's SystemExit)
        calls.append(1)
        if len(calls) == 3:
            raise SystemExit(143)
        return update(*args, **kwargs)

    def make_output(tracks):
        tracks.with_name("p.jsonl").write_bytes(PREVIOUS)
        return tracks.with_name("p.jsonl")

    with mock.patch.object(OnlinePredictor, "update", stopped_on_the_third):
        return _predict_onto(tmp, make_output)


def _previous_output_kept(tmp: Path) -> bool:
    return (tmp / "p.jsonl").read_bytes() == PREVIOUS and _recording_unchanged(tmp)


# the smallest training run (about a second): one component per class, nothing searched
FAST_TRAIN = ["name=fast", "dataset.n=60", "dataset.n_steps=10", "lowlevel=per_class",
              "lowlevel.allocation=fixed",
              "lowlevel.n_components=1", "lowlevel.covariance=full", "lowlevel.basis=none",
              "lowlevel.pooling=none", "evaluation.step_fraction=0.5", "evaluation.n_samples=0",
              "evaluation.n_resamples=50", "evaluation.figures=false",
              "evaluation.progress=false"]
PREVIOUS_MODEL = b"the previous run's model.pt\n"


def _disk_full_error():
    from topotorch.errors import DiskFullError

    return DiskFullError


def _case_disk_full_model(tmp):
    import resource

    from topotorch.pipeline import train

    (tmp / "run").mkdir()
    (tmp / "run" / "model.pt").write_bytes(PREVIOUS_MODEL)
    cfg = compose_train(FAST_TRAIN)
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    # ulimit -f 64: the run's small files fit, its model (~170 kB) does not
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, hard))
    try:
        return train(cfg, output_dir=tmp / "run")
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def _model_kept_and_failed(tmp: Path) -> bool:
    run = tmp / "run"
    status = json.loads((run / "status.json").read_text())
    return ((run / "model.pt").read_bytes() == PREVIOUS_MODEL and status["status"] == "failed"
            and "DiskFullError: could not write" in status["error"] and _no_temporary_left(run))


def _case_stale_lock(tmp):
    import os
    import signal

    from topotorch.pipeline.outputs import LOCK_FILE, run_folder_lock

    pid = os.fork()
    if pid == 0:  # a run killed while it holds the folder
        try:
            with run_folder_lock(tmp / "run"):
                os.kill(os.getpid(), signal.SIGKILL)
        finally:
            os._exit(1)
    os.waitpid(pid, 0)
    seen = []
    handler = logging.Handler()
    handler.emit = lambda record: seen.append(record.getMessage())
    logging.getLogger("topotorch").addHandler(handler)
    try:
        with run_folder_lock(tmp / "run"):
            holder = (tmp / "run" / LOCK_FILE).read_text().split()[0]
    finally:
        logging.getLogger("topotorch").removeHandler(handler)
    return pid, seen, holder == str(os.getpid())


def _stale_lock_taken_over(out) -> bool:
    pid, seen, held = out
    return held and any(f"stale lock left by pid {pid} (no longer running" in m for m in seen)


def _case_online_ray_direction(tmp):
    from topotorch.topology import SignatureTracker, signatures
    from topotorch.topology.scene import Obstacle, Scene

    scene = Scene(boundary=[[0, 0], [16, 0], [16, 10], [0, 10]],
                  obstacles=[Obstacle([[3, 4], [4, 4], [4, 5], [3, 5]]),
                             Obstacle([[6, 4.5], [7, 4.5], [7, 5.5], [6, 5.5]],
                                      ray_direction=[1, 0])])
    tracker = SignatureTracker(scene)
    for p in ([8.0, 1.0], [8.0, 9.0]):
        tracker.update(p)
    return tracker.word, signatures(np.array([[[8.0, 1.0], [8.0, 9.0]]]), scene)[0]


# issue 33, data readers, scenes and the online predictor: helpers of its cases
def _case_scene_alias_bomb(tmp):
    from topotorch.topology.scene import Scene

    # nine levels of aliases, nine at each: under 600 bytes, 9**9 pairs once expanded
    levels = ["&l0 [0.0, 0.0]"] + [f"&l{k} [" + ", ".join([f"*l{k - 1}"] * 9) + "]"
                                   for k in range(1, 10)]
    path = tmp / "scene.yaml"
    path.write_text("name: bomb\nboundary: [" + ", ".join(levels) + "]\n")
    return Scene.from_yaml(path)


def _case_scene_huge_boundary(tmp):
    import tracemalloc

    from topotorch.topology.scene import Scene

    t = np.linspace(0.0, 2 * np.pi, 20_000, endpoint=False)
    tracemalloc.start()
    try:
        scene = Scene(boundary=10 + 10 * np.c_[np.cos(t), np.sin(t)],
                      obstacles=[{"polygon": BOX}])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return len(scene.boundary), peak


def _case_online_far_point(tmp):
    from topotorch.online import OnlinePredictor

    return OnlinePredictor(toy()[1]).update([1e200, 1e200])


def _case_online_time_overflow(tmp):
    from topotorch.io import ModelBundle
    from topotorch.online import OnlinePredictor

    online = OnlinePredictor(ModelBundle(toy()[1], time_base="fixed_rate", dt=0.4))
    online.update([1.0, 5.0], t=-1e308)
    return online.update([2.0, 5.0], t=1e308)


def _case_online_nan_tolerance(tmp):
    from topotorch.online import OnlinePredictor

    return OnlinePredictor(toy()[1], region_tolerance=float("nan"))


def _case_model_missing(tmp):
    return load_model(tmp / "model.pt")


def _case_model_truncated(tmp):
    path = toy_model_file(tmp)
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 2])
    return load_model(path)


def _case_model_version(tmp):
    path = toy_model_file(tmp)
    blob = torch.load(path, weights_only=True)
    blob["format_version"] = 99
    torch.save(blob, path)
    return load_model(path)


def _case_model_other_format(tmp):
    path = tmp / "model.pt"
    torch.save({"state_dict": {"w": torch.zeros(3)}}, path)
    return load_model(path)


def _case_model_pickle(tmp):
    path = tmp / "model.pt"
    torch.save({"estimator": Case}, path)  # arbitrary code a weights-only load refuses
    return load_model(path)


def _case_model_dataset_code(tmp):
    from tests.test_security import numpy_load_node
    from topotorch.pipeline import evaluate

    _, model, baseline = toy()
    model.save(tmp / "model.pt", baselines={"naive": baseline},
               meta={"config": {"dataset": numpy_load_node(tmp / "marker"), "seed": 0}})
    return evaluate(compose_evaluate([f"model_path={tmp / 'model.pt'}",
                                      "evaluation.progress=false"]), output_dir=tmp / "eval")


def _case_model_popen(tmp):
    from tests.test_security import popen_model_file

    return load_model(popen_model_file(tmp, tmp / "marker"))


def _case_sweep_shipped_module(tmp):
    from tests.test_security import sweep_folder
    from topotorch.pipeline.aggregate import aggregate

    return aggregate(sweep_folder(tmp, tmp / "marker", "shipped_case"), figure=False)


# --- run records and sweep folders (issue 33) ---------------------------------------------
def _records_sweep(tmp, config=None, metrics=None, overrides=("seed=0",)):
    """A finished one-run sweep, ``tmp/sweep/0``."""
    from tests.pipeline.test_aggregate import run_metrics, write_run

    write_run(tmp / "sweep", "0", list(overrides),
              run_metrics(0.3) if metrics is None else metrics, config=config)
    return tmp / "sweep"


def _aggregate_records(tmp):
    from topotorch.pipeline.aggregate import aggregate

    return aggregate(tmp / "sweep", figure=False)


SECRET = "s3cr3t-of-the-user"


def _case_sweep_env_interpolation(tmp):
    import os
    from unittest import mock

    from tests.pipeline.test_aggregate import run_config

    config = run_config(0)
    config["baseline"]["naive"]["covariance"] = "${oc.env:SECRET_TOKEN}"
    _records_sweep(tmp, config)
    with mock.patch.dict(os.environ, {"SECRET_TOKEN": SECRET}):
        return _aggregate_records(tmp)


def _nothing_leaked(tmp) -> bool:
    return not [p for p in (tmp / "sweep").rglob("*") if p.is_file()
                and SECRET in p.read_text(errors="replace")]


def _case_sweep_nan(tmp):
    from tests.pipeline.test_aggregate import run_metrics

    metrics = run_metrics(0.3)
    metrics["methods"]["ours"]["ade"]["48%"] = float("nan")
    _records_sweep(tmp, metrics=metrics)
    _aggregate_records(tmp)
    return (tmp / "sweep" / "results.md").read_text()


def _bad_metrics(change):
    def run(tmp):
        from tests.pipeline.test_aggregate import run_metrics

        metrics = run_metrics(0.3)
        change(metrics)
        _records_sweep(tmp, metrics=metrics)
        return _aggregate_records(tmp)

    return run


def _bad_record(name, text):
    """A finished run whose ``name`` (relative to the run folder) holds ``text``."""
    def run(tmp):
        _records_sweep(tmp)
        (tmp / "sweep" / "0" / name).write_text(text)
        return _aggregate_records(tmp)

    return run


def _case_aggregate_missing(tmp):
    from topotorch.pipeline.aggregate import aggregate

    return aggregate(tmp / "no_such_sweep", figure=False)


def _case_sweep_with_evaluation(tmp):
    from tests.pipeline.test_aggregate import run_metrics
    from topotorch.pipeline.aggregate import load_runs
    from topotorch.pipeline.outputs import RunStatus

    _records_sweep(tmp)
    evaluation = tmp / "sweep" / "0" / "evaluations" / "2024-01-01_00-00-00"
    (evaluation / ".hydra").mkdir(parents=True)
    (evaluation / ".hydra" / "overrides.yaml").write_text("- run_dir=..\n")
    (evaluation / "metrics.json").write_text(json.dumps(run_metrics(0.5)))
    status = RunStatus(evaluation)
    status.start(kind="evaluate")
    status.finish()
    return [r.name for r in load_runs(tmp / "sweep")]


def _records_hydra_config(command, overrides):
    from hydra import compose, initialize_config_dir

    from topotorch.pipeline import register

    register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name=command):
        return compose(command, overrides=overrides, return_hydra_config=True)


def _before_hydra_writes(command, cfg):
    """What happens before Hydra writes its record into the run folder: the command's
    output folder check (its error raised, not its exit)."""
    import os
    from unittest import mock

    from topotorch.pipeline.callbacks import EvaluateOutputFolderCheck, TrainOutputFolderCheck

    check = {"train": TrainOutputFolderCheck, "evaluate": EvaluateOutputFolderCheck}[command]()
    with mock.patch.dict(os.environ, {"TOPOTORCH_DEBUG": "1"}):
        try:
            check.on_run_start(cfg)
        finally:
            check.on_run_end(cfg)
    return cfg


def _case_refused_run_writes_nothing(tmp):
    from topotorch.pipeline.outputs import run_folder_lock

    (tmp / "run" / ".hydra").mkdir(parents=True)
    (tmp / "run" / ".hydra" / "overrides.yaml").write_text("- seed=0\n")
    cfg = _records_hydra_config("train", [f"hydra.run.dir={tmp / 'run'}", "seed=1"])
    with run_folder_lock(tmp / "run"):  # the seed-0 run, still running
        return _before_hydra_writes("train", cfg)


def _first_run_record_kept(tmp) -> bool:
    return (tmp / "run" / ".hydra" / "overrides.yaml").read_text() == "- seed=0\n"


def _case_evaluation_record(tmp):
    from topotorch.pipeline.outputs import RunStatus

    status = RunStatus(tmp / "run")
    status.start(kind="train")
    status.finish()
    cfg = _records_hydra_config("evaluate", [f"hydra.run.dir={tmp / 'run'}",
                                             f"run_dir={tmp / 'run'}"])
    return Path(str(_before_hydra_writes("evaluate", cfg).hydra.run.dir))


def _case_evaluate_twice(tmp):
    from topotorch.pipeline import evaluate
    from topotorch.pipeline.outputs import RunStatus

    model = toy_model_file(tmp)
    (tmp / "eval").mkdir()
    (tmp / "eval" / "metrics.json").write_text('{"first": "evaluation"}\n')
    status = RunStatus(tmp / "eval")
    status.start(kind="evaluate")
    status.finish()
    return evaluate(compose_evaluate([f"model_path={model}", "evaluation.progress=false",
                                      "evaluation.figures=false", "evaluation.n_samples=0",
                                      "evaluation.n_resamples=10"]), output_dir=tmp / "eval")


def _first_evaluation_kept(tmp) -> bool:
    return (tmp / "eval" / "metrics.json").read_text() == '{"first": "evaluation"}\n'


def _case_failed_train_user_tmp(tmp):
    (tmp / "run").mkdir()
    (tmp / "run" / ".notes.tmp").write_text("the user's own notes\n")
    return _train_with("seed=-1")(tmp)


def _case_scene_in_run_folder(tmp):
    from topotorch.pipeline import train

    (tmp / "run").mkdir()
    scene = write_scene(tmp / "run", "config.yaml")
    csv = write_csv(tmp / "tracks.csv", good_rows(12))
    return train(compose_train(["name=bad", "dataset=csv", f"dataset.path={csv}",
                                f"dataset.scene={scene}", "dataset.n_steps=20",
                                "dataset.split.n_test=3", "lowlevel=per_class",
                                "evaluation.progress=false"]), output_dir=tmp / "run")


def _scene_kept(tmp) -> bool:
    return yaml.safe_load((tmp / "run" / "config.yaml").read_text())["name"] == "box"


def _command(module, argv, cwd=None):
    """A command's ``main()`` in this process with ``argv``: (exit code, stderr)."""
    import contextlib
    import importlib
    import io
    import os
    from unittest import mock

    err = io.StringIO()
    env = {k: v for k, v in os.environ.items() if k not in ("TOPOTORCH_DEBUG",
                                                            "HYDRA_FULL_ERROR")}
    main = importlib.import_module(f"topotorch.cli.{module}").main
    here = os.getcwd()
    try:
        os.chdir(cwd or here)
        with mock.patch.object(sys, "argv", [f"{module}.py", *argv]), \
                mock.patch.dict(os.environ, env, clear=True), contextlib.redirect_stderr(err):
            try:
                main()
                code = 0
            except SystemExit as done:
                code = done.code
    finally:
        os.chdir(here)
    return code, err.getvalue()


def _case_run_dir_with_equals(tmp):
    return _command("evaluate", [f"run_dir={tmp / 'S' / '1_seed=1'}",
                                 f"hydra.run.dir={tmp / 'eval'}"])


def _case_chdir_relative(tmp):
    write_scene(tmp)
    write_csv(tmp / "tracks.csv", good_rows(12))
    return _command("train", ["dataset=csv", "dataset.path=tracks.csv",
                              "dataset.scene=scene.yaml", "dataset.n_steps=20",
                              "hydra.job.chdir=true", f"hydra.run.dir={tmp / 'run'}"], cwd=tmp)


def _case_sweep_job_fails(tmp):
    return _command("train", ["-m", "seed=4294967296,4294967297", "dataset.n=120",
                              f"hydra.sweep.dir={tmp / 'sweep'}"])


def _one_line_error(code_err, *parts) -> bool:
    code, err = code_err
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    return code == 2 and len(lines) == 1 and all(p in lines[0] for p in parts)


def _every_job_named(code_err) -> bool:
    code, err = code_err
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    seed = r"seed must be an integer in \[0, 2\*\*32 - 1\], got 42949672(96|97)$"
    return code == 2 and len(lines) == 3 and all(
        re.match(rf"error: job {i} \(dataset\.n=120,seed=42949672{96 + i}\): {seed}", lines[i])
        for i in (0, 1)) and lines[2].startswith("error: 2 job(s) of the sweep failed")


def _case_model_renamed(tmp):
    path = tmp / "model.pt"
    path.write_bytes(write_scene(tmp).read_bytes())
    return load_model(path)


def _case_model_bad_payload(tmp):
    path = toy_model_file(tmp)
    blob = torch.load(path, weights_only=True)
    del blob["payload"]["__dict__"]["lowlevel"]
    torch.save(blob, path)
    return load_model(path)


def _compose(*overrides):
    def run(tmp):
        return compose_train(list(overrides))

    return run


# for a case that trains to the end to check a warning: fewer steps and horizons, no figures
QUICK_RUN = ("dataset.n_steps=20", "evaluation.step_fraction=0.25", "evaluation.figures=false")


def _train_with(*overrides):
    """A tiny toy training run with these overrides (a setting checked before any work)."""
    def run(tmp):
        from topotorch.pipeline import train

        base = ["name=bad", "lowlevel=per_class", "dataset.n=120", "evaluation.n_samples=0",
                "evaluation.n_resamples=50", "evaluation.progress=false"]
        return train(compose_train([*base, *overrides]), output_dir=tmp / "run")

    return run


def _cfg_error():
    from topotorch.errors import ConfigError

    return ConfigError


def _not_fitted():
    from sklearn.exceptions import NotFittedError

    return NotFittedError


def _case_unfitted(what):
    def run(tmp):
        from topotorch.highlevel.vomp import VOMP
        from topotorch.lowlevel.gmm import ClassGMM
        from topotorch.predictor import TopologyInformedPredictor

        model = TopologyInformedPredictor(VOMP(), ClassGMM())
        if what == "save":
            return model.save(tmp / "model.pt")
        return model.posterior(np.zeros((1, 20, 2)), 3)

    return run


def _case_naive_from_unfitted(tmp):
    from topotorch.lowlevel.gmm import NaiveGMM
    from topotorch.predictor import NaivePredictor

    data, _, _ = toy()
    return NaivePredictor.from_fitted(NaiveGMM(), data.train)


def _case_empty_batch(tmp):
    _, model, _ = toy()
    return model.posterior(np.zeros((0, 20, 2)), 3)


def _case_evaluate_other_t(tmp):
    from topotorch.pipeline import evaluate, train

    run = tmp / "run"
    train(compose_train(["name=t20", "lowlevel=gmm_paper", "dataset.n=120", "dataset.n_steps=20",
                         "evaluation.n_samples=0", "evaluation.n_resamples=50",
                         "evaluation.progress=false", "evaluation.figures=false"]),
          output_dir=run)
    return evaluate(compose_evaluate([f"model_path={run / 'model.pt'}", "dataset=toy",
                                      "dataset.seed=7", "evaluation.n_samples=0",
                                      "evaluation.n_resamples=50", "evaluation.progress=false",
                                      "evaluation.figures=false"]), output_dir=tmp / "eval")


def _config_error():
    from hydra.errors import ConfigCompositionException
    from omegaconf.errors import OmegaConfBaseException

    return (ConfigCompositionException, OmegaConfBaseException)


def _gpu_pending() -> str:
    import torch

    return "this machine has a GPU" if torch.cuda.is_available() else ""


# --- issue 21: settings checked before any work, silent wrong results, messages ---------


def _both_paths(path: Path, **kwargs):
    """The tracks of ``path`` read vectorised and line by line (they must agree)."""
    from topotorch.data.csv import read_csv_tracks

    return [read_csv_tracks(path, fast=fast, **kwargs) for fast in (True, False)]


def _case_csv_bom(tmp):
    path = tmp / "tracks.csv"
    lines = [",".join(str(v) for v in r) for r in good_rows()]
    path.write_bytes(b"\xef\xbb\xbf" + ("\n".join(lines) + "\n").encode())
    return _both_paths(path)


def _all_rows_read(reads, n_tracks: int = 10, n: int = 20) -> bool:
    return all(len(tracks) == n_tracks and all(len(t.times) == n for t in tracks)
               and tracks[0].times[0] == 0.0 for tracks in reads)


def _case_csv_id_line_separator(tmp):
    rows = good_rows() + [(0.5 * i, "a\u2028b", 1.0 + 0.5 * i, 5.0) for i in range(20)]
    return _both_paths(write_csv(tmp / "tracks.csv", rows))


def _ids_kept(reads) -> bool:
    return all(sum(t.id == "a\u2028b" for t in tracks) == 1 and len(tracks) == 11
               for tracks in reads)


def _case_gc_limit(limit):
    def run(tmp):
        from topotorch.data.gc import make_gc_dataset

        return make_gc_dataset(gc_root(tmp, gc_files()), write_scene(tmp), n_steps=20,
                               split={"n_train": None, "n_test": 2}, limit=limit)

    return run


def _case_model_folder(tmp):
    (tmp / "run").mkdir()
    toy_model_file(tmp / "run")  # a run folder, given where its model file belongs
    return load_model(tmp / "run")


def _case_model_non_finite(tmp):
    path = toy_model_file(tmp)
    blob = torch.load(path, weights_only=True)
    means = blob["payload"]["__dict__"]["lowlevel"]["data"]["__dict__"]["state"]["__dict__"]
    means["means_"]["__ndarray__"][0, 3] = float("nan")
    torch.save(blob, path)
    return load_model(path)


# --- issue 33: model files checked at load (the model file format) ---------------------


def _crafted_model(edit):
    """Load the toy model file after ``edit(payload)`` changed its stored payload."""
    def run(tmp):
        path = toy_model_file(tmp)
        blob = torch.load(path, weights_only=True)
        edit(blob["payload"]["__dict__"])
        limit = sys.getrecursionlimit()
        sys.setrecursionlimit(10_000)  # torch.save itself recurses into nested lists
        try:
            torch.save(blob, path)
        finally:
            sys.setrecursionlimit(limit)
        return load_model(path)

    return run


def _expert_part(payload, key):
    return payload["lowlevel"]["data"]["__dict__"][key]["__dict__"]


def _lowlevel_array(name, change, like="means_"):
    """The low level's stored array ``name`` replaced by ``change(array)`` (of the array
    ``like`` where the file holds no ``name``)."""
    def edit(payload):
        state = _expert_part(payload, "state")
        old = state.get(name) or state[like]
        state[name] = {"__ndarray__": torch.from_numpy(
            np.array(change(old["__ndarray__"].numpy()), order="C"))}

    return _crafted_model(edit)


def _lowlevel_param(name, value):
    return _crafted_model(lambda payload: _expert_part(payload, "params").update({name: value}))


def _bare_state(payload):
    payload["lowlevel"] = payload["lowlevel"]["data"]  # its to_dict, without its class


def _bare_attributes(payload):
    lowlevel = payload["lowlevel"]
    payload["lowlevel"] = {"__estimator__": lowlevel["__object__"],
                           "state": lowlevel["data"]["__dict__"]["state"]}


def _scene_as_expert(payload):
    payload["lowlevel"] = {"__object__": "topotorch.topology.scene:Scene",
                           "data": payload["scene"]}


def _nested_meta(payload):
    deep: list = []
    for _ in range(1500):
        deep = [deep]
    payload["meta"] = {"__dict__": {"notes": deep}}


def _case_model_deflated(tmp):
    """The toy model file with 16 MB of zeros in meta, re-packed deflated (0.5 MB)."""
    import zipfile

    path = toy_model_file(tmp)
    blob = torch.load(path, weights_only=True)
    blob["payload"]["__dict__"]["meta"] = {"__dict__": {"pad": {
        "__ndarray__": torch.zeros(2_000_000, dtype=torch.float64)}}}
    torch.save(blob, tmp / "plain.pt")
    with zipfile.ZipFile(tmp / "plain.pt") as src, \
            zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as out:
        for info in src.infolist():
            out.writestr(info.filename, src.read(info.filename))
    return load_model(path)


def _predicts_as_saved(bundle) -> bool:
    data, model, _ = toy()
    Y = data.test.trajectories[:5]
    a, b = model.posterior(Y, 8), bundle.model.posterior(Y, 8)
    return (np.array_equal(a.log_weights, b.log_weights) and np.array_equal(a.means, b.means)
            and np.isfinite(b.sample(4)).all())


def _before_any_fit(*overrides):
    """A tiny toy training run that must stop before anything is fitted (a fit fails it)."""
    def run(tmp):
        from unittest import mock

        from topotorch.predictor import TopologyInformedPredictor

        def no_fit(*args, **kwargs):
            raise AssertionError("a model was fitted before the settings were checked")

        with mock.patch.object(TopologyInformedPredictor, "fit", no_fit):
            return _train_with(*overrides)(tmp)

    return run


def _case_run_dir_file(tmp):
    import os
    from unittest import mock

    from hydra import compose, initialize_config_dir

    from topotorch.pipeline import register
    from topotorch.pipeline.callbacks import OutputFolderCheck

    (tmp / "results.txt").write_text("not a folder\n")
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="bad"):
        cfg = compose("train", overrides=[f"hydra.run.dir={tmp / 'results.txt'}"],
                      return_hydra_config=True)
    with mock.patch.dict(os.environ, {"TOPOTORCH_DEBUG": "1"}):  # the error, not its exit
        return OutputFolderCheck().on_run_start(cfg)


def _case_step_fraction_tiny(tmp):
    """The up-front check of a run, then the grid it scores at (T=50)."""
    from topotorch.evaluation.driver import horizon_grid
    from topotorch.pipeline.checks import check_evaluation

    cfg = compose_train(["evaluation.step_fraction=1e-12"])
    check_evaluation(cfg, 50)
    return horizon_grid(50, cfg.evaluation.step_fraction)


def _no_model_file(tmp: Path) -> bool:
    return not (tmp / "run" / "model.pt").exists()


D, S, M = _data_error, _scene_error, _model_error
# the Grand Central reader still raises ValueError/FileNotFoundError (being edited elsewhere)

# --- issue 33, the command-line tools: outputs, Ctrl-C, formats and ranges ----------------


def _command_main(main, *argv) -> tuple[int | None, str]:
    """(exit code, stderr) of a command's ``main(argv)``. A KeyboardInterrupt that gets
    out is (None, its type): the case fails without stopping the test session."""
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            main([str(a) for a in argv])
            code = 0
        except SystemExit as exit_:
            code = exit_.code
        except KeyboardInterrupt:
            return None, "KeyboardInterrupt escaped"
    return code, err.getvalue()


def _one_line(code: int, pattern: str):
    """The check of :func:`_command`'s result: exit ``code`` and ``pattern`` on the last
    line of stderr, which has that one line (argparse's usage before it aside)."""
    def check(result) -> bool:
        got, err = result
        lines = [line for line in err.splitlines() if not line.startswith((" ", "usage:"))]
        return (got == code and len(lines) == 1 and "Traceback" not in err
                and re.search(pattern, lines[0]) is not None)

    return check


def _predict_command(tmp, *extra):
    from topotorch.cli.predict import main

    model, tracks = _saved_toy_model(tmp)
    return _command_main(main, f"model_path={model}", f"input={tracks}", *extra)


def _case_predict_plot_is_output(tmp):
    from topotorch.cli.predict import parse_args, run

    model, tracks = _saved_toy_model(tmp)
    return run(parse_args([f"model_path={model}", f"input={tracks}",
                           f"output={tmp / 'same.png'}", f"plot={tmp / 'same.png'}"]))


def _discover(tmp, *extra):
    from topotorch.cli.discover import main

    return _command_main(main, "toy", "--n-toy", "60", "--out", tmp / "scene.yaml", *extra)


def _reading(open_for_reading):
    """A thread reading all of what ``open_for_reading()`` opens (it blocks until a
    writer comes): (thread, the bytes read so far)."""
    import threading

    got = bytearray()

    def read():
        with open_for_reading() as fh:
            got.extend(fh.read())

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread, got


def _case_predict_into_fifo(tmp):
    import os

    os.mkfifo(tmp / "p.jsonl")
    thread, got = _reading(lambda: open(tmp / "p.jsonl", "rb"))
    result = _predict_command(tmp, f"output={tmp / 'p.jsonl'}")
    thread.join(timeout=30)  # a FIFO replaced by a file never sees its writer
    return result, bytes(got), (tmp / "p.jsonl").is_fifo()


def _case_predict_into_descriptor(tmp):
    import os

    if not Path("/proc/self/fd").is_dir():
        pytest.skip("no /proc/self/fd on this system")
    read_end, write_end = os.pipe()
    link = tmp / "p.jsonl"
    link.symlink_to(f"/proc/self/fd/{write_end}")
    thread, got = _reading(lambda: open(read_end, "rb"))
    try:
        result = _predict_command(tmp, f"output={link}")
    finally:
        os.close(write_end)  # the reader's end of file
    thread.join(timeout=30)
    return result, bytes(got), link.is_symlink()


def _streamed(result) -> bool:
    """Every prediction reached the reader, and the special file is still there."""
    (code, _), got, kept = result
    lines = got.decode().splitlines()
    return code == 0 and kept and len(lines) == 40 and json.loads(lines[0])["track"] == "1"


def _nothing_at(*names: str):
    return lambda tmp: not any((tmp / n).exists() for n in names) and _no_temporary_left(tmp)


def _case_predict_interrupted(tmp):
    from unittest import mock

    from topotorch.online import OnlinePredictor

    calls, update = [], OnlinePredictor.update

    def ctrl_c_on_the_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return update(*args, **kwargs)

    (tmp / "p.jsonl").write_bytes(PREVIOUS)
    with mock.patch.object(OnlinePredictor, "update", ctrl_c_on_the_third):
        return _predict_command(tmp, f"output={tmp / 'p.jsonl'}")


def _case_train_interrupted(tmp):
    from unittest import mock

    from tests.pipeline.test_run import main_in_process
    from topotorch.predictor import TopologyInformedPredictor

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    with mock.patch.object(TopologyInformedPredictor, "fit", ctrl_c):
        return _command_main(lambda argv: main_in_process("train", *argv),
                        f"hydra.run.dir={tmp / 'run'}", *FAST_TRAIN)


def _marked_failed(tmp) -> bool:
    status = json.loads((tmp / "run" / "status.json").read_text())
    return status["status"] == "failed" and status["error"].startswith("KeyboardInterrupt")


def _case_toy_unknown_format(tmp):
    from topotorch.cli.toy import main

    return _command_main(main, "--n", "20", "--out", tmp / "toy.txt")


CASES: list[Case] = [
    # trajectory files: CSV reader
    Case("csv_missing_file", "CSV path that does not exist",
         "DataError naming the path", _case_csv_missing, D, r"nowhere\.csv: cannot read"),
    Case("csv_nan", "CSV row with x = nan",
         "DataError naming file:line", _case_csv(["5.0,99,nan,3.0"]), D,
         r"tracks\.csv:202: time, x and y must be finite"),
    Case("csv_inf", "CSV row with y = inf",
         "DataError naming file:line", _case_csv(["5.0,99,1.0,inf"]), D,
         r"tracks\.csv:202: time, x and y must be finite"),
    Case("csv_non_numeric", "CSV row with x = 'abc'",
         "DataError naming file:line and the token", _case_csv(["5.0,99,abc,3.0"]), D,
         r"tracks\.csv:202: expected a number, got 'abc'"),
    Case("csv_wrong_columns", "CSV row with 3 fields",
         "DataError naming file:line and the field count", _case_csv(["5.0,99,3.0"]), D,
         r"tracks\.csv:202: 3 fields, expected at least 4"),
    Case("csv_empty", "empty CSV file (blank lines only)",
         "DataError: empty file", _case_csv_empty, D, r"tracks\.csv: empty file"),
    Case("csv_single_point", "an agent with one row",
         "dropped by the min_points filter, logged",
         lambda tmp: csv_dataset(tmp, good_rows() + [(0.0, 99, 5.0, 5.0)]),
         match=r"min_points: removed 1 of 11"),
    Case("csv_identical_points", "an agent whose 20 rows are one position",
         "dropped by the min_displacement filter, logged",
         lambda tmp: csv_dataset(tmp, good_rows() + [(0.5 * i, 99, 0.5, 5.0) for i in range(20)]),
         match=r"min_displacement: removed 1 of 11"),
    Case("csv_goal_to_goal", "tracks that start and end inside the room, not at its walls",
         "kept: dataset=csv assumes nothing about where tracks start and end",
         lambda tmp: csv_dataset(tmp, [(t, a, x, 6.0 + 0.1 * a) for (t, a, x, _) in good_rows()
                                       if 4.0 < x < 16.0]),
         match=r"filters=scene .*boundary_eps=None"),
    Case("csv_filters_remove_all", "min_path_length longer than any track",
         "DataError naming the filter that removed the most and the override relaxing it",
         lambda tmp: csv_dataset(tmp, good_rows(), min_path_length=100.0), D,
         r"min_path_length removed the most .* relax it with dataset.min_path_length=null"),
    Case("csv_filters_remove_most", "filters=paper on tracks that end inside the room",
         "kept, with a warning naming the filter and the override",
         lambda tmp: csv_dataset(tmp, good_rows() + [(0.5 * i, 40 + a, 2.0 + 0.3 * i, 9.0)
                                                     for a in range(12) for i in range(20)],
                                 filters="paper"),
         match=r"boundary_to_boundary removed 12 of 22 tracks .* relax it with "
               r"dataset\.boundary_eps=null"),
    Case("csv_agent_ids_text", "agent ids 1, 01 and 1.0", "three tracks: ids are kept as text",
         _case_agent_ids_text, check=lambda tracks: sorted(t.id for t in tracks)
         == ["01", "1", "1.0"]),
    Case("concave_obstacle", "a U-shaped obstacle without reference_point",
         "a reference point well inside it (not an error about a point never given)",
         _case_concave_obstacle, check=lambda inside: bool(inside)),
    Case("csv_huge_coordinates", "an agent at x = 1e12 m",
         "cropped away (outside the region), logged",
         lambda tmp: csv_dataset(tmp, good_rows() + [(0.5 * i, 99, 1e12 + i, 5.0)
                                                     for i in range(20)]),
         match=r"crop: removed 1 of 11"),
    Case("csv_time_out_of_order", "an agent's rows not in time order",
         "rows sorted by time per agent, logged", _case_csv_out_of_order,
         match=r"sorted the rows of 1 agent\(s\) by time"),
    Case("csv_time_repeated", "an agent with two rows at one time",
         "DataError naming both lines", _case_csv(["9.5,1,19.5,3.3"]), D,
         r"tracks\.csv:202: agent '1' has two rows at time 9\.5 \(the other on line 21\)"),
    Case("csv_duplicate_ids", "one file given twice (the same track ids)",
         "DataError naming the id and both sources", _case_csv_duplicate_ids, D,
         r"track id 'tracks/1' occurs more than once \(from .*day1.*, .*day1"),
    Case("csv_bom_no_header", "CSV starting with a UTF-8 byte-order mark, no header",
         "every row read (the mark is not a header), vectorised and line by line",
         _case_csv_bom, check=_all_rows_read),
    Case("csv_time_overflow", "an agent at time -1e308 s, then 1e308 s",
         "DataError naming file:line and the agent (not NaN points after resampling)",
         _case_csv(["0.0,99,1.0,5.0", "-1e308,99,2.0,5.0", "1e308,99,3.0,5.0"]), D,
         r"tracks\.csv:204: agent '99' runs from time -1e\+308 \(line 203\) to 1e\+308, "
         r"a time span too large to compute"),
    Case("csv_id_line_separator", "an agent id containing U+2028 (line separator)",
         "kept as text: lines end only at LF, CRLF or CR (not a wrong field count)",
         _case_csv_id_line_separator, check=_ids_kept),
    Case("csv_single_track", "a CSV recording of one track",
         "DataError: too few tracks to split (how many, how many needed)",
         lambda tmp: csv_dataset(tmp, walk(1), n_test=None), D,
         r"random split: 1 trajectory passed the filters, too few to split: train and test "
         r"need at least 2"),
    Case("csv_scale_zero", "override dataset.scale=0", "ConfigError naming the key",
         lambda tmp: csv_dataset(tmp, good_rows(), scale=0), _cfg_error,
         r"dataset\.scale \(metres per unit of x and y\) must be a finite number > 0, got 0"),
    Case("csv_scale_negative", "override dataset.scale=-1", "ConfigError naming the key",
         lambda tmp: csv_dataset(tmp, good_rows(), scale=-1), _cfg_error,
         r"dataset\.scale .* must be a finite number > 0, got -1"),
    # trajectory files: Grand Central annotations
    Case("gc_missing_root", "GC root without an Annotation folder",
         "DataError naming the folder", _case_gc_missing, D, r"no_such_root.*Annotation"),
    Case("gc_nan", "GC annotation with a nan token",
         "DataError naming file:line", lambda tmp: read_gc(tmp, "1 2 0\n3 nan 10\n"), D,
         r"000077\.txt:2: non-finite value 'nan'"),
    Case("gc_inf", "GC annotation with an inf token",
         "DataError naming file:line", lambda tmp: read_gc(tmp, "1 2 0\ninf 4 10\n"), D,
         r"000077\.txt:2: non-finite value 'inf'"),
    Case("gc_non_numeric", "GC annotation with the token 'x4'",
         "DataError naming file:line and the token",
         lambda tmp: read_gc(tmp, "1 2 0\nx4 4 10\n"), D,
         r"000077\.txt:2: expected a number, got 'x4'"),
    Case("gc_wrong_columns", "GC annotation of 5 numbers (not triplets)",
         "DataError naming file:line", lambda tmp: read_gc(tmp, "1 2 0\n3 4\n"), D,
         r"000077\.txt:2: 5 numbers is not a multiple of 3"),
    Case("gc_empty", "empty GC annotation file",
         "DataError naming the file", lambda tmp: read_gc(tmp, ""), D,
         r"000077\.txt:1: empty annotation file"),
    Case("gc_single_point", "GC track of one triplet",
         "dropped by the min_points filter, logged",
         lambda tmp: gc_dataset(tmp, **{"000099": "10 100 0\n"}),
         match=r"min_points: removed 1 of 11"),
    Case("gc_identical_points", "GC track of 20 identical positions",
         "dropped by the min_displacement filter, logged",
         lambda tmp: gc_dataset(tmp, **{"000099": "".join(f"10 100 {10 * i}\n"
                                                          for i in range(20))}),
         match=r"min_displacement: removed 1 of 11"),
    Case("gc_huge_coordinates", "GC track at 1e12 pixels",
         "cropped away (outside the region), logged",
         lambda tmp: gc_dataset(tmp, **{"000099": "".join(f"1e12 {100 + i} {10 * i}\n"
                                                          for i in range(20))}),
         match=r"crop: removed 1 of 11"),
    Case("gc_frames_out_of_order", "GC frames 0, 20, 10",
         "DataError naming file:line and both frames",
         lambda tmp: read_gc(tmp, "1 2 0\n3 4 20\n5 6 10\n"), D,
         r"000077\.txt:3: frame 10 does not increase \(previous frame 20\)"),
    Case("gc_frames_repeated", "GC frames 0, 10, 10",
         "DataError naming file:line", lambda tmp: read_gc(tmp, "1 2 0\n3 4 10\n5 6 10\n"), D,
         r"000077\.txt:3: frame 10 does not increase"),
    Case("gc_frame_overflow", "GC frames -1e308, then 1e308",
         "DataError naming file:line", lambda tmp: read_gc(tmp, "1 2 -1e308\n3 4 1e308\n"), D,
         r"000077\.txt:2: frames run from -1e\+308 to 1e\+308, a span too large"),
    Case("gc_limit_negative", "dataset=gc dataset.limit=-5",
         "ConfigError naming the key (not all files but the last 5)", _case_gc_limit(-5),
         _cfg_error, r"dataset\.limit .* must be null \(all\) or an integer >= 1, got -5"),
    Case("gc_limit_zero", "dataset=gc dataset.limit=0",
         "ConfigError naming the key (not \"no .txt annotation files\")", _case_gc_limit(0),
         _cfg_error, r"dataset\.limit .* must be null \(all\) or an integer >= 1, got 0"),
    # scene files
    Case("scene_missing_file", "scene path that does not exist",
         "SceneError naming the path", _case_scene_missing, S, r"nope\.yaml.*scene"),
    Case("scene_missing_boundary", "scene YAML without 'boundary'",
         "SceneError naming the key and file", _load_scene(boundary=None), S,
         r"missing key 'boundary' in .*scene\.yaml"),
    Case("scene_missing_polygon", "obstacle without 'polygon'",
         "SceneError naming the obstacle and file", _load_scene(obstacles=[{"name": "x"}]), S,
         r"obstacle 1 in .*scene\.yaml: expected a mapping with key 'polygon'"),
    Case("scene_self_intersecting", "bow-tie obstacle polygon",
         "SceneError naming the obstacle and file",
         _load_scene(obstacles=[{"polygon": [[8, 8], [12, 12], [12, 8], [8, 12]]}]), S,
         r"obstacle '1': polygon is self-intersecting in .*scene\.yaml"),
    Case("scene_obstacle_outside", "obstacle beyond the region",
         "SceneError naming the obstacle and file",
         _load_scene(obstacles=[{"polygon": [[18, 8], [25, 8], [25, 12], [18, 12]]}]), S,
         r"obstacle 1 \(1\) is not inside the region \(.*scene\.yaml\)"),
    Case("scene_overlapping_obstacles", "two obstacles that overlap",
         "SceneError naming both obstacles and the file",
         _load_scene(obstacles=[{"polygon": BOX},
                                {"polygon": [[11, 11], [14, 11], [14, 14], [11, 14]]}]), S,
         r"obstacles 1 and 2 overlap \(.*scene\.yaml\)"),
    Case("scene_touching_obstacles", "two obstacles sharing an edge",
         "accepted: touching (no common area) is no overlap, logged",
         _load_scene(obstacles=[{"polygon": BOX},
                                {"polygon": [[12, 8], [14, 8], [14, 12], [12, 12]]}]),
         match=r"obstacles 1 and 2 touch .*scene\.yaml.*: no path passes between them",
         check=lambda scene: scene.n_obstacles == 2),
    Case("scene_duplicate_names", "two obstacles named 'pillar'",
         "SceneError naming the name and the file",
         _load_scene(obstacles=[{"name": "pillar", "polygon": BOX},
                                {"name": "pillar",
                                 "polygon": [[2, 2], [4, 2], [4, 4], [2, 4]]}]), S,
         r"obstacles 1 and 2 are both named 'pillar' \(.*scene\.yaml\): obstacle names must "
         r"be unique"),
    Case("scene_reference_outside", "reference point outside its obstacle",
         "SceneError naming the obstacle and file",
         _load_scene(obstacles=[{"polygon": BOX, "reference_point": [2, 2]}]), S,
         r"obstacle '1': reference point \[2\.0, 2\.0\] is not inside its polygon in "
         r".*scene\.yaml"),
    Case("scene_no_obstacles", "scene with obstacles: []",
         "works: every word is (), one class; train and evaluate run end to end",
         _case_no_obstacles, check=_no_obstacle_metrics_ok),
    # data versus model
    Case("unseen_test_signature", "test word (1, 2) never seen in training",
         "P(h | p) falls back to the longest known prefix; counted and logged",
         _case_unseen_signature,
         match=r"evaluated trajectories have a word never seen in training",
         check=finite_result),
    Case("letter_outside_alphabet", "partial signature (1, 7) in a 2-obstacle scene",
         "DataError naming the partial and the alphabet", _case_letter_outside, D,
         r"partial 1 = \(1, 7\) has letter\(s\) \[7\] outside the alphabet"),
    Case("class_below_min_size", "a class of 2 trajectories (min_class_size=5)",
         "class skipped with a logged warning; its mass goes to the others",
         _case_small_class(5), match=r"skipping 1 classes with fewer than 5",
         check=_mixture_ok),
    Case("class_of_one_track", "a class of 1 trajectory (min_class_size=1)",
         "modelled: mean = the track, covariance = the pooled within-component one, logged",
         _case_one_track_class, match=r"1 classes of one track: mean = the track",
         check=_one_track_class_ok),
    Case("class_below_components", "a class of 2 trajectories, n_components=3",
         "that class gets 2 components, logged", _case_small_class(1),
         match=r"class \(1, 2\) has 2 trajectories, fewer than n_components=3",
         check=_mixture_ok),
    Case("one_class", "all training trajectories in class (1,)",
         "works: one candidate with P = 1, finite metrics", _case_one_class,
         check=_one_class_ok),
    Case("t_longer_than_tracks", "n_steps=50 for tracks of 8 points",
         "tracks upsampled by linear interpolation, logged", _case_upsample,
         match=r"10 of 10 tracks have fewer than n_steps=50 points"),
    Case("query_longer_than_t", "queries of 25 points for a model of T=20",
         "DataError naming both lengths", _case_query_too_long, D,
         r"queries have 25 points, more than the model's T=20"),
    Case("t_obs_beyond_t", "t_obs=21 for a model of T=20",
         "DataError naming the range", _case_t_obs_beyond, D, r"t_obs must be in \[0, 20\]"),
    Case("other_scene", "model used with a scene other than its own",
         "SceneError naming both scenes and what differs", _case_other_scene, S,
         r"trained on scene toy but is used with scene box, which differs: 2 obstacles vs 1"),
    Case("scene_moved", "model used with its scene's obstacle 1 moved by 3 m",
         "SceneError saying what moved and by how much", _case_scene_moved, S,
         r"which differs: obstacle 1 moved by 3 m"),
    # run folders
    Case("run_folder_held", "a second run into a run folder in use",
         "ConfigError naming the folder and the holder", _case_run_folder_held, _cfg_error,
         r"run folder .*run is in use by another run \(pid \d+\)"),
    Case("rerun_other_config", "a rerun with another config into a completed run folder",
         "ConfigError naming the differing keys (the old results kept)",
         _case_rerun_other_config, _cfg_error,
         r"holds a completed run of another config \(lowlevel.n_components: 3 -> 2\)"),
    Case("disk_full_model_write", "the disk fills while train writes model.pt (ulimit -f)",
         "DiskFullError, one line naming the file and the free space; the previous model.pt "
         "kept, status.json failed", _case_disk_full_model,
         _disk_full_error,
         r"^could not write .*run/model\.pt: the file size limit \(ulimit -f\) was reached "
         r"\([\d.]+ [KMGT]?B free in .*run\); the previous model\.pt, if any, is kept "
         r"unchanged: raise the limit and run again$", after=_model_kept_and_failed),
    Case("stale_lock", "a run folder whose last run was killed (.lock names a dead pid)",
         "taken over, with a warning naming the folder and the dead pid", _case_stale_lock,
         match=r"run folder .*run: taking over the stale lock left by pid \d+ \(no longer "
         r"running", check=_stale_lock_taken_over),
    Case("evaluate_into_training_folder", "evaluate.py hydra.run.dir=<a training run>",
         "written to <run>/evaluations/<time>/, the training metrics kept, logged",
         _case_evaluate_into_training_folder, match=r"holds a training run; writing this "
         r"evaluation to", check=lambda kept: kept is True),
    Case("predict_into_input", "python -m topotorch.cli.predict ... input=t.csv output=t.csv",
         "ConfigError: the predictions would replace the recording", _case_predict_into_input,
         _cfg_error, r"output=.*tracks\.csv is the input recording \(input=.*tracks\.csv; the "
         r"same path\)", after=_recording_unchanged_same_path),
    Case("predict_past_t", "predict with dt=0.01 on tracks longer than T steps of dt",
         "every step up to T predicted; the rows after it counted and named",
         _case_predict_past_t,
         check=lambda err: "later rows were not predicted" in err and "T=20" in err),
    Case("predict_onto_hard_link", "predict output=p.jsonl, a hard link of input=t.csv",
         "ConfigError naming both and the link; both files unchanged, byte for byte",
         lambda tmp: _predict_onto(tmp, _hard_link), _cfg_error,
         r"output=.*p\.jsonl is the input recording \(input=.*tracks\.csv; a hard link to "
         r"it\): give the predictions another file", after=_hard_link_kept),
    Case("predict_onto_symlink", "predict output=p.jsonl, a symbolic link to input=t.csv",
         "ConfigError naming both and the link; the recording unchanged, the link kept",
         lambda tmp: _predict_onto(tmp, _symlink), _cfg_error,
         r"output=.*p\.jsonl is the input recording \(input=.*tracks\.csv; a symbolic link "
         r"to it\)", after=_symlink_kept),
    Case("predict_fails_onto_output", "predict stopped (SIGTERM) part way, onto an existing "
         "output", "the old output unchanged, byte for byte; no temporary file left",
         _case_predict_fails_onto_output, lambda: SystemExit, r"143",
         after=_previous_output_kept),
    Case("online_ray_direction", "online signature past an obstacle whose ray points right",
         "the offline word, (-2,): one crossing kernel serves both",
         _case_online_ray_direction, check=lambda words: words == ((-2,), (-2,))),
    # model files
    Case("model_missing", "model path that does not exist",
         "ModelFileError naming the path", _case_model_missing, M,
         r"model file .*model\.pt does not exist"),
    Case("model_truncated", "model.pt cut to half its size",
         "ModelFileError naming the file", _case_model_truncated, M,
         r"model\.pt is not a readable topotorch model file"),
    Case("model_other_version", "model.pt of format version 99",
         "ModelFileError naming its version and the versions read", _case_model_version, M,
         r"model\.pt has model format version 99 \(written by topotorch .*\), newer than "
         r"this topotorch: topotorch .* reads format versions 1, 2"),
    Case("model_other_format", "a torch file of a state dict",
         "ModelFileError: no topotorch header", _case_model_other_format, M,
         r"model\.pt is not a topotorch model file"),
    Case("model_pickled_code", "a torch file holding a pickled class",
         "ModelFileError: the file holds code and is not loaded (never unpickled)",
         _case_model_pickle, M, r"model\.pt holds pickled code \(.*\), not plain data: it "
         r"is not loaded"),
    Case("model_dataset_code", "evaluate.py model_path=<a file whose meta.config.dataset."
         "_target_ is numpy.load of a pickle>",
         "ModelFileError naming the key: only topotorch's dataset factories are rebuilt, "
         "with checked arguments; nothing is instantiated", _case_model_dataset_code, M,
         r"model\.pt: meta\.config\.dataset\._target_ 'numpy\.load' is not one of "
         r"topotorch's dataset factories"),
    Case("model_popen_class", "a model file naming class topotorch.provenance:subprocess.Popen",
         "ModelFileError: only classes defined in topotorch or scikit-learn estimators",
         _case_model_popen, M, r"refusing to restore 'topotorch\.provenance:subprocess\.Popen'"
         r": not a class defined in topotorch\.provenance"),
    Case("model_renamed_yaml", "a scene YAML renamed to model.pt",
         "ModelFileError naming the file", _case_model_renamed, M,
         r"model\.pt is not a readable topotorch model file"),
    Case("model_bad_payload", "a model file missing its low-level part",
         "ModelFileError naming the missing part", _case_model_bad_payload, M,
         r"model\.pt: missing 'lowlevel'"),
    Case("model_path_folder", "model path that is a folder",
         "ModelFileError: a folder, and what to give instead", _case_model_folder, M,
         r"model path .*run is a folder, not a model file: give the model file "
         r".*run.model\.pt \(evaluate\.py takes a run folder as run_dir=.*run\)"),
    Case("model_non_finite", "a model file whose low-level means hold a NaN",
         "ModelFileError at load: corrupt, naming the file and the parameter",
         _case_model_non_finite, M,
         r"model\.pt: the model is corrupt: parameter lowlevel\.means_ holds non-finite "
         r"values"),
    # sweep folders
    Case("sweep_shipped_module", "aggregate a sweep whose .hydra/config.yaml names a _target_ "
         "in a module the folder ships", "DataError naming the file and key; nothing imported",
         _case_sweep_shipped_module, D, r"config\.yaml: baseline\.naive\._target_: "
         r"'shipped_case\.Expert' is not one of topotorch's components"),
    # configuration
    Case("config_wrong_key", "override highlevel.epsilonn=0.1",
         "Hydra composition error naming the key", _compose("highlevel.epsilonn=0.1"),
         _config_error, r"epsilonn"),
    Case("config_wrong_type", "override lowlevel.n_components=three",
         "Hydra composition error naming the key and value",
         _compose("lowlevel=per_class", "lowlevel.n_components=three"), _config_error,
         r"n_components.*three"),
    Case("config_unknown_option", "override highlevel=lstm",
         "Hydra composition error listing the options", _compose("highlevel=lstm"),
         _config_error, r"(?s)highlevel/lstm.*autoregressive.*ngram.*vomp"),
    Case("config_dataset_key", "override dataset.n_stepz=20",
         "Hydra composition error naming the key", _compose("dataset.n_stepz=20"),
         _config_error, r"n_stepz"),
    Case("config_reg_covar", "override lowlevel.reg_covar=-1",
         "ConfigError naming the key", _train_with("lowlevel.reg_covar=-1"), _cfg_error,
         r"ClassGMM: reg_covar must be a finite number >= 0, got -1"),
    Case("config_n_init", "override lowlevel.n_init=0",
         "ConfigError naming the key", _train_with("lowlevel.n_init=0"), _cfg_error,
         r"ClassGMM: n_init must be an integer >= 1, got 0"),
    Case("config_total_components", "lowlevel.allocation=proportional lowlevel.total_components=1",
         "ConfigError naming the key and the class count",
         _train_with("lowlevel.allocation=proportional", "lowlevel.total_components=1"),
         _cfg_error, r"total_components=1 is below the number of classes \(3\)"),
    Case("config_seed", "override seed=-1", "ConfigError naming the range",
         _train_with("seed=-1"), _cfg_error, r"seed must be an integer in \[0, 2\*\*32 - 1\]"),
    Case("config_k", "override evaluation.k=0", "ConfigError (not minADE_1 in disguise)",
         _train_with("evaluation.k=0"), _cfg_error, r"evaluation.k .* must be >= 1, got 0"),
    Case("config_snapshots", "override evaluation.snapshot_fractions=[]",
         "ConfigError naming the key", _train_with("evaluation.snapshot_fractions=[]"),
         _cfg_error, r"evaluation.snapshot_fractions must be a non-empty list"),
    Case("config_candidates", "override highlevel.candidates=bogus",
         "Hydra composition error naming the key and its options",
         _compose("highlevel.candidates=bogus"), _config_error,
         r"highlevel\.candidates=bogus"),
    Case("config_gpu_missing", "trainer=gpu lowlevel=mdn on a machine without a GPU",
         "ConfigError saying so and naming trainer=cpu",
         _train_with("trainer=gpu", "lowlevel=mdn", "lowlevel.max_epochs=1"), _cfg_error,
         r"accelerator='gpu'.* on this machine; use trainer=cpu", pending=_gpu_pending()),
    Case("mdn_no_epochs", "override lowlevel=mdn lowlevel.max_epochs=0",
         "ConfigError naming max_epochs, before any fit (an untrained network predicts nothing)",
         _train_with("lowlevel=mdn", "lowlevel.max_epochs=0", *QUICK_RUN), _cfg_error,
         r"ConditionalMDN: max_epochs must be an integer >= 1, got 0"),
    Case("predictor_unfitted_posterior", "TopologyInformedPredictor.posterior() before fit",
         "NotFittedError", _case_unfitted("posterior"), _not_fitted, r"not fitted: call fit"),
    Case("predictor_unfitted_save", "TopologyInformedPredictor.save() before fit",
         "NotFittedError", _case_unfitted("save"), _not_fitted, r"not fitted: call fit"),
    Case("naive_from_unfitted", "NaivePredictor.from_fitted(<an unfitted expert>, data)",
         "NotFittedError", _case_naive_from_unfitted, _not_fitted,
         r"NaiveGMM is not fitted: call fit first"),
    Case("empty_query_batch", "posterior() of zero queries", "DataError: empty batch",
         _case_empty_batch, D, r"queries: an empty batch"),
    Case("evaluate_other_t", "evaluate.py model_path=<a T=20 model> dataset=toy dataset.seed=7",
         "evaluated at the model's T=20 (the toy default is 50), logged",
         _case_evaluate_other_t, match=r"dataset.n_steps=50 differs from the model's T=20"),
    Case("config_total_components_fixed",
         "lowlevel.total_components=1 with lowlevel.allocation=fixed",
         "a warning that it is not used with allocation=fixed",
         _train_with("lowlevel.allocation=fixed", "lowlevel.total_components=1",
                     "lowlevel.covariance=full", "lowlevel.basis=none", *QUICK_RUN),
         match=r"total_components=1 is not used with allocation='fixed'"),
    Case("config_test_fraction_toy", "override dataset.split.test_fraction=0 (the toy data)",
         "ConfigError naming the key", _train_with("dataset.split.test_fraction=0"),
         _cfg_error, r"dataset.split.test_fraction must be in \(0, 1\), got 0"),
    Case("config_test_fraction", "override dataset.split.test_fraction=-0.5 (a CSV recording)",
         "ConfigError naming the key (not a 50/50 split)",
         lambda tmp: csv_dataset(tmp, good_rows(), n_test=None, test_fraction=-0.5), _cfg_error,
         r"dataset.split.test_fraction must be in \(0, 1\), got -0.5"),
    Case("config_step_fraction_zero", "override evaluation.step_fraction=0",
         "ConfigError naming the key, before any fit",
         _before_any_fit("evaluation.step_fraction=0"), _cfg_error,
         r"evaluation\.step_fraction .* must be in \(0, 1\], got 0"),
    Case("config_step_fraction_two", "override evaluation.step_fraction=2",
         "ConfigError naming the key, before any fit",
         _before_any_fit("evaluation.step_fraction=2"), _cfg_error,
         r"evaluation\.step_fraction .* must be in \(0, 1\], got 2"),
    Case("config_t_obs_zero", "override evaluation.t_obs=[0]",
         "ConfigError naming the key, before any fit", _before_any_fit("evaluation.t_obs=[0]"),
         _cfg_error, r"evaluation\.t_obs must be null or a non-empty list of observed point "
         r"counts >= 1, got \[0\]"),
    Case("config_t_obs_beyond_t", "override evaluation.t_obs=[1000] (T=50)",
         "ConfigError naming the range, once T is known and before any fit",
         _before_any_fit("evaluation.t_obs=[1000]"), _cfg_error,
         r"evaluation\.t_obs must lie in \[1, T=50\], got \[1000\]"),
    Case("config_n_resamples", "override evaluation.n_resamples=0",
         "ConfigError naming the key, before any fit (not a raw ValueError)",
         _before_any_fit("evaluation.n_resamples=0"), _cfg_error,
         r"evaluation\.n_resamples must be an integer >= 1, got 0"),
    Case("run_dir_is_file", "train.py hydra.run.dir=<an existing file>",
         "one line naming the path (error: ..., exit 2), before Hydra's FileExistsError",
         _case_run_dir_file, _cfg_error,
         r"hydra\.run\.dir=.*results\.txt is a file, not a folder"),
    # issue 33, data readers, scenes and the online predictor
    Case("scene_alias_bomb", "a 497-byte scene YAML of aliases nested 9 deep, 9 at each level",
         "SceneError naming the file and line: aliases are refused (not a hang)",
         _case_scene_alias_bomb, S, r"scene file .*scene\.yaml, line 2: YAML aliases \(\*l0\) "
         r"are not allowed in a scene file"),
    Case("scene_huge_boundary", "a region boundary of 20,000 vertices",
         "validated in O(n) memory (under 64 MB; not the 3 GB pair matrices)",
         _case_scene_huge_boundary, check=lambda out: out[0] == 20_000 and out[1] < 64e6),
    Case("csv_column_negative", "override dataset.x=-1 (a CSV of 4 columns)",
         "DataError naming the key and the file's column count (not x from the y column)",
         lambda tmp: csv_dataset(tmp, good_rows(), x=-1), D,
         r"tracks\.csv:1: column dataset\.x=-1 is out of range: the file has 4 columns "
         r"\(indices 0 to 3"),
    Case("csv_time_underscore", "a time field 100_25",
         "DataError naming file:line and the field (not 10025 s, as Python's float reads it)",
         _case_csv(["100_25,99,1.0,5.0"]), D,
         r"tracks\.csv:202: expected a number, got '100_25'"),
    Case("online_far_point", "OnlinePredictor.update((1e200, 1e200))",
         "DataError naming the update and the bound (not a mixture of NaN weights)",
         _case_online_far_point, D, r"update 1 of this track: point \[1e\+200, 1e\+200\] lies "
         r"1e\+200 m from the origin, beyond 1e\+12 m"),
    Case("online_time_overflow", "OnlinePredictor.update at t = -1e308 s, then 1e308 s",
         "DataError: the CSV reader's span check (not 20 steps from 2 points)",
         _case_online_time_overflow, D, r"update 2 of this track: time 1e\+308 s after the "
         r"track's first time -1e\+308 s is a time span too large to compute \(not finite\)"),
    Case("online_nan_tolerance", "OnlinePredictor(model, region_tolerance=nan)",
         "ConfigError naming the key (not a track never flagged outside the region)",
         _case_online_nan_tolerance, _cfg_error,
         r"region_tolerance must be a finite number of metres >= 0, got nan"),
    Case("scene_ray_direction_huge", "ray_direction: [1.7e308, 1.7e308]",
         "the unit diagonal, a finite ray (not a zero direction and an infinite ray)",
         _load_scene(ray_direction=[1.7e308, 1.7e308]),
         check=lambda scene: np.allclose(scene.ray_direction, [0.5**0.5, 0.5**0.5])
         and np.isfinite(scene.ray_lengths).all()),
    Case("scene_name_is_default_name", "obstacle 1 named '2' beside an unnamed obstacle 2",
         "SceneError: obstacle 1's name is obstacle 2's default name (not \"both named '2'\")",
         _load_scene(obstacles=[{"name": "2", "polygon": BOX},
                                {"polygon": [[2, 2], [4, 2], [4, 4], [2, 4]]}]), S,
         r"obstacle 1's name '2' is the default name of obstacle 2, which has none \(unnamed "
         r"obstacles are named by their number\) in .*scene\.yaml: name obstacle 2, or "
         r"rename obstacle 1"),
    # --- issue 33: the up-front checks of a run's configuration, before any fit
    Case("config_step_fraction_tiny", "override evaluation.step_fraction=1e-12 (T=50)",
         "a horizon at every step 1..50, made in O(T) before any fit (not 1e12 fractions: "
         "7.28 TiB; 1e-9 hung)", _case_step_fraction_tiny,
         check=lambda hs: list(hs) == list(range(1, 51))),
    Case("config_n_samples_memory", "override evaluation.n_samples=1000000000 (T=50)",
         "ConfigError naming the key, the GiB one track's samples take and the 1 GiB bound, "
         "before any fit", _before_any_fit("evaluation.n_samples=1000000000"), _cfg_error,
         r"evaluation\.n_samples=1000000000: one track's samples of T=50 points take 745 GiB, "
         r"above the bound of 1 GiB; use at most 1342177 samples", after=_no_model_file),
    Case("config_future_t_obs_at_t", "override evaluation.protocol=future evaluation.t_obs=[50] "
         "(T=50)", "ConfigError naming evaluation.t_obs and [1, T-1], before any fit (not the "
         "internal validation_horizons during it)",
         _before_any_fit("evaluation.protocol=future", "evaluation.t_obs=[50]"), _cfg_error,
         r"evaluation\.t_obs must lie in \[1, T-1=49\] under evaluation\.protocol=future .*"
         r"got \[50\]", after=_no_model_file),
    Case("config_val_fraction_zero", "override dataset.split.val_fraction=0 (optimized_metric "
         "reads validation)", "ConfigError naming the key and optimized_metric, before any fit (no "
         "model.pt)", _before_any_fit("dataset.split.val_fraction=0"), _cfg_error,
         r"dataset\.split\.val_fraction=0\.0 leaves the validation split empty \(of 96 "
         r"training tracks\), and optimized_metric='validation\.", after=_no_model_file),
    Case("config_tiny_dataset", "override dataset.n=5 (validation: round(0.1 x 4) = 0 tracks)",
         "ConfigError naming dataset.split.val_fraction, before any fit (no model.pt)",
         _before_any_fit("dataset.n=5"), _cfg_error,
         r"dataset\.split\.val_fraction=0\.1 leaves the validation split empty \(of 4 "
         r"training tracks\)", after=_no_model_file),
    Case("config_score_test_no_validation", "override evaluation.score_test=false "
         "dataset.split.val_fraction=0 optimized_metric=methods.ours.ade.50%",
         "ConfigError naming the key and score_test, before any fit (was after it)",
         _before_any_fit("evaluation.score_test=false", "dataset.split.val_fraction=0",
                         "optimized_metric=methods.ours.ade.50%"), _cfg_error,
         r"dataset\.split\.val_fraction=0\.0 leaves the validation split empty .* "
         r"evaluation\.score_test=false scores it only", after=_no_model_file),
    Case("config_n_steps_two", "override dataset.n_steps=2 (the constant-velocity baseline)",
         "ConfigError naming dataset.n_steps and the expert that needs T >= 3, before any fit",
         _before_any_fit("dataset.n_steps=2"), _cfg_error,
         r"dataset\.n_steps=2: baseline\.constant_velocity \(ConstantVelocity\) fits on tracks "
         r"of at least 3 points", after=_no_model_file),
    Case("config_n_steps_one", "override dataset.n_steps=1",
         "ConfigError naming dataset.n_steps and the expert that needs T >= 2, before any fit",
         _before_any_fit("dataset.n_steps=1"), _cfg_error,
         r"dataset\.n_steps=1: lowlevel \(ClassGMM\) fits on tracks of at least 2 points",
         after=_no_model_file),
    # run records and sweep folders (issue 33)
    Case("sweep_env_interpolation", "aggregate a sweep whose .hydra/config.yaml sets "
         "baseline.naive.covariance: ${oc.env:SECRET_TOKEN}",
         "DataError naming the file and key; nothing resolved, the value in no output",
         _case_sweep_env_interpolation, D, r"config\.yaml: baseline\.naive\.covariance: "
         r"'\$\{oc\.env:SECRET_TOKEN\}' is an interpolation that aggregation does not resolve",
         after=_nothing_leaked),
    Case("sweep_nan", "aggregate a run whose metrics.json holds NaN (ours ADE at 48%)",
         "results.md says which values are NaN, and a warning", _case_sweep_nan,
         match=r"1 value\(s\) are NaN in their run's metrics\.json \(0: ours ADE 48%\)",
         check=lambda md: "**Not a number**: 1 value(s)" in md and "0: ours ADE 48%" in md),
    Case("sweep_status_list", "aggregate a run whose status.json holds a list",
         "DataError naming the file", _bad_record("status.json", "[1, 2]\n"), D,
         r"0/status\.json: not a run status \(a list; expected a mapping"),
    Case("sweep_horizons_strings", "aggregate a metrics.json whose horizons are strings",
         "DataError naming the file and key",
         _bad_metrics(lambda m: m.update(horizons={"48%": "half"})), D,
         r"metrics\.json: metrics\.json horizons must map each label to its observed count"),
    Case("sweep_horizons_list", "aggregate a metrics.json whose horizons are a list",
         "DataError naming the file and key",
         _bad_metrics(lambda m: m.update(horizons=["48%"])), D,
         r"metrics\.json: metrics\.json horizons must map each label"),
    Case("sweep_ours_number", "aggregate a metrics.json whose methods.ours is a number",
         "DataError naming the file and key",
         _bad_metrics(lambda m: m["methods"].update(ours=3)), D,
         r"metrics\.json: metrics\.json methods\.ours must map each metric to its values"),
    Case("sweep_overrides_invalid", "aggregate a run whose overrides.yaml is invalid YAML",
         "DataError naming the file", _bad_record(".hydra/overrides.yaml", "[seed=0\n"), D,
         r"overrides\.yaml: unreadable overrides\.yaml"),
    Case("sweep_overrides_int", "aggregate a run whose overrides.yaml is an int",
         "DataError naming the file", _bad_record(".hydra/overrides.yaml", "3\n"), D,
         r"overrides\.yaml: overrides\.yaml must be a list of overrides \(key=value\), got int"),
    Case("aggregate_missing", "python -m topotorch.cli.aggregate <a path that does not exist>",
         "DataError: the folder does not exist (not \"no finished runs\")",
         _case_aggregate_missing, D, r"sweep folder .*no_such_sweep does not exist"),
    Case("sweep_with_evaluation", "aggregate a sweep whose run 0 holds evaluate.py's "
         "evaluations/<time>/", "one run: the evaluation is read as the run's, logged",
         _case_sweep_with_evaluation, match=r"left out 1 evaluation\(s\) of the runs",
         check=lambda names: names == ["0"]),
    Case("refused_run_writes_nothing", "train.py seed=1 into a folder a seed-0 run holds",
         "ConfigError before Hydra writes: the seed-0 run's .hydra/overrides.yaml kept",
         _case_refused_run_writes_nothing, _cfg_error,
         r"run folder .*run is in use by another run \(pid \d+\)",
         after=_first_run_record_kept),
    Case("evaluation_record", "evaluate.py hydra.run.dir=<a training run> (documented)",
         "Hydra's record goes to <run>/evaluations/<time>/.hydra, the run's .hydra kept",
         _case_evaluation_record,
         check=lambda d: d.parent.name == "evaluations" and not (d.parents[1] / ".hydra").exists()),
    Case("evaluate_twice", "a second evaluate.py into a folder holding an evaluation's results",
         "ConfigError naming the folder; the first metrics.json kept", _case_evaluate_twice,
         _cfg_error, r"run folder .*eval already holds the results of an evaluation "
         r"\(metrics\.json\)", after=_first_evaluation_kept),
    Case("failed_train_user_tmp", "a failing train into a folder holding the user's .notes.tmp",
         "the run's own temporary files removed by name; .notes.tmp kept",
         _case_failed_train_user_tmp, _cfg_error, r"seed must be an integer",
         after=lambda tmp: (tmp / "run" / ".notes.tmp").exists()),
    Case("scene_in_run_folder", "hydra.run.dir=X dataset.scene=X/config.yaml",
         "ConfigError naming the key, before the run writes; the scene kept",
         _case_scene_in_run_folder, _cfg_error, r"dataset\.scene=.*run/config\.yaml is in the "
         r"run folder .*run, where the run writes its own config\.yaml", after=_scene_kept),
    Case("run_dir_with_equals", "evaluate.py run_dir=S/1_seed=1 (Hydra's sweep folder names)",
         "accepted: the path is read as it is (here: no model there, one line)",
         _case_run_dir_with_equals,
         check=lambda r: _one_line_error(r, "1_seed=1/model.pt does not exist")),
    Case("chdir_relative", "hydra.job.chdir=true dataset.scene=scene.yaml (relative, exists)",
         "one line: the job runs in the run folder, where the relative path does not exist",
         _case_chdir_relative, check=lambda r: _one_line_error(
             r, "hydra.job.chdir=true runs the job in", "where the command started")),
    Case("sweep_job_fails", "train.py -m seed=4294967296,4294967297",
         "every job runs; one line per failed job naming it (seed and its range), then one "
         "counting them; exit 2", _case_sweep_job_fails, check=_every_job_named),
    # issue 33: model files checked at load (the model file format)
    Case("model_means_shape", "a model file whose low-level means_ are (6, 39) for T=20",
         "ModelFileError at load naming the parameter and the shape expected",
         _lowlevel_array("means_", lambda a: a[:, :39]), M,
         r"model\.pt: parameter lowlevel\.means_ must be a float array of shape \(K, 2T\) = "
         r"\(6, 40\), got shape \(6, 39\)"),
    Case("model_means_0d", "a model file whose low-level means_ are one number",
         "ModelFileError at load naming the parameter", _lowlevel_array("means_", np.sum), M,
         r"parameter lowlevel\.means_ must be a float array .*, got shape \(\)"),
    Case("model_means_empty", "a model file whose low-level means_ are empty (0, 40)",
         "ModelFileError at load naming the parameter", _lowlevel_array("means_", lambda a: a[:0]),
         M, r"parameter lowlevel\.means_ must be a float array .*, got shape \(0, 40\)"),
    Case("model_means_bool", "a model file whose low-level means_ are stored as bool",
         "ModelFileError at load naming the parameter and its dtype (not a silent ADE)",
         _lowlevel_array("means_", lambda a: a > 5), M,
         r"parameter lowlevel\.means_ must be a float array .*, got dtype bool"),
    Case("model_means_int", "a model file whose low-level means_ are stored as int64",
         "ModelFileError at load naming the parameter and its dtype (not a silent ADE)",
         _lowlevel_array("means_", lambda a: a.astype(np.int64)), M,
         r"parameter lowlevel\.means_ must be a float array .*, got dtype int64"),
    Case("model_component_class_range", "a model file whose component_class_ names class 7 "
         "of 3", "ModelFileError at load naming the parameter, the entry and the range",
         _lowlevel_array("component_class_", lambda a: np.r_[a[:-1], 7]), M,
         r"parameter lowlevel\.component_class_ entries must each be an integer >= 0 and "
         r"< C=3, got 7 at \[5\]"),
    Case("model_chol_zero", "a model file whose Cholesky factors chol_ are all zero",
         "ModelFileError at load naming the parameter (not a JSON error in predict)",
         _lowlevel_array("chol_", np.zeros_like), M,
         r"parameter lowlevel\.chol_ must be lower-triangular with a positive diagonal"),
    Case("model_log_weights_all_inf", "a model file whose component log weights are all -inf",
         "ModelFileError at load naming the parameter (not exit 0)",
         _lowlevel_array("component_log_weights_", lambda a: np.full_like(a, -np.inf)), M,
         r"parameter lowlevel\.component_log_weights_ must not be all -inf"),
    Case("model_obs_noise_negative", "a model file whose low-level obs_noise is -0.1",
         "ModelFileError at load naming the parameter (not exit 0 with a wrong ADE)",
         _lowlevel_param("obs_noise", -0.1), M,
         r"parameter lowlevel\.obs_noise must be a finite number > 0, got -0\.1"),
    Case("model_obs_noise_nan", "a model file whose low-level obs_noise is NaN",
         "ModelFileError at load naming the parameter (not NaN metrics)",
         _lowlevel_param("obs_noise", float("nan")), M,
         r"parameter lowlevel\.obs_noise must be a finite number > 0, got nan"),
    Case("model_n_steps_negative", "a model file whose n_steps is -5",
         "ModelFileError at load naming n_steps", _crafted_model(lambda p: p.update(n_steps=-5)),
         M, r"model\.pt: parameter n_steps must be an integer >= 2, got -5"),
    Case("model_n_steps_zero", "a model file whose n_steps is 0",
         "ModelFileError at load naming n_steps", _crafted_model(lambda p: p.update(n_steps=0)),
         M, r"model\.pt: parameter n_steps must be an integer >= 2, got 0"),
    Case("model_bare_state", "a model file whose lowlevel is a ClassGMM's to_dict without its "
         "class", "ModelFileError at load: what it holds, not an expert",
         _crafted_model(_bare_state), M, r"model\.pt: lowlevel holds a dict, not a LowLevelExpert"),
    Case("model_bare_attributes", "a model file whose lowlevel is a ClassGMM's learned "
         "attributes alone", "ModelFileError at load naming a missing parameter",
         _crafted_model(_bare_attributes), M,
         r"parameter lowlevel\.\w+ is missing: not a restorable ClassGMM"),
    Case("model_scene_as_expert", "a model file whose lowlevel is a Scene",
         "ModelFileError at load: what it holds, not an expert", _crafted_model(_scene_as_expert),
         M, r"model\.pt: lowlevel holds a Scene, not a LowLevelExpert"),
    Case("model_nested_meta", "a model file whose meta holds a list nested 1,500 deep",
         "ModelFileError at load (topotorch.io.MAX_DEPTH, 100), not a RecursionError",
         _crafted_model(_nested_meta), M,
         r"model\.pt: meta is nested more than 100 levels deep"),
    Case("model_deflated", "a model file re-packed deflated: 0.5 MB that unpacks to 17 MB",
         "ModelFileError before anything is unpacked (topotorch.io.MAX_EXPANSION, 16 times "
         "the file's size, by the sizes the archive declares)", _case_model_deflated, M,
         r"model\.pt declares 1\d,\d{3},\d{3} bytes unpacked from .*, more than "
         r"topotorch\.io\.MAX_EXPANSION=16 times its size"),
    Case("model_logdet_inf", "a model file holding a low-level _logdet_cum of -inf (as "
         "files written before it was built on first use hold it)",
         "it predicts as the model saved (not NaN weights blamed on the queries): what the "
         "factors give is rebuilt from chol_, checked, never read from the file",
         _lowlevel_array("_logdet_cum", lambda a: np.full((6, 21), -np.inf)),
         check=_predicts_as_saved),
    # issue 33, the command-line tools: outputs, Ctrl-C, formats and ranges
    Case("predict_plot_is_output", "predict output=same.png plot=same.png",
         "ConfigError before any work: the figure would replace the predictions",
         _case_predict_plot_is_output, _cfg_error,
         r"plot=.*same\.png is the predictions' file \(output=.*same\.png; the same path\): "
         r"give the figure another file", after=_nothing_at("same.png")),
    Case("discover_plot_is_out", "discover --out s.png --plot s.png",
         "one line, exit 2, before any work: the figure would replace the scene",
         lambda tmp: _discover(tmp, "--out", tmp / "s.png", "--plot", tmp / "s.png"),
         check=_one_line(2, r"^error: --plot .*s\.png is the scene file \(--out .*s\.png; "
                            r"the same path\)"), after=_nothing_at("s.png")),
    Case("predict_into_fifo", "predict output=<a FIFO with a reader>",
         "written in place: the reader gets every line, the FIFO stays a FIFO",
         _case_predict_into_fifo, check=_streamed),
    Case("predict_into_descriptor", "predict output=<a link to /proc/self/fd/N, a pipe>",
         "written in place through the descriptor: the pipe's reader gets every line, the "
         "link stays", _case_predict_into_descriptor, check=_streamed),
    Case("predict_interrupted", "Ctrl-C in predict part way, onto an existing output",
         "one line `interrupted: nothing written; p.jsonl kept as before`, exit 130; the old "
         "output unchanged", _case_predict_interrupted,
         check=_one_line(130, r"^interrupted: nothing written; .*p\.jsonl kept as before$"),
         after=lambda tmp: ((tmp / "p.jsonl").read_bytes() == PREVIOUS
                            and _no_temporary_left(tmp))),
    Case("train_interrupted", "Ctrl-C during the fit of train.py",
         "one line `interrupted: <run> is marked failed in status.json; ...`, exit 130",
         _case_train_interrupted,
         check=_one_line(130, r"^interrupted: .*run is marked failed in status\.json; its "
                              r"files are whole but the run is not complete$"),
         after=_marked_failed),
    Case("predict_plot_unknown_format", "predict plot=fig.jpgg",
         "ConfigError naming the extensions allowed, before any work (no predictions)",
         lambda tmp: _predict_command(tmp, f"output={tmp / 'p.jsonl'}",
                                      f"plot={tmp / 'fig.jpgg'}"),
         check=_one_line(2, r"^error: plot=.*fig\.jpgg: \.jpgg is not a figure format; give "
                            r"a file ending in one of .*\.pdf, .*\.png, .*\.svg"),
         after=_nothing_at("p.jsonl", "fig.jpgg")),
    Case("toy_unknown_format", "python -m topotorch.cli.toy --out toy.txt",
         "one line naming the extensions allowed, exit 2, before any work",
         _case_toy_unknown_format,
         check=_one_line(2, r"^error: --out .*toy\.txt: \.txt is not a figure format; .*"
                            r"\.png"), after=_nothing_at("toy.txt")),
    Case("discover_cell_not_positive", "discover --cell 0, -1 or nan",
         "argparse's one line naming --cell and the value, exit 2 (not the region's -2)",
         lambda tmp: [_discover(tmp, "--cell", v) for v in ("0", "-1", "nan")],
         check=lambda results: all(
             _one_line(2, rf"error: argument --cell: '{v}' must be positive$")(r)
             for v, r in zip(("0", "-1", "nan"), results, strict=True))),
    Case("discover_cell_too_fine", "discover --cell 0.001 (a grid of 1e8 cells)",
         "one line naming --cell and the bound on the grid, before any is allocated "
         "(not a MemoryError)", lambda tmp: _discover(tmp, "--cell", "0.001"),
         check=_one_line(2, r"^error: --cell 0\.001: .* a grid of 1e\+08 cells .*; at most "
                            r"1e\+07 cells and 2e\+07 samples: give a larger --cell$")),
    Case("discover_clearance_too_wide", "discover --clearance 100",
         "one line naming --clearance and the bound, before any grid (not a MemoryError)",
         lambda tmp: _discover(tmp, "--clearance", "100"),
         check=_one_line(2, r"^error: --clearance 100: 400 cells of --cell 0\.25; at most "
                            r"100 cells \(25 m\)$")),
    Case("discover_min_area_negative", "discover --min-area -1",
         "argparse's one line naming --min-area, exit 2 (not qhull's 'No points given')",
         lambda tmp: _discover(tmp, "--min-area", "-1"),
         check=_one_line(2, r"error: argument --min-area: '-1' must be positive$")),
    Case("discover_min_count_too_high", "discover --min-count 100000 (60 tracks)",
         "one line naming min_count and the most tracks through one cell, exit 2",
         lambda tmp: _discover(tmp, "--min-count", "100000"),
         check=_one_line(2, r"^error: discover_region: no cell is walked by min_count=100000 "
                            r"trajectories \(at most \d+ pass one cell\); lower min_count$")),
    Case("discover_ray_zero", "discover --ray 0 0",
         "argparse's one line: no direction (not a scene error about [nan nan])",
         lambda tmp: _discover(tmp, "--ray", "0", "0"),
         check=_one_line(2, r"error: argument --ray: 0 0 is no direction: give two numbers, "
                            r"not both 0$")),
    # issue 35: the split is one node of the dataset config
    Case("config_flat_split_key", "train.py dataset.n_train=1000 (the key before the split "
         "was one node)", "one line naming the key it is now, dataset.split.n_train, exit 2 "
         "(not Hydra's 'not in struct')",
         lambda tmp: _command("train", ["dataset.n_train=1000", f"hydra.run.dir={tmp}"]),
         check=_one_line(2, r"^error: dataset\.n_train is now dataset\.split\.n_train .*: "
                            r"write dataset\.split\.n_train=1000$")),
    Case("config_flat_split_method", "describe dataset=gc dataset.split=per_class",
         "one line naming the key it is now, dataset.split.method, exit 2",
         lambda tmp: _command("describe", ["dataset=gc", "dataset.split=per_class",
                                           f"hydra.run.dir={tmp}"]),
         check=_one_line(2, r"^error: dataset\.split is now dataset\.split\.method .*: "
                            r"write dataset\.split\.method=per_class$")),
]


def _params():
    for c in CASES:
        marks = [pytest.mark.xfail(strict=True, reason=c.pending)] if c.pending else []
        yield pytest.param(c, id=c.name, marks=marks)


@pytest.mark.parametrize("case", list(_params()))
def test_bad_input(case: Case, tmp_path, caplog):
    caplog.set_level(logging.INFO)
    if case.error is not None:
        with pytest.raises(case.error()) as info:
            case.run(tmp_path)
        assert re.search(case.match, str(info.value)), str(info.value)
        assert case.after is None or case.after(tmp_path)
        return
    result = case.run(tmp_path)
    if case.match:
        assert re.search(case.match, caplog.text), caplog.text[-2000:]
    if case.check is not None:
        assert case.check(result)
    assert case.after is None or case.after(tmp_path)


def test_table_covers_every_case_once():
    names = [c.name for c in CASES]
    assert len(set(names)) == len(names)
    assert all(c.input and c.outcome and (c.error or c.match or c.check) for c in CASES)
    assert table().count("\n") == len(CASES) + 2


@pytest.mark.parametrize("command", ["train", "evaluate", "describe"])
def test_run_dir_that_is_a_file_is_one_line(command, tmp_path, capsys, monkeypatch):
    """Every command's config checks its output folder before Hydra creates it: one line
    on stderr and exit status 2, as the commands' own errors (not a FileExistsError)."""
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from topotorch.pipeline import register

    monkeypatch.delenv("TOPOTORCH_DEBUG", raising=False)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    (tmp_path / "out").write_text("a file\n")
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3", job_name="bad"):
        cfg = compose(command, overrides=[f"hydra.run.dir={tmp_path / 'out' / 'run'}"],
                      return_hydra_config=True)
    checks = [instantiate(node) for node in cfg.hydra.callbacks.values()
              if node._target_.endswith("OutputFolderCheck")]
    assert len(checks) == 1
    with pytest.raises(SystemExit) as info:
        checks[0].on_run_start(cfg)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: hydra.run.dir="), err
    assert f"{tmp_path / 'out'} is a file" in err


def _cell(text: str) -> str:
    return text.replace("|", "\\|")  # a bare pipe would split the cell


def table() -> str:
    """The cases as a Markdown table: name | input | outcome."""
    lines = ["| name | input | outcome |", "| --- | --- | --- |"]
    lines += [f"| {c.name} | {_cell(c.input)} | {_cell(c.outcome)} |" for c in CASES]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    if "--table" in sys.argv[1:]:
        sys.stdout.write(table())
    else:
        sys.stderr.write("usage: python -m tests.test_bad_inputs --table\n")
        sys.exit(2)
