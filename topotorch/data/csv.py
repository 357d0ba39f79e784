"""Bring your own recordings: a CSV of (time, agent id, x, y) rows plus any scene YAML.

Rows may come in any order (they are grouped by agent and sorted by time); a header is
detected or stated; columns are chosen by name (with a header) or by index; the
delimiter is sniffed unless given. Errors name the file and line.
"""

from __future__ import annotations

import csv as _csv
import io
import logging
import os
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np

from topotorch.data.filters import default_steps, filter_settings
from topotorch.data.from_tracks import build_dataset, load_scene
from topotorch.data.splits import SplitSpec, as_split
from topotorch.data.trajectories import SPAN_OVERFLOW, DatasetSplits, Track, span_overflows
from topotorch.errors import ConfigError, DataError
from topotorch.topology.scene import Scene

__all__ = ["make_csv_dataset", "read_csv_tracks", "read_recordings", "read_text_file"]

log = logging.getLogger(__name__)

Column = int | str
PathLike = str | os.PathLike
T = TypeVar("T")

# lines end at \n, \r\n or \r only: str.splitlines would also split at U+2028, U+0085,
# form feeds and more, which may be part of an id
_LINE_END = re.compile(r"\r\n|\r|\n")
# fields of a whitespace-separated file: ASCII blanks (as numpy's parser), not U+2028
_BLANKS = re.compile(r"[ \t\f\v]+")
# a number as numpy's parser reads one: Python's float also takes "100_25" (10025) and
# digits of other scripts, which the line-by-line path must refuse as the fast one does
_NUMBER = re.compile(r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:e[+-]?\d+)?|inf|infinity|nan)",
                     re.IGNORECASE | re.ASCII)


def read_text_file(path: Path) -> str:
    """The text of a recording or obstacle file; a DataError naming it if it cannot be
    read or is no text. utf-8-sig: a byte-order mark is not part of the first field."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except OSError as err:
        raise DataError(f"{path}: cannot read ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise DataError(f"{path}: not a text file ({err.reason} at byte {err.start})") from None


def _lines(text: str) -> list[str]:
    """The lines of ``text``, split at \n, \r\n and \r alone (no final empty line)."""
    lines = _LINE_END.split(text)
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def _sniff(sample: str) -> str | None:
    """The delimiter of ``sample``: the first of , ; tab | that the first line contains
    and most lines share the count of, or None for runs of whitespace."""
    lines = [ln for ln in _lines(sample) if ln.strip()][:20]
    for d in (",", ";", "\t", "|"):
        n = lines[0].count(d)
        if n > 0 and sum(ln.count(d) == n for ln in lines) * 2 >= len(lines):
            return d
    return None


def _split(line: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return [f for f in _BLANKS.split(line) if f]
    return [f.strip() for f in next(_csv.reader([line], delimiter=delimiter))]


def check_scale(scale, key: str = "scale") -> None:
    """ConfigError naming ``key`` unless ``scale`` (metres per unit of x and y) is a finite
    number > 0: zero or a negative scale would collapse or mirror the recording."""
    ok = isinstance(scale, (int, float, np.integer, np.floating)) and not isinstance(scale, bool)
    if not ok or not (np.isfinite(scale) and scale > 0):
        raise ConfigError(f"{key} (metres per unit of x and y) must be a finite number > 0, "
                          f"got {scale!r}")


def _number(text: str) -> float:
    """``float(text)`` for the numbers numpy's parser reads; ValueError for any other text."""
    if not _NUMBER.fullmatch(text.strip()):
        raise ValueError(f"not a number: {text!r}")
    return float(text)


def _is_number(text: str) -> bool:
    try:
        _number(text)
    except ValueError:
        return False
    return True


