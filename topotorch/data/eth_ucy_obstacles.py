"""The static obstacles of the ETH/UCY scenes, from their text files into a Scene.

The files (one a scene, tab or space separated, metres, the trajectories' world frame):

- ``l x1 y1 x2 y2 thickness``: a line segment;
- ``c x y r``: a circle of radius r;
- a line holding only ``-``: the lines after it are the scene's bounds (segments).

:func:`scene_from_obstacles` turns them into a :class:`~topotorch.topology.scene.Scene`:

- the bounds, chained end to end, must close: they are the region's boundary;
- a chain of segments that closes (the hotel's bench) is an obstacle polygon;
- a circle is an obstacle: the regular polygon of ``circle_vertices`` vertices
  circumscribed about it (it covers the whole circle, so a point in the circle is
  always in the obstacle), its reference point the centre;
- a chain that stays open (a wall, one segment or several) is not an obstacle: a wall
  running to the scene's edge splits no path into homotopy classes, and a Scene's
  obstacles are areas. Each is listed in :attr:`ObstacleScene.walls` with the distance
  of its ends from the edge, so that a free-standing one is seen.

The ``thickness`` field is read and reported, never used: the files do not say its unit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from topotorch.data.csv import read_text_file
from topotorch.errors import DataError, SceneError
from topotorch.topology.scene import Obstacle, Scene

__all__ = ["ObstacleScene", "Segment", "read_obstacle_file", "scene_from_obstacles"]

# segment ends closer than this (metres) are one vertex of a chain
JOIN_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Segment:
    """One ``l`` line: its ends (metres), thickness (as written) and line number."""

    start: tuple[float, float]
    end: tuple[float, float]
    thickness: float
    line: int


@dataclass(frozen=True)
class Circle:
    """One ``c`` line: centre and radius (metres) and line number."""

    centre: tuple[float, float]
    radius: float
    line: int


@dataclass
class ObstacleFile:
    """The parsed lines of one obstacle file: obstacles before ``-``, bounds after."""

    path: str
    segments: list[Segment] = field(default_factory=list)
    circles: list[Circle] = field(default_factory=list)
    bounds: list[Segment] = field(default_factory=list)


@dataclass
class ObstacleScene:
    """A converted file: the scene and what each line became, for the YAML's comments."""

    scene: Scene
    notes: list[str]
    walls: list[dict]


def _numbers(fields: list[str], path: str, lineno: int, what: str) -> list[float]:
    try:
        values = [float(f) for f in fields]
    except ValueError:
        raise DataError(f"{path}:{lineno}: {what} must be numbers, got {' '.join(fields)!r}"
                        ) from None
    if not np.isfinite(values).all():
        raise DataError(f"{path}:{lineno}: {what} must be finite, got {' '.join(fields)!r}")
    return values


def read_obstacle_file(path: str | os.PathLike) -> ObstacleFile:
    """Parse an obstacle file; a DataError naming the file and line of a bad line."""
    path = Path(path)
    text = read_text_file(path)
    out = ObstacleFile(str(path))
    in_bounds = False
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        kind = fields[0]
        if fields == ["-"]:
            if in_bounds:
                raise DataError(f"{path}:{lineno}: a second '-' line (one separates the "
                                "obstacles from the bounds)")
            in_bounds = True
        elif kind == "l":
            if len(fields) != 6:
                raise DataError(f"{path}:{lineno}: a segment has 5 numbers after 'l' "
                                f"(x1 y1 x2 y2 thickness), got {len(fields) - 1}")
            x1, y1, x2, y2, thick = _numbers(fields[1:], str(path), lineno, "a segment's fields")
            if (x1, y1) == (x2, y2):
                raise DataError(f"{path}:{lineno}: a segment of zero length at ({x1}, {y1})")
            seg = Segment((x1, y1), (x2, y2), thick, lineno)
            (out.bounds if in_bounds else out.segments).append(seg)
        elif kind == "c":
            if in_bounds:
                raise DataError(f"{path}:{lineno}: a circle among the bounds (after '-', "
                                "only 'l' segments)")
            if len(fields) != 4:
                raise DataError(f"{path}:{lineno}: a circle has 3 numbers after 'c' "
                                f"(x y r), got {len(fields) - 1}")
            x, y, r = _numbers(fields[1:], str(path), lineno, "a circle's fields")
            if not r > 0:
                raise DataError(f"{path}:{lineno}: a circle's radius must be > 0, got {r:g}")
            out.circles.append(Circle((x, y), r, lineno))
        else:
            raise DataError(f"{path}:{lineno}: expected a line 'l x1 y1 x2 y2 thickness', "
                            f"'c x y r' or '-', got {line.strip()[:60]!r}")
    if not out.bounds:
        raise DataError(f"{path}: no scene bounds (the 'l' lines after a '-' line)")
    return out


