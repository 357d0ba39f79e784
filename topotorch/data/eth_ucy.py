"""ETH / UCY pedestrians, cut into the field's 20-frame windows.

Two file layouts are read (``layout="auto"`` tells them by the number of fields):

- ``obsmat``: the BIWI ``obsmat.txt`` of ETH and Hotel, eight fields a row,
  ``frame, ped, pos_x, pos_z, pos_y, v_x, v_z, v_y`` in metres; the ground plane is
  pos_x and pos_y (the 3rd and 5th fields);
- ``xy``: the common four-field ``frame ped x y`` text files (the UCY scenes, and the
  copies of all five scenes that most loaders ship).

A frame number counts video frames, so one annotation step is several of them (Hotel
10 at 25 fps, ETH's obsmat 6 at 15 fps; the common four-field ETH copy is resampled to
a 10-frame grid): ``frame_step="auto"`` takes, per file, the most common step between a
pedestrian's consecutive rows. Annotations are ``fps`` a second (2.5: dt = 0.4 s).

**Windows**, by the rules of Social-GAN's loader: a window is ``obs_len + pred_len``
(8 + 12) consecutive frames of one file, ``f, f + s, ..., f + 19 s`` for the file's
frame step s, one starting at every annotated frame (sliding by one frame step); a
pedestrian is in a window only if annotated in every one of its frames; a window is
kept only if at least ``min_peds`` (2, the reference) pedestrians are. Each kept
pedestrian-window is one trajectory of ``obs_len + pred_len`` points. On a file whose
annotated frames form one gap-free grid these are the reference loader's windows;
where the grid has a frame nobody is annotated in, the reference loader's list of
frames joins the two sides of the gap into one window, and here no window spans it.

**Splits.** With ``test_scene`` (leave one scene out, for scene-agnostic methods such
as constant velocity and Linear) the windows of the test scene's files are the test
split and every other file trains, its last ``val_fraction`` of frames validating.
Without it (``split="time"``) each file is split in time: the last ``test_fraction``
of its frames tests, the ``val_fraction`` before it validates, the earlier frames
train; a window that straddles a boundary belongs to no split (counted in the log).
Each trajectory's group is its pedestrian (``scene/ped``): the paired bootstraps
resample pedestrians, all windows of one together.

Topology needs a scene YAML of the user's (obstacles, rays), as for ``dataset=csv``;
with ``scene=None`` the scene is the data's bounding box without obstacles, every
window has the empty word (), and topology is inert.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from topotorch.data._steps import class_table, record
from topotorch.data.csv import read_csv_tracks, read_recordings, read_text_file
from topotorch.data.from_tracks import load_scene
from topotorch.data.report import constant_velocity_errors, error_summary
from topotorch.data.splits import FILE_SPLITS, SplitSpec, as_split, time_parts
from topotorch.data.trajectories import DatasetSplits, Track, TrajectorySet
from topotorch.errors import ConfigError, DataError
from topotorch.topology.scene import Scene
from topotorch.topology.signature import signatures

__all__ = [
    "LAYOUTS",
    "SPLITS",
    "FrameFile",
    "Windows",
    "FOLD_PARTS",
    "cut_windows",
    "detect_frame_step",
    "fold_files",
    "make_eth_ucy_dataset",
    "read_frames",
    "read_obsmat",
    "scene_name",
]

log = logging.getLogger(__name__)

LAYOUTS = ("auto", "obsmat", "xy")
SPLITS = FILE_SPLITS  # the split methods of ETH/UCY recordings (SplitSpec.method)
# fields a row, and the columns (from 0) of frame, pedestrian, x and y, per layout
_FIELDS = {"obsmat": 8, "xy": 4}
_COLUMNS = {"obsmat": (0, 1, 2, 4), "xy": (0, 1, 2, 3)}
_LAYOUT_TEXT = {"obsmat": "frame, ped, pos_x, pos_z, pos_y, v_x, v_z, v_y",
                "xy": "frame ped x y"}
_SEPARATORS = re.compile(r"[\s,;]+")
_LINE_END = re.compile(r"\r\n|\r|\n")
# a frame matches another within this share of a frame step
_FRAME_TOLERANCE = 1e-6


@dataclass
class FrameFile:
    """The pedestrians of one file: tracks whose ``times`` are frame numbers."""

    path: str
    layout: str
    tracks: list[Track]
    n_rows: int

    @property
    def first_frame(self) -> float:
        return float(min(t.times[0] for t in self.tracks))

    @property
    def last_frame(self) -> float:
        return float(max(t.times[-1] for t in self.tracks))

    @property
    def n_frames(self) -> int:
        """Distinct annotated frames."""
        return int(np.unique(np.concatenate([t.times for t in self.tracks])).size)


@dataclass
class Windows:
    """Every fully annotated pedestrian-window of one file (before the ``min_peds`` rule).

    ``points`` (W, L, 2) metres; ``peds`` (W,) pedestrian labels; ``starts`` (W,) the
    first frame of each; ``sizes`` (W,) how many pedestrians are fully annotated in
    that window (the ``min_peds`` rule keeps ``sizes >= min_peds``). Sorted by start
    frame, then by the file's order of pedestrians (first appearance, then id).
    """

    points: np.ndarray
    peds: list[str]
    starts: np.ndarray
    sizes: np.ndarray
    frame_step: float
    length: int
    ends: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.ends = self.starts + (self.length - 1) * self.frame_step

    def __len__(self) -> int:
        return len(self.peds)

    def counts(self, min_peds: int = 1) -> dict[str, int]:
        """``{"windows", "pedestrian_windows"}`` kept by the rule ``sizes >= min_peds``."""
        keep = self.sizes >= int(min_peds)
        return {"windows": int(np.unique(self.starts[keep]).size),
                "pedestrian_windows": int(keep.sum())}


def _lines(path: Path) -> list[str]:
    return _LINE_END.split(read_text_file(path))


def _fields(line: str) -> list[str]:
    return [f for f in _SEPARATORS.split(line.strip()) if f]


def _check_layout(path: Path, layout: str) -> str:
    """The layout of ``path`` (``auto``: by the first row's number of fields); a
    DataError naming the file and line of the first row with another number of fields."""
    if layout not in LAYOUTS:
        raise ConfigError(f"dataset.layout must be one of {LAYOUTS}, got {layout!r}")
    rows = [(i + 1, ln) for i, ln in enumerate(_lines(path))
            if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise DataError(f"{path}: empty file (expected rows of {_LAYOUT_TEXT['obsmat']} or "
                        f"{_LAYOUT_TEXT['xy']})")
    if layout == "auto":
        lineno, line = rows[0]
        n = len(_fields(line))
        found = next((name for name, k in _FIELDS.items() if k == n), None)
        if found is None:
            raise DataError(
                f"{path}:{lineno}: {n} fields; expected 8 (BIWI obsmat: "
                f"{_LAYOUT_TEXT['obsmat']}) or 4 ({_LAYOUT_TEXT['xy']})")
        layout = found
    want = _FIELDS[layout]
    for lineno, line in rows:
        n = len(_fields(line))
        if n != want:
            raise DataError(f"{path}:{lineno}: {n} fields, expected {want} of the {layout} "
                            f"layout ({_LAYOUT_TEXT[layout]})")
    return layout


def _label(raw: str) -> str:
    """A pedestrian id as text: ``1.0000000e+00`` (the obsmat's floats) reads ``1``."""
    try:
        value = float(raw)
    except ValueError:
        return raw
    return str(int(value)) if value.is_integer() else raw


def read_frames(path: str | os.PathLike, layout: str = "auto") -> FrameFile:
    """The pedestrians of one ETH/UCY file, each a track of (frame, x, y) rows.

    Parameters
    ----------
    path : path-like
        A BIWI ``obsmat.txt`` or a four-field ``frame ped x y`` file (whitespace,
        comma or semicolon separated; blank and ``#`` lines are skipped).
    layout : {"auto", "obsmat", "xy"}, default="auto"
        The layout (see the module docstring); ``auto`` reads it from the first row.

    Returns
    -------
    FrameFile
        Tracks whose ``times`` are frame numbers and ``points`` the ground plane in
        metres, ids as text (``1.0000000e+00`` reads ``1``).

    Raises
    ------
    DataError
        One line naming the file and line: a row with the wrong number of fields, a
        field that is not a number, one pedestrian twice in a frame, two spellings of
        one id.
    """
    path = Path(path)
    layout = _check_layout(path, layout)
    time, agent, x, y = _COLUMNS[layout]
    tracks = read_csv_tracks(path, time=time, agent=agent, x=x, y=y, delimiter="auto",
                             header=None)
    seen: dict[str, str] = {}
    out = []
    for t in tracks:
        label = _label(t.id)
        if label in seen:
            raise DataError(f"{t.source}: pedestrian {t.id!r} is also written {seen[label]!r} "
                            f"(both read as {label})")
        seen[label] = t.id
        out.append(Track(label, t.times, t.points, source=t.source))
    return FrameFile(str(path), layout, out, sum(len(t) for t in out))


def detect_frame_step(frames: FrameFile) -> float:
    """The most common step between a pedestrian's consecutive frames in ``frames``."""
    steps = [np.diff(t.times) for t in frames.tracks if len(t) > 1]
    if not steps:
        raise DataError(f"{frames.path}: no pedestrian has two rows, so the frame step "
                        "cannot be told (pass dataset.frame_step)")
    values, counts = np.unique(np.round(np.concatenate(steps), 6), return_counts=True)
    return float(values[np.argmax(counts)])


def _frame_step(frames: FrameFile, frame_step) -> float:
    if isinstance(frame_step, str):
        if frame_step != "auto":
            raise ConfigError(f"dataset.frame_step must be 'auto' or a number of frames > 0, "
                              f"got {frame_step!r}")
        step = detect_frame_step(frames)
        log.info("%s: one annotation every %g frames (the most common step)", frames.path,
                 step)
    else:
        step = float(frame_step)
    if not (np.isfinite(step) and step > 0):
        raise DataError(f"{frames.path}: frame step {step:g} must be > 0 (pass "
                        "dataset.frame_step)")
    return step


def cut_windows(frames: FrameFile, length: int = 20, frame_step: float | str = "auto") -> Windows:
    """Every pedestrian-window of ``length`` consecutive frames in which the pedestrian is
    annotated in every frame (see the module docstring), with each window's count of
    such pedestrians."""
    length = int(length)
    if length < 2:
        raise ConfigError(f"a window needs at least 2 frames (obs_len + pred_len), got {length}")
    step = _frame_step(frames, frame_step)
    tol = _FRAME_TOLERANCE * step
    offsets = step * np.arange(length)
    points, peds, starts, rank = [], [], [], []
    for k, t in enumerate(frames.tracks):
        f = t.times
        if len(f) < length:
            continue
        target = f[:, None] + offsets[None, :]  # (n, L): the frames a window from f needs
        idx = np.clip(np.searchsorted(f, target - tol), 0, len(f) - 1)
        full = (np.abs(f[idx] - target) <= tol).all(axis=1)
        if full.any():
            points.append(t.points[idx[full]])
            starts.append(f[full])
            peds += [t.id] * int(full.sum())
            rank.append(np.full(int(full.sum()), k))
    if not peds:
        return Windows(np.zeros((0, length, 2)), [], np.zeros(0), np.zeros(0, dtype=int),
                       step, length)
    pts, st = np.concatenate(points), np.concatenate(starts)
    key = np.round((st - frames.first_frame) / step, 6)
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    order = np.lexsort((np.concatenate(rank), st))  # by start frame, then file order
    return Windows(pts[order], [peds[i] for i in order], st[order],
                   counts[inverse.reshape(-1)][order], step, length)


def read_obsmat(path: str | os.PathLike, fps: float = 2.5, frame_step: float | str = "auto",
                id_prefix: str = "", layout: str = "obsmat") -> list[Track]:
    """Per-pedestrian tracks (times in seconds, points in metres) of one file: the raw
    recording, not cut into windows. Times are ``frame / frame_step / fps``."""
    if not float(fps) > 0:
        raise ConfigError(f"dataset.fps (annotations a second) must be > 0, got {fps}")
    frames = read_frames(path, layout)
    step = _frame_step(frames, frame_step)
    return [Track(f"{id_prefix}{t.id}", t.times / step / float(fps), t.points, source=t.source)
            for t in frames.tracks]


def scene_name(path: str | os.PathLike) -> str:
    """A file's scene name: its folder for a file named ``obsmat.txt`` (``seq_hotel``),
    its stem otherwise (``biwi_hotel``, ``crowds_zara01``)."""
    p = Path(path)
    return (p.parent.name or p.stem) if p.stem == "obsmat" else p.stem


def _matches(test_scene: str, path: str, name: str) -> bool:
    tokens = [tok for tok in re.split(r"[^0-9A-Za-z]+", name) if tok]
    return test_scene in (str(path), name) or test_scene in tokens


def _frame_text(frame: float) -> str:
    return str(int(frame)) if float(frame).is_integer() else f"{frame:g}"


def _no_obstacles(points: np.ndarray, name: str) -> Scene:
    """A scene without obstacles around ``points``: their bounding box, 1 m wider."""
    flat = points.reshape(-1, 2)
    lo, hi = flat.min(axis=0) - 1.0, flat.max(axis=0) + 1.0
    box = [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]
    return Scene(boundary=box, obstacles=[], name=f"{name} (no obstacles)")


def _check_settings(obs_len, pred_len, min_peds, fps) -> None:
    for key, value, low in (("obs_len", obs_len, 2), ("pred_len", pred_len, 1),
                            ("min_peds", min_peds, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ConfigError(f"dataset.{key} must be an integer >= {low}, got {value!r}")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (
            np.isfinite(fps) and fps > 0):
        raise ConfigError(f"dataset.fps (annotations a second) must be > 0, got {fps!r}")


FOLD_PARTS = ("train", "val", "test")
"""The folders of one stored leave-one-scene-out fold, each the split of its files."""


def fold_files(root: str | os.PathLike, scene: str) -> list[tuple[Path, str]]:
    """(file, split) of every file of the stored fold ``root/scene/{train,val,test}/``
    (Social-GAN's layout: the fold of a scene tests on its own files and trains and
    validates on the other scenes'), sorted by split then name.

    Raises
    ------
    ConfigError
        One line naming the folder: ``root`` holds no folder ``scene`` (the ones it
        holds are listed), or the fold lacks a split folder or files in it.
    """
    root = Path(root)
    scenes = sorted(p.name for p in root.iterdir()
                    if p.is_dir() and all((p / part).is_dir() for part in FOLD_PARTS))
    fold = root / str(scene)
    if str(scene) not in scenes:
        raise ConfigError(
            f"{fold}: no stored fold (a folder with {'/, '.join(FOLD_PARTS)}/): "
            f"dataset.split.test_scene must be one of {scenes or 'the folds in'} "
            f"{'' if scenes else str(root)}".rstrip())
    out = []
    for part in FOLD_PARTS:
        found = sorted(p for p in (fold / part).iterdir() if p.is_file()
                       and not p.name.startswith("."))
        if not found:
            raise ConfigError(f"{fold / part}: no file (each split folder of a fold holds "
                              "its frame ped x y files)")
        out += [(p, part) for p in found]
    return out


def make_eth_ucy_dataset(
    path: str | os.PathLike | Sequence[str | os.PathLike],
    scene: Scene | str | os.PathLike | None = None,
    *,
    layout: str = "auto",
    fps: float = 2.5,
    frame_step: float | str = "auto",
    obs_len: int = 8,
    pred_len: int = 12,
    min_peds: int = 2,
    split: SplitSpec | str | Mapping = SplitSpec("auto"),
) -> DatasetSplits:
    """ETH/UCY files cut into the field's windows and split (see the module docstring).

    Parameters
    ----------
    path : path-like or sequence of path-like
        One file, or the scene files of a leave-one-scene-out run (each file's scene
        is :func:`scene_name`), or a folder of stored folds
        (``<scene>/{train,val,test}/``, read with ``split.method="fold"``).
    scene : Scene, path-like or None, default=None
        The scene YAML (obstacles, rays) the windows are labelled in, or a packaged
        scene's name; None: the data's bounding box without obstacles (one class).
    layout : {"auto", "obsmat", "xy"}, default="auto"
        File layout, for every file (``auto``: per file, by its number of fields).
    fps : float, default=2.5
        Annotations a second (dt = 1 / fps between a window's points).
    frame_step : float or "auto", default="auto"
        Video frames per annotation; ``auto``: per file, its most common step.
    obs_len, pred_len : int, default=8, 12
        Observed and predicted points of a window (T = obs_len + pred_len).
    min_peds : int, default=2
        A window is kept only if at least this many pedestrians are annotated in all
        of its frames (the reference loader's rule; 1 keeps every pedestrian-window).
    split : SplitSpec, {"auto", "time", "scene", "fold"} or mapping, default=SplitSpec("auto")
        The split (:class:`~topotorch.data.splits.SplitSpec`), by its method:
        ``scene`` leaves its ``test_scene`` out (a file's path, its scene name or a
        word of it: ``hotel`` matches ``seq_hotel`` and ``biwi_hotel``); ``time``: the
        last ``test_fraction`` of each file's frames test, earlier frames train;
        ``fold``: the stored fold of ``test_scene`` in the folder ``path``, each
        file's windows in its folder's split (:func:`fold_files`); ``auto``:
        ``fold`` when ``path`` is a folder and ``test_scene`` is given, ``scene``
        when only ``test_scene`` is. Under ``scene`` and ``time`` the last
        ``val_fraction`` of each training file's frames (before its test part)
        validates; 0: no validation set. A method's name or a mapping of fields
        changes the default in those alone.

    Returns
    -------
    DatasetSplits
        T = obs_len + pred_len points a trajectory, every one real; ids
        ``scene/ped@frame``, groups ``scene/ped``. ``info`` holds each file's frame
        step and window counts with and without the ``min_peds`` rule (``files``),
        the totals (``windows``), the constant-velocity errors over the kept windows
        (``constant_velocity``) and per split (``parts``: each split's
        pedestrian-windows and constant velocity), ``t_obs`` (= obs_len),
        ``time_base`` and ``dt``; each file's classes over its windows in a split
        (``files[k]["classes"]``); the windows with a point inside an obstacle or a
        step through one (``n_collisions``, ``collisions``: their ids), kept and logged.
    """
    _check_settings(obs_len, pred_len, min_peds, fps)
    spec = as_split(split, SplitSpec("auto"))
    tests = spec.test_scenes
    folder = isinstance(path, (str, os.PathLike)) and Path(path).is_dir()
    method = spec.method if spec.method != "auto" else (
        "fold" if tests and folder else "scene" if tests else "time")
    if folder != (method == "fold"):
        raise ConfigError(
            f"dataset.path={str(path)!r} is a folder: it holds stored folds, read with "
            "dataset.split.method=fold and dataset.split.test_scene=<scene>" if folder else
            f"dataset.split.method=fold reads a folder of stored folds "
            f"(<scene>/{{train,val,test}}/); dataset.path={path!r} is not one")
    stored = fold_files(path, tests[0]) if method == "fold" else None
    # named by their scenes (two hotels: by their paths)
    files = read_recordings([f for f, _ in stored] if stored else path,
                            lambda p: read_frames(p, layout), name=scene_name)
    paths = [p for p, _, _ in files]
    names = [n for _, n, _ in files]
    length = int(obs_len) + int(pred_len)
    role = [part for _, part in stored] if stored else ["time"] * len(paths)
    if method == "scene":
        for t in tests:
            if not any(_matches(str(t), str(p), n) for p, n in zip(paths, names, strict=True)):
                raise ConfigError(f"dataset.split.test_scene={t!r} matches none of the scenes "
                                  f"of dataset.path ({', '.join(names)})")
        role = ["test" if any(_matches(str(t), str(p), n) for t in tests) else "train"
                for p, n in zip(paths, names, strict=True)]
        if "train" not in role:
            raise ConfigError(f"dataset.split.test_scene={spec.test_scene!r} matches every "
                              "file of dataset.path: none is left to train on")
    info: dict = {"source": [str(p) for p in paths], "n_steps": length, "t_obs": int(obs_len),
                  "obs_len": int(obs_len), "pred_len": int(pred_len),
                  "min_peds": int(min_peds), "time_base": "fixed_rate", "dt": 1.0 / fps,
                  "split": method, "test_scene": [n for n, r in zip(names, role, strict=True)
                                                  if r == "test"] or None,
                  "fold": str(tests[0]) if method == "fold" else None,
                  "test_fraction": spec.test_fraction if method == "time" else None,
                  "val_fraction": None if method == "fold" else spec.val_fraction,
                  "files": [], "steps": []}
    parts: dict[str, list] = {"train": [], "val": [], "test": []}
    n_read = n_any = n_rule = n_straddle = 0
    kept_points = []
    # constant velocity's (ADE, FDE) of each kept window, once: per file, split and in all
    errors: dict[str, list] = {part: [] for part in (*parts, "every")}
    for (p, name, frames), r in zip(files, role, strict=True):
        win = cut_windows(frames, length, frame_step)
        n_read += len(frames.tracks)
        keep = win.sizes >= int(min_peds)
        n_any += len(win)
        n_rule += int(keep.sum())
        ade, fde = constant_velocity_errors(win.points[keep], int(obs_len)) if keep.any() \
            else (np.zeros(0), np.zeros(0))
        entry = {"name": name, "path": str(p), "layout": frames.layout,
                 "frame_step": win.frame_step, "frames": [frames.first_frame,
                                                          frames.last_frame],
                 "n_frames": frames.n_frames, "n_pedestrians": len(frames.tracks),
                 "n_rows": frames.n_rows, "role": r,
                 "windows": {"every": win.counts(1), "min_peds": win.counts(int(min_peds))},
                 "constant_velocity": error_summary(ade, fde)}
        info["files"].append(entry)
        _log_file(entry, int(min_peds), length)
        where = np.full(len(win), r) if r == "test" or method == "fold" else time_parts(
            win.starts, win.ends, frames.first_frame, frames.last_frame, spec.val_fraction,
            spec.test_fraction if r == "time" else 0.0)
        errors["every"].append(np.stack([ade, fde], axis=1))
        for j, i in enumerate(np.flatnonzero(keep)):
            part = str(where[i])
            if not part:
                n_straddle += 1
                continue
            errors[part].append(np.array([[ade[j], fde[j]]]))
            ped = f"{name}/{win.peds[i]}"
            parts[part].append((win.points[i], f"{ped}@{_frame_text(win.starts[i])}", ped,
                                len(info["files"]) - 1))
        kept_points.append(win.points[keep])
    if n_rule == 0:
        raise DataError(
            f"no window of {length} frames holds {min_peds} pedestrian(s) annotated in every "
            f"frame ({n_any} pedestrian-windows without the rule) in "
            f"{', '.join(map(str, paths))}: lower dataset.min_peds, obs_len or pred_len, "
            "or check dataset.frame_step")
    info["n_read"] = n_read
    info["windows"] = {"every": n_any, "min_peds": n_rule}
    summary = {part: error_summary(*np.concatenate(e).T) for part, e in errors.items() if e}
    info["parts"] = {part: {"pedestrian_windows": len(rows), "constant_velocity": summary[part]}
                     for part, rows in parts.items() if rows}
    every = np.concatenate(kept_points)
    info["constant_velocity"] = summary["every"]
    info["steps"].append(record(
        "min_peds", n_any - n_rule, n_any,
        f"pedestrian-windows in windows of fewer than {min_peds} fully annotated pedestrians"))
    info["steps"].append(record(
        f"split_{method}", n_straddle, n_rule,
        "pedestrian-windows straddling a train / validation / test boundary in time"))
    for part in ("train", "test"):
        if not parts[part]:
            raise DataError(
                f"the {part} split holds no window ({n_rule} pedestrian-windows in all, "
                f"split.method={method}): " + (
                    "give dataset.split.test_scene a scene with windows"
                    if method == "scene" and part == "test" else
                    "lower dataset.split.test_fraction / val_fraction or add recordings"))
    if scene is None:
        scene_obj = _no_obstacles(every, "+".join(names))
    else:
        scene_obj = load_scene(scene)
        if method in ("scene", "fold"):
            log.warning("dataset.scene=%s labels the windows of every file, the training "
                        "scenes' too: under leave-one-scene-out its obstacles are the test "
                        "scene's alone", scene)
    sets = {name: _window_set(rows, scene_obj, length, fps) for name, rows in parts.items()}
    train, val = sets["train"], sets["val"]
    if not len(val):
        log.warning("validation set is empty (val_fraction=%s): choices that need "
                    "validation data fall back to internal holdouts of the training set",
                    spec.val_fraction)
    info["n_val"] = len(val)
    info["classes"] = class_table([w for s in sets.values() for w in s.words])
    info["train_classes"] = class_table(train.words)
    info["val_classes"] = class_table(val.words)
    info["test_classes"] = class_table(sets["test"].words)
    _count_by_file(info, parts, sets, scene_obj)
    return DatasetSplits(train=train, val=val, test=sets["test"], info=info)


def _window_set(rows: list, scene: Scene, length: int, fps: float) -> TrajectorySet:
    if not rows:
        return TrajectorySet(np.zeros((0, length, 2)), [], scene, groups=[])
    X = np.stack([r[0] for r in rows])
    words = signatures(X, scene, on_collision="ignore")
    return TrajectorySet(X, words, scene, ids=[r[1] for r in rows],
                         durations=np.full(len(rows), (length - 1) / fps),
                         groups=[r[2] for r in rows])


def _count_by_file(info: dict, parts: dict, sets: dict, scene: Scene) -> None:
    """Each file's classes (``info["files"][k]["classes"]``, over its windows in a split)
    and the windows with a point inside an obstacle or a step through one: kept with the
    words their points give, counted (``n_collisions``, ``collisions``) and logged."""
    words: list[list] = [[] for _ in info["files"]]
    hits = []
    for name, rows in parts.items():
        for r, w in zip(rows, sets[name].words, strict=True):
            words[r[3]].append(w)
        if scene.n_obstacles and rows:
            bad = scene.collisions(sets[name].trajectories)
            hits += [rows[i][1] for i in np.flatnonzero(bad)]
    for entry, ws in zip(info["files"], words, strict=True):
        entry["classes"] = class_table(ws)
    info["n_collisions"] = len(hits)
    info["collisions"] = hits
    if hits:
        log.warning("%d pedestrian-windows have a point inside an obstacle or a step through "
                    "one (%s%s): kept, with the words their points give", len(hits),
                    ", ".join(hits[:5]), ", ..." if len(hits) > 5 else "")


def _log_file(entry: dict, min_peds: int, length: int) -> None:
    every, rule, cv = entry["windows"]["every"], entry["windows"]["min_peds"], \
        entry["constant_velocity"]
    text = "no window" if cv["n"] == 0 else (
        f"constant velocity ADE mean {cv['ade_mean']:.3f} / median {cv['ade_median']:.3f} m, "
        f"FDE mean {cv['fde_mean']:.3f} / median {cv['fde_median']:.3f} m")
    log.info("%s (%s layout, frame step %g, %d pedestrians): %d pedestrian-windows of %d "
             "frames in %d windows with >= %d pedestrians (%d in %d without the rule); %s",
             entry["name"], entry["layout"], entry["frame_step"], entry["n_pedestrians"],
             rule["pedestrian_windows"], length, rule["windows"], min_peds,
             every["pedestrian_windows"], every["windows"], text)