def read_csv_tracks(
    path: str | os.PathLike,
    *,
    time: Column = 0,
    agent: Column = 1,
    x: Column = 2,
    y: Column = 3,
    delimiter: str | None = "auto",
    header: bool | None = None,
    scale: float = 1.0,
    id_prefix: str = "",
    fast: bool = True,
    key_prefix: str = "",
) -> list[Track]:
    """Tracks from a CSV: one row per observation, ``scale`` times x, y in metres.

    A clean file (no blank or comment lines, no quotes) is parsed vectorised; anything
    else, or ``fast=False``, line by line, which names the file and line of the first
    bad row. Both give the same tracks.

    ``time``/``agent``/``x``/``y`` are column indices (from 0) or header names;
    ``delimiter="auto"`` sniffs it (None: whitespace); ``header=None`` detects one (the
    first line has a non-numeric time, x or y). An agent's rows must have distinct times.
    Tracks come sorted by first time; ids are ``id_prefix + agent``. ``key_prefix`` is
    put before the column keys in messages (``"dataset."``: the config's keys).
    """
    check_scale(scale)
    path = Path(path)
    text = read_text_file(path)
    lines = _lines(text)
    first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if first is None:
        raise DataError(f"{path}: empty file (expected time, agent, x, y rows)")
    if delimiter == "auto":
        delimiter = _sniff("\n".join(lines[first : first + 20]))
    names = _split(lines[first], delimiter)
    for what, c in (("time", time), ("agent", agent), ("x", x), ("y", y)):
        # a negative index would count from the end (x=-1: the y column of four)
        if not isinstance(c, str) and not 0 <= c < len(names):
            raise DataError(
                f"{path}:{first + 1}: column {key_prefix}{what}={c!r} is out of range: the "
                f"file has {len(names)} columns (indices 0 to {len(names) - 1}, delimiter "
                f"{delimiter!r}); give an index in that range or a header name"
            )
    by_name = any(isinstance(c, str) for c in (time, agent, x, y))
    if header is None:
        header = by_name or not all(
            _is_number(names[c]) for c in (time, x, y) if isinstance(c, int) and c < len(names)
        )
    cols = []
    for what, c in (("time", time), ("agent", agent), ("x", x), ("y", y)):
        if isinstance(c, str):
            if not header:
                raise DataError(f"{path}: column {what}={c!r} given by name but no header")
            if c not in names:
                raise DataError(f"{path}:{first + 1}: no column {c!r} for {what} in header {names}")
            c = names.index(c)
        cols.append(int(c))
    start = first + 1 if header else first
    parsed = _parse_fast(text, lines, start, delimiter, cols) if fast else None
    if parsed is None:  # the line-numbered path: finds and names the first bad line
        parsed = _parse_rows(path, lines, start, delimiter, cols)
    times, xs, ys, agents, rows = parsed
    if not len(times):
        raise DataError(f"{path}: no data rows")
    with np.errstate(over="ignore"):
        points = np.stack([np.asarray(xs, dtype=np.float64),
                           np.asarray(ys, dtype=np.float64)], -1) * scale
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise DataError(f"{path}:{rows[bad[0]]}: x, y times scale={scale:g} is not finite")
    return _group(np.asarray(times, dtype=np.float64), points, agents, np.asarray(rows), path,
                  id_prefix)


def _parse_rows(path, lines, start, delimiter, cols):
    """(times, xs, ys, agents, line numbers) line by line; a bad line is a DataError naming it."""
    t_col, a_col, x_col, y_col = cols
    need = max(cols) + 1
    times, xs, ys, agents, rows = [], [], [], [], []
    for lineno in range(start, len(lines)):
        line = lines[lineno]
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        f = _split(line, delimiter)
        if len(f) < need:
            raise DataError(
                f"{path}:{lineno + 1}: {len(f)} fields, expected at least {need} "
                f"(delimiter {delimiter!r})"
            )
        try:
            tv, xv, yv = _number(f[t_col]), _number(f[x_col]), _number(f[y_col])
        except ValueError:
            bad = next(f[c] for c in (t_col, x_col, y_col) if not _is_number(f[c]))
            raise DataError(f"{path}:{lineno + 1}: expected a number, got {bad!r}") from None
        if not np.isfinite([tv, xv, yv]).all():
            raise DataError(f"{path}:{lineno + 1}: time, x and y must be finite")
        times.append(tv)
        xs.append(xv)
        ys.append(yv)
        agents.append(f[a_col])
        rows.append(lineno + 1)
    return times, xs, ys, agents, rows


