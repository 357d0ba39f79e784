"""Grand Central Station concourse pedestrians (OpenTraj layout).

The root holds ``Annotation/NNNNNN.txt`` (one pedestrian per file, whitespace-separated
numbers read as ``(x_px, y_px, frame)`` triplets on a 1920x1080 image, 25 fps) and
``H.json`` (``{"homog": 3x3}``, pixels to metres). Times are ``frame / 25`` seconds.

``H.json`` takes pixels in (row, column) = (y_px, x_px) order: so applied, walking speeds
are uniform over the image (median 1.3 to 1.5 m/s in each ninth of it) and the booth comes
out round; applied to (x_px, y_px) they range from 0.3 to 2.1 m/s, as no ground-plane
mapping would give. ``read_gc_annotations(..., homography_input="xy")`` gives the other.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from topotorch.data.filters import default_steps
from topotorch.data.from_tracks import build_dataset, load_scene
from topotorch.data.splits import PAPER_SPLIT, SplitSpec, as_split
from topotorch.data.trajectories import DatasetSplits, Track
from topotorch.errors import ConfigError, DataError
from topotorch.resources import config_dir
from topotorch.topology.scene import Scene

__all__ = [
    "FPS",
    "IMAGE_SIZE",
    "apply_homography",
    "default_gc_scene_path",
    "load_homography",
    "make_gc_dataset",
    "read_gc_annotations",
]

log = logging.getLogger(__name__)

FPS = 25.0
IMAGE_SIZE = (1920, 1080)  # width, height in pixels


def default_gc_scene_path() -> Path:
    """The packaged ``gc`` scene (``conf/scenes/gc.yaml``)."""
    return config_dir() / "scenes" / "gc.yaml"


def _line_of_token(raw: bytes, index: int) -> int:
    """1-based line number of the ``index``-th whitespace-separated token of ``raw``."""
    seen = 0
    for lineno, line in enumerate(raw.splitlines(), start=1):
        n = len(line.split())
        if seen + n > index:
            return lineno
        seen += n
    return max(1, len(raw.splitlines()))


def _parse_annotation(raw: bytes, source: str) -> np.ndarray:
    """Parse one annotation file into an (n, 3) float64 array, with located errors."""
    tokens = raw.split()
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        for i, tok in enumerate(tokens):
            try:
                float(tok)
            except ValueError:
                raise DataError(
                    f"{source}:{_line_of_token(raw, i)}: expected a number, got "
                    f"{tok.decode(errors='replace')!r}"
                ) from None
        raise  # pragma: no cover - float() and np.array disagree only on exotic input
    if len(values) == 0:
        raise DataError(f"{source}:1: empty annotation file (expected x y frame triplets)")
    if len(values) % 3:
        raise DataError(
            f"{source}:{_line_of_token(raw, len(values) - 1)}: {len(values)} numbers is not "
            "a multiple of 3 (expected x y frame triplets)"
        )
    bad = np.flatnonzero(~np.isfinite(values))
    if len(bad):
        raise DataError(
            f"{source}:{_line_of_token(raw, int(bad[0]))}: non-finite value "
            f"{tokens[bad[0]].decode(errors='replace')!r}"
        )
    rows = values.reshape(-1, 3)
    with np.errstate(over="ignore", invalid="ignore"):
        steps = np.diff(rows[:, 2])
        span = rows[-1, 2] - rows[0, 2]
    if not np.isfinite(span):
        raise DataError(
            f"{source}:{_line_of_token(raw, len(values) - 1)}: frames run from "
            f"{rows[0, 2]:g} to {rows[-1, 2]:g}, a span too large to compute (not finite)"
        )
    back = np.flatnonzero(steps <= 0)
    if len(back):
        j = int(back[0]) + 1
        raise DataError(
            f"{source}:{_line_of_token(raw, 3 * j + 2)}: frame {rows[j, 2]:g} does not "
            f"increase (previous frame {rows[j - 1, 2]:g})"
        )
    return rows


def load_homography(root: str | os.PathLike) -> np.ndarray:
    """The 3x3 pixel-to-metre homography of ``root/H.json`` (key ``homog``), checked."""
    path = Path(root) / "H.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError(f"{path}: no homography file (expected H.json)") from None
    except json.JSONDecodeError as err:
        raise DataError(f"{path}:{err.lineno}: not valid JSON ({err.msg})") from None
    if not isinstance(data, dict) or "homog" not in data:
        raise DataError(f"{path}: expected an object with key 'homog' (a 3x3 matrix)")
    try:
        H = np.asarray(data["homog"], dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"{path}: 'homog' is not a numeric 3x3 matrix") from None
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise DataError(f"{path}: 'homog' must be a finite 3x3 matrix, got shape {H.shape}")
    check_homography(H, IMAGE_SIZE[::-1], where=str(path))
    return H


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map (..., 2) points through ``H`` with the homogeneous division."""
    points = np.asarray(points, dtype=np.float64)
    w = points[..., 0] * H[2, 0] + points[..., 1] * H[2, 1] + H[2, 2]
    if np.any(np.abs(w) < 1e-12):
        raise DataError("homography maps a point to infinity (w = 0): it is behind the horizon")
    x = (points[..., 0] * H[0, 0] + points[..., 1] * H[0, 1] + H[0, 2]) / w
    y = (points[..., 0] * H[1, 0] + points[..., 1] * H[1, 1] + H[1, 2]) / w
    return np.stack([x, y], axis=-1)


