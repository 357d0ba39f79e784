"""Scene: the walkable region, its static obstacles and their rays, with YAML I/O."""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from topotorch.errors import SceneError
from topotorch.topology import geometry as geo
from topotorch.topology.words import Word, alphabet

log = logging.getLogger(__name__)


@dataclass
class Obstacle:
    """A static obstacle: a simple polygon and the point its ray starts from.

    ``ray_direction``, when given, overrides the scene's direction for this
    obstacle's ray (so each ray can leave through open floor).
    """

    polygon: np.ndarray
    reference_point: np.ndarray | None = None
    name: str | None = None
    ray_direction: np.ndarray | None = None

    def __post_init__(self) -> None:
        label = f"obstacle {self.name!r}" if self.name else "obstacle"
        try:
            self.polygon = geo.as_polygon(self.polygon, label)
        except ValueError as err:
            raise SceneError(str(err)) from None
        if self.reference_point is None:
            # the centroid (about the bounding-box centre: symmetric shapes get their centre
            # exactly, so paths through it are not decided by rounding), or for a concave
            # shape whose centroid falls outside, a point well inside it
            self.reference_point = geo.interior_point(self.polygon)
        ref = _vector(self.reference_point, f"{label}: reference_point")
        if ref.shape != (2,) or not np.isfinite(ref).all():
            raise SceneError(f"{label}: reference_point must be two finite numbers, got {ref}")
        if not geo.contains(self.polygon, ref[None])[0]:
            raise SceneError(f"{label}: reference point {ref.tolist()} is not inside its polygon")
        self.reference_point = ref
        if self.ray_direction is not None:
            self.ray_direction = _unit(self.ray_direction, f"{label}: ray_direction")