def _parse_fast(text, lines, start, delimiter, cols):
    """The same as :func:`_parse_rows` for a clean file, vectorised: numpy's C parser for
    the numbers, the agent ids kept as text (as int64 when every id is written as a
    canonical integer, "12" but not "012", "+12" or "12.0"; otherwise by one regular
    expression). None when the file has blank or comment lines, quotes, carriage
    returns, or anything the parser refuses, so that the line-numbered path reads it
    (and names the first bad line)."""
    if "\r" in text or '"' in text or "#" in text:
        return None
    offset = 0
    for _ in range(start):  # the lines before the data: a header, leading blank lines
        offset = text.find("\n", offset) + 1
        if offset == 0:  # no line after the header: nothing for the fast path
            return None
    body = text[offset:]
    if not body.strip() or "\n\n" in body.rstrip("\n"):
        return None
    t_col, a_col, x_col, y_col = cols
    n = len(lines) - start
    agents = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # e.g. "input contained no data"
            try:
                num = np.loadtxt(io.StringIO(body), delimiter=delimiter,
                                 usecols=(t_col, a_col, x_col, y_col), dtype=np.float64,
                                 ndmin=2, comments=None)
                if len(num) == n and delimiter is not None \
                        and _canonical_integers(body, delimiter, a_col, num[:, 1]):
                    agents = num[:, 1].astype(np.int64)
                num = num[:, [0, 2, 3]]
            except ValueError:  # ids that are not numbers: read the numbers alone
                num = np.loadtxt(io.StringIO(body), delimiter=delimiter,
                                 usecols=(t_col, x_col, y_col), dtype=np.float64, ndmin=2,
                                 comments=None)
    except (ValueError, IndexError, UserWarning):
        return None
    if num.shape != (n, 3) or not np.isfinite(num).all():
        return None
    if agents is None:
        agents = _field(delimiter, a_col).findall(body)
        if len(agents) != n:
            return None
    rows = np.arange(start + 1, start + n + 1)
    return num[:, 0], num[:, 1], num[:, 2], agents, rows


def _field(delimiter, k: int) -> re.Pattern:
    """A regular expression whose group is field ``k`` of each line."""
    if delimiter is None:
        return re.compile(r"^\s*(?:\S+\s+){" + str(k) + r"}(\S+)", re.MULTILINE)
    d = re.escape(delimiter)
    return re.compile(r"^(?:[^" + d + r"\n]*" + d + "){" + str(k) + r"}([^" + d + r"\n]*)",
                      re.MULTILINE)


def _canonical_integers(body: str, delimiter: str, k: int, values: np.ndarray) -> bool:
    """Whether field ``k`` of every line is written as its value's canonical integer text
    (digits, an optional leading minus, no leading zero), so that reading the ids as
    int64 loses nothing of their text. Vectorised over the bytes of ``body``."""
    if len(delimiter) != 1 or not ((np.abs(values) < 2**53).all()
                                   and (values == np.round(values)).all()):
        return False
    raw = body.encode()
    if len(raw) != len(body):  # not ASCII: let the regular expression read the ids
        return False
    b = np.frombuffer(raw, dtype=np.uint8)
    ends = np.flatnonzero(b == 10)
    if not len(ends) or ends[-1] != len(b) - 1:
        ends = np.r_[ends, len(b)]
    starts = np.r_[0, ends[:-1] + 1]
    if len(starts) != len(values):
        return False
    delims = np.flatnonzero(b == ord(delimiter))
    first = np.searchsorted(delims, starts)  # index of each line's first delimiter
    if k:
        if (first + k > len(delims)).any():
            return False
        lo = delims[np.minimum(first + k - 1, len(delims) - 1)] + 1
    else:
        lo = starts
    nxt = first + k
    hi = np.where(nxt < len(delims), delims[np.minimum(nxt, len(delims) - 1)], len(b))
    hi = np.minimum(hi, ends)  # the field ends at the delimiter or the line's end
    if k and (lo > ends).any():
        return False
    width = hi - lo
    v = values.astype(np.int64)
    digits = np.where(v == 0, 1, np.floor(np.log10(np.maximum(np.abs(v), 1))).astype(np.int64)
                      + 1) + (v < 0)
    if not np.array_equal(width, digits):
        return False
    # the same width as the canonical text, yet another text: only an exponent of
    # exactly 2 ("1e2" for 100, "12e2" for 1200) can do that; reject any
    long = width >= 3
    return not np.isin(b[hi[long] - 2], (ord("e"), ord("E"))).any()