def check_homography(H: np.ndarray, image_size: Sequence[int], where: str = "homography") -> None:
    """Check that ``H`` maps the image sensibly: the horizon stays outside the image and
    the image becomes a convex quadrilateral of plausible size (0.5 m to 10 km a side).

    ``image_size`` is the extent of the first and second input coordinates.
    """
    width, height = image_size
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], dtype=np.float64)
    w = corners @ H[2, :2] + H[2, 2]
    if not (np.all(w > 0) or np.all(w < 0)):
        raise DataError(f"{where}: the horizon (w = 0) crosses the {width}x{height} image")
    quad = apply_homography(H, corners)
    edges = np.roll(quad, -1, axis=0) - quad
    sides = np.linalg.norm(edges, axis=1)
    if np.any(sides < 0.5) or np.any(sides > 1e4):
        raise DataError(
            f"{where}: image sides map to {np.round(sides, 2).tolist()} m, not a plausible scene"
        )
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(
        edges, -1, axis=0
    )[:, 0]
    if not (np.all(turns > 0) or np.all(turns < 0)):
        raise DataError(f"{where}: the image maps to a non-convex quadrilateral")


def check_limit(limit, key: str = "limit") -> None:
    """ConfigError naming ``key`` unless ``limit`` (how many annotation files to read) is
    null or an integer >= 1 (a slice would read all but the last files for a negative one)."""
    if limit is None:
        return
    if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
        raise ConfigError(f"{key} (how many annotation files to read) must be null (all) or an "
                          f"integer >= 1, got {limit!r}")


def read_gc_annotations(
    root: str | os.PathLike,
    *,
    limit: int | None = None,
    homography: np.ndarray | None = None,
    homography_input: str = "yx",
) -> list[Track]:
    """Read ``root/Annotation/*.txt`` into tracks in metres (sorted by file name).

    ``limit`` reads only the first files (for quick looks and tests); ``homography``
    overrides ``root/H.json``; ``homography_input`` is the pixel order it takes ("yx":
    row, column, right for ``H.json``; "xy"). Times are ``frame / 25`` s.
    """
    if homography_input not in ("yx", "xy"):
        raise ConfigError(f"homography_input must be 'yx' or 'xy', got {homography_input!r}")
    check_limit(limit)
    cols = [1, 0] if homography_input == "yx" else [0, 1]
    root = Path(root)
    folder = root / "Annotation"
    if not folder.is_dir():
        raise DataError(
            f"{folder}: no Annotation folder (expected the Grand Central dataset root)"
        )
    if homography is None:
        H = load_homography(root)
    else:
        H = np.asarray(homography, dtype=np.float64)
        check_homography(H, IMAGE_SIZE if homography_input == "xy" else IMAGE_SIZE[::-1])
    names = sorted(n for n in os.listdir(folder) if n.endswith(".txt"))
    if limit is not None:
        names = names[:limit]
    if not names:
        raise DataError(f"{folder}: no .txt annotation files")
    tracks = []
    for name in names:
        path = folder / name
        try:
            with open(path, "rb") as fh:
                raw = fh.read()
        except OSError as err:
            raise DataError(f"{path}: cannot read ({err.strerror})") from None
        rows = _parse_annotation(raw, str(path))
        tracks.append(
            Track(
                id=name[:-4],
                times=rows[:, 2] / FPS,
                points=apply_homography(H, rows[:, cols]),
                source=str(path),
            )
        )
    log.info("read %d Grand Central tracks from %s", len(tracks), folder)
    return tracks


def make_gc_dataset(
    root: str | os.PathLike,
    scene: str | os.PathLike | Scene | None = None,
    *,
    n_steps: int = 100,
    time_base: str = "normalized",
    dt: float = 0.8,
    crop: str = "longest_run",
    max_gap: float | None = None,
    boundary_eps: float = 2.5,
    min_displacement: float = 10.0,
    min_path_length: float = 10.0,
    monotone: bool = False,
    drop_empty: bool = False,
    split: SplitSpec | str | Mapping = PAPER_SPLIT,
    limit: int | None = None,
    seed: int = 0,
) -> DatasetSplits:
    """Grand Central tracks, filtered as in the paper, resampled, labelled, and split.

    Defaults (metres, seconds) fit the concourse: tracks are cropped to the walkable
    region (their longest run inside it); annotation gaps are kept (``max_gap`` drops
    tracks with a longer one: across the gaps people stand still, median 0.01 m/s);
    start and end within ``boundary_eps`` = 2.5 m of the region boundary (annotations
    begin and end a median 1.5 m inside the outline, itself drawn on a 0.5 m grid);
    displacement and path length over 10 m (the paper's ATC values; the booth is about
    4.5 m across). With these, 7,023 of 12,684 tracks pass, enough for the paper's split
    (:data:`~topotorch.data.splits.PAPER_SPLIT`, the default ``split``; a
    :class:`~topotorch.data.splits.SplitSpec`, applied as for every dataset: the
    validation set is carved out of the training part after the split, so the test split
    does not depend on it). See :func:`topotorch.data.from_tracks.build_dataset` for the
    other arguments.
    ``info`` records the count removed by every step.
    """
    spec = as_split(split, PAPER_SPLIT)
    check_limit(limit, "dataset.limit")
    scene_obj = load_scene(scene if scene is not None else default_gc_scene_path())
    tracks = read_gc_annotations(root, limit=limit)
    steps = default_steps(
        scene_obj,
        crop=crop,
        max_gap=max_gap,
        boundary_eps=boundary_eps,
        min_displacement=min_displacement,
        min_path_length=min_path_length,
        monotone=monotone,
    )
    splits = build_dataset(
        tracks,
        scene_obj,
        steps,
        n_steps=n_steps,
        time_base=time_base,
        dt=dt,
        drop_empty=drop_empty,
        split=spec,
        seed=seed,
    )
    splits.info["source"] = str(Path(root))
    return splits