def chains(segments: list[Segment], tol: float = JOIN_TOLERANCE) -> list[dict]:
    """Segments joined end to end: ``{"vertices", "closed", "lines"}`` each, in file order.

    Two segments join where an end of one lies within ``tol`` of an end of the other and
    no third segment ends there (a fork leaves the chains apart).
    """
    ends = np.array([[s.start, s.end] for s in segments], dtype=np.float64).reshape(-1, 2)

    def partner(k: int) -> int | None:  # the one other segment's end at end k, if one
        near = [j for j in np.flatnonzero(np.hypot(*(ends - ends[k]).T) <= tol)
                if j // 2 != k // 2]
        return int(near[0]) if len(near) == 1 else None

    used = [False] * len(segments)
    out = []
    for first in range(len(segments)):
        if used[first]:
            continue
        used[first] = True
        verts, lines, closed = [ends[2 * first], ends[2 * first + 1]], [segments[first].line], False
        for backward in (False, True):
            at = 2 * first + (0 if backward else 1)
            while (j := partner(at)) is not None:
                if j // 2 == first:  # back at the first segment: the chain closes
                    closed = True
                    break
                if used[j // 2]:
                    break
                used[j // 2] = True
                at = j ^ 1  # walk on to the segment's other end
                if backward:
                    verts.insert(0, ends[at])
                    lines.insert(0, segments[j // 2].line)
                else:
                    verts.append(ends[at])
                    lines.append(segments[j // 2].line)
            if closed:
                verts.pop()  # the last end is the first vertex again
                break
        out.append({"vertices": np.array(verts), "closed": closed, "lines": lines})
    return out


def circle_polygon(centre, radius: float, n_vertices: int) -> np.ndarray:
    """The regular ``n_vertices``-gon circumscribed about a circle: its edges touch the
    circle at angles 0, 2 pi / n, ... (so at the axis points for n a multiple of 4)."""
    n = int(n_vertices)
    if n < 3:
        raise SceneError(f"a circle's polygon needs at least 3 vertices, got {n_vertices}")
    angles = (np.arange(n) + 0.5) * 2.0 * np.pi / n
    outer = radius / np.cos(np.pi / n)
    return np.asarray(centre, dtype=np.float64) + outer * np.stack(
        [np.cos(angles), np.sin(angles)], axis=-1)


def _fmt(p) -> str:
    return f"({p[0]:g}, {p[1]:g})"


def _lines_text(lines: list[int]) -> str:
    return f"line {lines[0]}" if len(lines) == 1 else "lines " + ", ".join(map(str, lines))


def scene_from_obstacles(
    path: str | os.PathLike,
    ray_direction=(0.0, 1.0),
    name: str = "",
    circle_vertices: int = 16,
    tol: float = JOIN_TOLERANCE,
) -> ObstacleScene:
    """The Scene of one obstacle file (see the module docstring).

    Obstacles are numbered in file order: the closed chains (by their first line), then
    the circles. Raises DataError for a bad line and SceneError when the bounds do not
    close or an obstacle leaves the region or overlaps another.
    """
    parsed = read_obstacle_file(path)
    where = str(path)
    bound_chains = chains(parsed.bounds, tol)
    if len(bound_chains) != 1 or not bound_chains[0]["closed"]:
        open_ends = [_lines_text(c["lines"]) for c in bound_chains if not c["closed"]]
        raise SceneError(f"{where}: the bounds ({_lines_text([s.line for s in parsed.bounds])}) "
                         f"do not join into one closed polygon ({len(bound_chains)} chains"
                         + (f"; open: {'; '.join(open_ends)}" if open_ends else "") + ")")
    boundary = bound_chains[0]["vertices"]
    notes = [f"bounds, {_lines_text(bound_chains[0]['lines'])}: the region boundary "
             f"({len(boundary)} vertices)"]
    obstacles: list[Obstacle] = []
    walls: list[dict] = []
    pieces = chains(parsed.segments, tol) if parsed.segments else []
    edge_segments = [(s.start, s.end) for s in parsed.bounds]
    for k, c in enumerate(pieces):
        v = c["vertices"]
        if c["closed"]:
            label = f"chain_line{c['lines'][0]}"
            try:
                obstacles.append(Obstacle(v, name=label))
            except SceneError as err:
                raise SceneError(f"{where}, {_lines_text(c['lines'])}: {err}") from None
            notes.append(f"{_lines_text(c['lines'])}: a closed chain of {len(c['lines'])} "
                         f"segments -> obstacle {len(obstacles)} '{label}', a polygon of "
                         f"{len(v)} vertices")
            continue
        others = [(s.start, s.end) for j, p in enumerate(pieces) if j != k
                  for s in parsed.segments if s.line in p["lines"]]
        gaps = [_distance_to_segments(v[i], edge_segments + others) for i in (0, -1)]
        thick = sorted({s.thickness for s in parsed.segments if s.line in c["lines"]})
        walls.append({"lines": c["lines"], "vertices": v, "end_gaps": gaps,
                      "thickness": thick})
        notes.append(f"{_lines_text(c['lines'])}: an open chain {' - '.join(map(_fmt, v))} "
                     f"(thickness {', '.join(f'{t:g}' for t in thick)}): a wall, not an "
                     f"obstacle; its ends lie {gaps[0]:.2f} m and {gaps[1]:.2f} m from the "
                     "bounds or another segment")
    for circle in parsed.circles:
        label = f"circle_line{circle.line}"
        poly = circle_polygon(circle.centre, circle.radius, circle_vertices)
        obstacles.append(Obstacle(poly, reference_point=circle.centre, name=label))
        notes.append(f"line {circle.line}: circle centre {_fmt(circle.centre)} radius "
                     f"{circle.radius:g} -> obstacle {len(obstacles)} '{label}', the "
                     f"circumscribed regular {circle_vertices}-gon (vertices "
                     f"{circle.radius / np.cos(np.pi / circle_vertices):.4f} m from the "
                     "centre), reference point the centre")
    scene = Scene(boundary=boundary, obstacles=obstacles, ray_direction=ray_direction,
                  name=name, source=where)
    return ObstacleScene(scene, notes, walls)


def _distance_to_segments(point, segments) -> float:
    """Distance from ``point`` to the nearest of ``segments`` [(a, b), ...], excluding
    those it is an end of (a wall's own ends)."""
    best = np.inf
    p = np.asarray(point, dtype=np.float64)
    for a, b in segments:
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
        best = min(best, float(np.hypot(*(p - (a + t * ab)))))
    return best


def scene_text(converted: ObstacleScene, header: list[str]) -> str:
    """The scene YAML with ``header`` and the conversion notes as comments on top."""
    import yaml

    lines = [f"# {h}" if h else "#" for h in header]
    lines += ["# what each line of the obstacle file became:"]
    lines += [f"#   {n}" for n in converted.notes]
    body = yaml.safe_dump(converted.scene.to_dict(), sort_keys=False,
                          default_flow_style=None, width=100)
    return "\n".join(lines) + "\n" + body