def _group(times, points, agents, rows, path, id_prefix) -> list[Track]:
    # ids are text, as written: "1", "01" and "1.0" are three agents (a recording's ids
    # may be zero-padded codes; merging them would join different people's tracks).
    # ``agents`` is that text per row, or (a clean file's fast path) int64 ids whose
    # text is their canonical decimal form.
    if isinstance(agents, np.ndarray) and agents.dtype.kind == "i":
        uniq, inv = np.unique(agents, return_inverse=True)
        labels = [str(int(u)) for u in uniq]
    else:
        uniq, inv = np.unique(np.array([a.strip() for a in agents], dtype=object),
                              return_inverse=True)
        labels = [str(u) for u in uniq]
    inv = inv.reshape(-1)
    order = np.lexsort((times, inv))
    inv_s, t_s = inv[order], times[order]
    dup = np.flatnonzero((np.diff(inv_s) == 0) & (np.diff(t_s) <= 0))
    if len(dup):
        a, b = order[dup[0]], order[dup[0] + 1]
        raise DataError(
            f"{path}:{rows[b]}: agent {labels[inv[b]]!r} has two rows at time {times[b]:g} "
            f"(the other on line {rows[a]})"
        )
    bounds = np.flatnonzero(np.diff(inv_s)) + 1
    _check_time_spans(t_s, order, np.r_[0, bounds], np.r_[bounds, len(order)] - 1, times,
                      rows, inv, labels, path)
    # rows of one agent not already in time order are sorted: say so, it may hide a mix-up
    by_agent = np.argsort(inv, kind="stable")  # each agent's rows in file order
    inv_f, t_f = inv[by_agent], times[by_agent]
    unsorted = np.unique(inv_f[:-1][(np.diff(inv_f) == 0) & (np.diff(t_f) < 0)])
    if len(unsorted):
        log.info(
            "%s: sorted the rows of %d agent(s) by time (first: %r)",
            path, len(unsorted), labels[unsorted[0]],
        )
    tracks = []
    for idx in np.split(order, bounds):
        tracks.append(
            Track(
                id=f"{id_prefix}{labels[inv[idx[0]]]}",
                times=times[idx],
                points=points[idx],
                source=f"{path}:{rows[idx[0]]}",
            )
        )
    tracks.sort(key=lambda t: (t.times[0], t.id))
    log.info("read %d tracks (%d rows) from %s", len(tracks), len(times), path)
    return tracks


def _check_time_spans(t_s, order, firsts, lasts, times, rows, inv, labels, path) -> None:
    """DataError naming the file, line and agent of the first track whose time span
    overflows (from -1e308 s to 1e308 s: finite times, an infinite difference), which
    resampling would turn into NaN points."""
    bad = np.flatnonzero(span_overflows(t_s[firsts], t_s[lasts]))
    if len(bad):
        a, b = order[firsts[bad[0]]], order[lasts[bad[0]]]
        raise DataError(
            f"{path}:{rows[b]}: agent {labels[inv[b]]!r} runs from time {times[a]:g} (line "
            f"{rows[a]}) to {times[b]:g}, {SPAN_OVERFLOW}"
        )


def _stem(path: PathLike) -> str:
    return Path(path).stem


def read_recordings(path: PathLike | Sequence[PathLike], read: Callable[[PathLike], T],
                    name: Callable[[PathLike], str] = _stem) -> list[tuple[PathLike, str, T]]:
    """Read each file of a recording given as one path or a sequence of them.

    Parameters
    ----------
    path : path-like or sequence of path-like
        One file, or several (read in order).
    read : callable
        ``read(file)``: what one file holds (its tracks, its frames).
    name : callable, default=the file's stem
        ``name(file)``: the file's name in ids and reports; where two files share one,
        each is named by its path without the suffix instead, from the folder the files
        share (``day1/tracks`` and ``day2/tracks``).

    Returns
    -------
    list of (file, name, read(file))
        One entry per file, in order.

    Raises
    ------
    ConfigError
        ``path`` names no file.
    """
    paths = [path] if isinstance(path, (str, os.PathLike)) else list(path)
    if not paths:
        raise ConfigError("dataset.path names no file")
    names = [name(p) for p in paths]
    if len(set(names)) != len(names):
        bare = [str(Path(p).with_suffix("")) for p in paths]
        try:
            shared = os.path.commonpath([os.path.dirname(b) or "." for b in bare])
        except ValueError:  # absolute and relative paths mixed
            shared = None
        names = bare if shared is None else [os.path.relpath(b, shared or ".") for b in bare]
    return [(p, n, read(p)) for p, n in zip(paths, names, strict=True)]