def _vector(value, what: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SceneError(f"{what} must be two numbers, got {value!r}") from None


def _unit(direction, what: str) -> np.ndarray:
    d = _vector(direction, what)
    if d.shape != (2,) or not np.isfinite(d).all() or not np.abs(d).max() > 0:
        raise SceneError(f"{what} must be a non-zero 2-vector, got {d}")
    # scaled to a largest entry of 1 first: the length of [1.7e308, 1.7e308] overflows
    # (a zero ray) and that of [5e-324, 5e-324] rounds (not a unit vector)
    d = d / np.abs(d).max()
    return d / np.hypot(*d)


@dataclass
class Scene:
    """A planar region with obstacles; ray k leaves obstacle k's reference point.

    Rays point along ``ray_direction`` (a unit vector, default +y), unless an
    obstacle sets its own, and end where they first meet the region boundary.
    Crossing ray k with the ray pointing up from left to right appends letter
    ``+k``; obstacles are numbered from 1 in list order.
    """

    boundary: np.ndarray
    obstacles: list[Obstacle] = field(default_factory=list)
    ray_direction: tuple[float, float] | np.ndarray = (0.0, 1.0)
    name: str = ""
    source: str = ""  # file it was read from, for messages

    def __post_init__(self) -> None:
        where = f" ({self.source})" if self.source else ""
        try:
            self.boundary = geo.as_polygon(self.boundary, f"scene boundary{where}")
        except ValueError as err:
            raise SceneError(str(err)) from None
        self.obstacles = [
            o if isinstance(o, Obstacle) else Obstacle(**o) for o in self.obstacles
        ]
        named: dict[str, int] = {}
        for k, obs in enumerate(self.obstacles, start=1):
            if obs.name is not None and named.setdefault(str(obs.name), k) != k:
                raise SceneError(f"obstacles {named[str(obs.name)]} and {k} are both named "
                                 f"{obs.name!r}{where}: obstacle names must be unique")
        self.ray_direction = _unit(self.ray_direction, f"ray_direction{where}")
        dirs = [
            self.ray_direction if o.ray_direction is None else o.ray_direction
            for o in self.obstacles
        ]
        self.ray_directions = np.array(dirs, dtype=np.float64).reshape(-1, 2)
        for k, obs in enumerate(self.obstacles, start=1):
            if not geo.polygon_inside(obs.polygon, self.boundary):
                raise SceneError(
                    f"obstacle {k} ({obs.name or 'unnamed'}) is not inside the region{where}"
                )
        for i in range(len(self.obstacles)):
            for j in range(i + 1, len(self.obstacles)):
                a, b = self.obstacles[i].polygon, self.obstacles[j].polygon
                if geo.polygons_overlap(a, b):
                    raise SceneError(f"obstacles {i + 1} and {j + 1} overlap{where}: they "
                                     "share an area (touching, a shared edge, is allowed)")
                if geo.polygons_touch(a, b):
                    log.info("obstacles %d and %d touch%s: no path passes between them",
                             i + 1, j + 1, where)
        self.ray_lengths = np.array(
            [
                geo.ray_exit_length(o.reference_point, d, self.boundary)
                for o, d in zip(self.obstacles, self.ray_directions, strict=True)
            ]
        )
        for k, j in self.ray_conflicts():
            warnings.warn(
                f"the ray of obstacle {k} passes through obstacle {j}{where}: "
                "its letters then mix two obstacles; consider another ray_direction",
                stacklevel=2,
            )

    def ray_conflicts(self) -> list[tuple[int, int]]:
        """(k, j) for every ray k that passes through another obstacle j (numbered from 1)."""
        out = []
        for k, obs in enumerate(self.obstacles):
            for j, other in enumerate(self.obstacles):
                if j != k and geo.ray_hits_polygon(
                    obs.reference_point, self.ray_directions[k], self.ray_lengths[k],
                    other.polygon,
                ):
                    out.append((k + 1, j + 1))
        return out

    # --- derived quantities -------------------------------------------------
    @property
    def n_obstacles(self) -> int:
        return len(self.obstacles)

    @property
    def alphabet(self) -> Word:
        return alphabet(self.n_obstacles)

    @property
    def reference_points(self) -> np.ndarray:
        return np.array([o.reference_point for o in self.obstacles]).reshape(-1, 2)

    @property
    def ray_normal(self) -> np.ndarray:
        """Unit vector from the left of the scene's ray direction to its right."""
        d = self.ray_direction
        return np.array([d[1], -d[0]])

    @property
    def ray_normals(self) -> np.ndarray:
        """(n, 2) unit vectors from the left of each obstacle's ray to its right."""
        d = self.ray_directions
        return np.stack([d[:, 1], -d[:, 0]], axis=-1)

    def rays(self) -> np.ndarray:
        """(n, 2, 2) ray segments from each reference point to the boundary."""
        start = self.reference_points
        end = start + self.ray_lengths[:, None] * self.ray_directions
        return np.stack([start, end], axis=1)

    def in_region(self, points) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64)
        return geo.contains(self.boundary, pts).reshape(pts.shape[:-1])

    def in_obstacle(self, points) -> np.ndarray:
        """Boolean mask: the point lies inside some obstacle."""
        pts = np.asarray(points, dtype=np.float64)
        flat = pts.reshape(-1, 2)
        out = np.zeros(len(flat), dtype=bool)
        x, y = flat[:, 0], flat[:, 1]
        for obs in self.obstacles:
            lo, hi = obs.polygon.min(0), obs.polygon.max(0)
            cand = np.nonzero((x >= lo[0]) & (x <= hi[0]))[0]
            cand = cand[(y[cand] >= lo[1]) & (y[cand] <= hi[1])]
            if len(cand):
                out[cand] |= geo.contains(obs.polygon, flat[cand])
        return out.reshape(pts.shape[:-1])

    def collisions(self, trajectories) -> np.ndarray:
        """(N,) whether each of the (N, T, 2) trajectories has a point inside an obstacle
        or a step (the segment between consecutive points) that meets one's outline: a
        step can pass through an obstacle with both of its points outside it."""
        X = np.asarray(trajectories, dtype=np.float64)
        if X.ndim != 3 or X.shape[-1] != 2:
            raise ValueError(f"trajectories: expected shape (N, T, 2), got {X.shape}")
        out = self.in_obstacle(X).any(axis=1) if self.n_obstacles else np.zeros(len(X), bool)
        if X.shape[1] < 2 or not self.n_obstacles:
            return out
        p1, p2 = X[:, :-1].reshape(-1, 2), X[:, 1:].reshape(-1, 2)
        lo, hi = np.fmin(p1, p2), np.fmax(p1, p2)
        for obs in self.obstacles:
            box_lo, box_hi = obs.polygon.min(0), obs.polygon.max(0)
            near = np.flatnonzero(((lo <= box_hi) & (hi >= box_lo)).all(axis=1))
            if not len(near):
                continue
            a, b = geo.edges(obs.polygon)
            hit = geo.segments_intersect(p1[near], p2[near], a, b).any(axis=1)
            out[near[hit] // (X.shape[1] - 1)] = True
        return out

    def contains(self, points) -> np.ndarray:
        """Inside the region and outside every obstacle."""
        return self.in_region(points) & ~self.in_obstacle(points)

    def distance_to_boundary(self, points) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64)
        return geo.distance_to_polyline(pts.reshape(-1, 2), self.boundary).reshape(
            pts.shape[:-1]
        )

    # --- serialisation ------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "ray_direction": [float(v) for v in self.ray_direction],
            "boundary": self.boundary.tolist(),
            "obstacles": [_obstacle_dict(o) for o in self.obstacles],
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "") -> Scene:
        where = f" in {source}" if source else ""
        if not isinstance(data, dict):
            raise SceneError(f"a scene must be a mapping{where}, got {type(data).__name__}")
        unknown = set(data) - {"name", "ray_direction", "boundary", "obstacles"}
        if unknown:
            raise SceneError(f"unknown scene keys {sorted(unknown)}{where}")
        if "boundary" not in data:
            raise SceneError(f"missing key 'boundary'{where}: the region's polygon [[x, y], ...]")
        raw_obstacles = data.get("obstacles") or []
        if not isinstance(raw_obstacles, list):
            raise SceneError(
                f"'obstacles'{where} must be a list of obstacles, got {raw_obstacles!r}"
            )
        obstacles = []
        # an unnamed obstacle is named by its number, which must not be another one's name
        named = {str(o["name"]): k for k, o in enumerate(raw_obstacles, start=1)
                 if isinstance(o, dict) and o.get("name")}
        for k, o in enumerate(raw_obstacles, start=1):
            if not isinstance(o, dict) or "polygon" not in o:
                raise SceneError(f"obstacle {k}{where}: expected a mapping with key 'polygon'")
            extra = set(o) - {"name", "polygon", "reference_point", "ray_direction"}
            if extra:
                raise SceneError(f"obstacle {k}{where}: unknown keys {sorted(extra)}")
            name = str(o.get("name") or k)
            if not o.get("name") and named.get(name, k) != k:
                raise SceneError(
                    f"obstacle {named[name]}'s name {name!r} is the default name of obstacle "
                    f"{k}, which has none (unnamed obstacles are named by their number)"
                    f"{where}: name obstacle {k}, or rename obstacle {named[name]}")
            try:
                obstacles.append(
                    Obstacle(o["polygon"], o.get("reference_point"), name,
                             o.get("ray_direction"))
                )
            except SceneError as err:
                raise SceneError(f"{err}{where}") from None
        return cls(
            boundary=data["boundary"],
            obstacles=obstacles,
            ray_direction=data.get("ray_direction", (0.0, 1.0)),
            name=str(data.get("name") or ""),
            source=source,
        )

    @classmethod
    def from_yaml(cls, path: str | Path) -> Scene:
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as err:
            raise SceneError(f"cannot read scene file {path}: {err.strerror}") from None
        try:
            data = yaml.load(text, Loader=_SceneLoader)  # a SafeLoader, less aliases
        except _AliasError as err:
            raise SceneError(
                f"scene file {path}, line {err.line}: YAML aliases (*{err.anchor}) are not "
                "allowed in a scene file (nested ones expand a few bytes into billions of "
                "values): write the values out"
            ) from None
        except yaml.YAMLError as err:
            raise SceneError(f"scene file {path} is not valid YAML: {err}") from None
        return cls.from_dict(data, source=str(path))

    def to_yaml(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    def differences(self, other: Scene, atol: float = 1e-6) -> list[str]:
        """What differs geometrically from ``other`` (names ignored), in absolute metres:
        a point is the same within ``atol`` m whatever the coordinates' size (UTM-sized
        coordinates included); ray directions (unit vectors) within 1e-9."""
        out = []
        if self.n_obstacles != other.n_obstacles:
            return [f"{self.n_obstacles} obstacles vs {other.n_obstacles}"]

        def shift(a, b) -> float:
            return float(np.max(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)))

        if self.boundary.shape != other.boundary.shape:
            out.append(f"the region boundary has {len(self.boundary)} vertices vs "
                       f"{len(other.boundary)}")
        elif shift(self.boundary, other.boundary) > atol:
            out.append(f"the region boundary moved by {shift(self.boundary, other.boundary):.3g} m")
        for k, (a, b) in enumerate(zip(self.obstacles, other.obstacles, strict=True), start=1):
            if a.polygon.shape != b.polygon.shape:
                out.append(f"obstacle {k} has {len(a.polygon)} vertices vs {len(b.polygon)}")
            elif shift(a.polygon, b.polygon) > atol:
                out.append(f"obstacle {k} moved by {shift(a.polygon, b.polygon):.3g} m")
            elif shift(a.reference_point, b.reference_point) > atol:
                out.append(f"obstacle {k}'s reference point moved by "
                           f"{shift(a.reference_point, b.reference_point):.3g} m")
            if shift(self.ray_directions[k - 1], other.ray_directions[k - 1]) > 1e-9:
                out.append(f"the ray of obstacle {k} points along "
                           f"{np.round(self.ray_directions[k - 1], 4).tolist()} vs "
                           f"{np.round(other.ray_directions[k - 1], 4).tolist()}")
        return out

    def same_as(self, other: Scene, atol: float = 1e-6) -> bool:
        """Geometric equality within ``atol`` metres (names ignored): see :meth:`differences`."""
        return not self.differences(other, atol)


class _AliasError(yaml.YAMLError):
    def __init__(self, anchor: str, line: int):
        super().__init__(anchor, line)
        self.anchor, self.line = anchor, line


class _SceneLoader(yaml.SafeLoader):
    """yaml.SafeLoader refusing aliases: a scene needs none, and aliases nested 9 deep, 9
    at each level, make 575 bytes a list of 9**9 elements that numpy then walks."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise _AliasError(event.anchor, event.start_mark.line + 1)
        return super().compose_node(parent, index)


def _obstacle_dict(o: Obstacle) -> dict:
    out = {"name": o.name, "polygon": o.polygon.tolist(),
           "reference_point": o.reference_point.tolist()}
    if o.ray_direction is not None:
        out["ray_direction"] = [float(v) for v in o.ray_direction]
    return out