def make_csv_dataset(
    path: str | os.PathLike | Sequence[str | os.PathLike],
    scene: Scene | str | os.PathLike,
    *,
    time: Column = 0,
    agent: Column = 1,
    x: Column = 2,
    y: Column = 3,
    delimiter: str | None = "auto",
    header: bool | None = None,
    scale: float = 1.0,
    n_steps: int = 100,
    time_base: str = "normalized",
    dt: float = 0.4,
    crop: str | None = "longest_run",
    max_gap: float | None = None,
    filters: str = "scene",
    boundary_eps: float | str | None = "auto",
    min_displacement: float | str | None = "auto",
    min_path_length: float | str | None = "auto",
    monotone: bool | float | str = "auto",
    avoid_obstacles: bool = False,
    drop_empty: bool = False,
    split: SplitSpec | str | Mapping = SplitSpec(),
    seed: int = 0,
) -> DatasetSplits:
    """A CSV file (or several: ids get the file's name as prefix, see
    :func:`read_recordings`) and a scene, through the filters of the ``filters`` preset
    (:func:`~topotorch.data.filters.filter_settings`: ``"scene"``, the default, assumes
    nothing about where tracks start and end and scales the minimum lengths to the
    region; ``"paper"`` is the paper's ATC filters; a threshold given instead of
    ``"auto"`` wins, None switches a filter off), resampled, labelled and split by
    ``split`` (:class:`~topotorch.data.splits.SplitSpec`; by default the random split
    holds out ``test_fraction`` = 0.2 of the tracks and the rest trains, less the
    validation set carved out of it)."""
    spec = as_split(split, SplitSpec())
    check_scale(scale, "dataset.scale")
    scene_obj = load_scene(scene)
    files = read_recordings(path, lambda p: read_csv_tracks(
        p, time=time, agent=agent, x=x, y=y, delimiter=delimiter, header=header,
        scale=scale, key_prefix="dataset."))
    many = len(files) > 1
    tracks = [Track(f"{name}/{t.id}", t.times, t.points, t.source) if many else t
              for _, name, read in files for t in read]
    return dataset_from_tracks(
        tracks, scene_obj, [str(p) for p, _, _ in files], filters=filters, crop=crop,
        max_gap=max_gap, boundary_eps=boundary_eps, min_displacement=min_displacement,
        min_path_length=min_path_length, monotone=monotone, avoid_obstacles=avoid_obstacles,
        n_steps=n_steps, time_base=time_base, dt=dt, drop_empty=drop_empty, split=spec,
        seed=seed,
    )


def dataset_from_tracks(tracks: list[Track], scene: Scene, sources: list[str], *,
                        filters: str = "scene", crop="longest_run", max_gap=None,
                        boundary_eps="auto", min_displacement="auto", min_path_length="auto",
                        monotone="auto", avoid_obstacles: bool = False,
                        **build) -> DatasetSplits:
    """Raw tracks of a recording through a filter preset (with any given thresholds), then
    resampled, labelled and split by :func:`~topotorch.data.from_tracks.build_dataset`
    (``build``: its keyword arguments)."""
    chosen = filter_settings(scene, filters, boundary_eps=boundary_eps,
                             min_displacement=min_displacement,
                             min_path_length=min_path_length, monotone=monotone)
    steps = default_steps(scene, crop=crop, max_gap=max_gap,
                          avoid_obstacles=avoid_obstacles, **chosen)
    out = build_dataset(tracks, scene, steps, **build)
    out.info["source"] = sources
    out.info["filters"] = {"preset": filters, **chosen}
    return out

