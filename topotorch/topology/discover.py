"""Find a scene's walkable region and static obstacles from trajectories alone.

Trajectories are rasterised (segments, not just samples) into an occupancy grid that
counts the distinct trajectories through each cell. The region is the outline of the
largest occupied component with its holes filled; obstacles are the holes: free cells
inside the region that no path of free cells joins to the outside. People keep a
clearance from obstacles, so a hole is eroded by ``clearance`` before it becomes a
polygon.

The command is :mod:`topotorch.cli.discover` (``python -m topotorch.cli.discover``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull

from topotorch.errors import ConfigError
from topotorch.topology import geometry as geo
from topotorch.topology.scene import Obstacle, Scene

__all__ = [
    "OccupancyGrid",
    "choose_ray_direction",
    "discover_obstacles",
    "discover_region",
    "discover_scene",
    "mask_outline",
    "occupancy_grid",
    "simplify_polygon",
]

log = logging.getLogger(__name__)


class OccupancyGrid:
    """Counts of distinct trajectories per cell; cell (i, j) covers
    ``[x0 + j c, x0 + (j+1) c) x [y0 + i c, y0 + (i+1) c)``."""

    def __init__(self, counts: np.ndarray, origin: np.ndarray, cell: float):
        self.counts = counts
        self.origin = np.asarray(origin, dtype=np.float64)
        self.cell = float(cell)

    @property
    def shape(self) -> tuple[int, int]:
        return self.counts.shape

    def centres(self) -> np.ndarray:
        """(ny, nx, 2) cell centres."""
        ny, nx = self.shape
        xs = self.origin[0] + (np.arange(nx) + 0.5) * self.cell
        ys = self.origin[1] + (np.arange(ny) + 0.5) * self.cell
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx, gy], axis=-1)

    def to_world(self, corners: np.ndarray) -> np.ndarray:
        """Grid-corner coordinates (column, row) to metres."""
        return self.origin + np.asarray(corners, dtype=np.float64) * self.cell


def _as_list(trajectories) -> list[np.ndarray]:
    if isinstance(trajectories, np.ndarray):
        if trajectories.ndim == 2:
            trajectories = trajectories[None]
        if trajectories.ndim != 3 or trajectories.shape[-1] != 2:
            raise ValueError(
                f"trajectories: expected (N, T, 2) or a list of (T_i, 2), got "
                f"{trajectories.shape}"
            )
        return [t for t in trajectories]
    out = []
    for i, t in enumerate(trajectories):
        p = np.asarray(getattr(t, "points", t), dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"trajectory {i}: expected (T, 2) points, got shape {p.shape}")
        out.append(p[np.isfinite(p).all(axis=1)])
    return out


def occupancy_grid(
    trajectories, cell: float, bounds: np.ndarray | None = None, pad: int = 2
) -> OccupancyGrid:
    """Rasterise trajectories (arrays or Tracks) into distinct-trajectory counts.

    Segments are sampled every ``cell / 3`` so a fast walker leaves no gaps; ``bounds``
    ((2, 2) lower and upper corner) defaults to the data's box; ``pad`` free cells are
    added around it so the outside is always connected.
    """
    if not cell > 0:
        raise ValueError(f"cell must be positive, got {cell}")
    trajs = [t for t in _as_list(trajectories) if len(t)]
    if not trajs:
        raise ValueError("occupancy_grid: no trajectory points")
    lengths = np.array([len(t) for t in trajs])
    points = np.concatenate(trajs)
    owner = np.repeat(np.arange(len(trajs)), lengths)
    if bounds is None:
        lo, hi = points.min(axis=0), points.max(axis=0)
    else:
        lo, hi = np.asarray(bounds, dtype=np.float64)
    origin = lo - pad * cell
    nx, ny = (np.ceil((hi - lo) / cell).astype(int) + 2 * pad + 1).tolist()
    # samples along each segment (same owner at both ends)
    same = owner[1:] == owner[:-1]
    a, b, own = points[:-1][same], points[1:][same], owner[:-1][same]
    n_sub = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / (cell / 3.0)).astype(int))
    seg = np.repeat(np.arange(len(a)), n_sub)
    frac = (np.arange(len(seg)) - np.repeat(np.cumsum(n_sub) - n_sub, n_sub)) / n_sub[seg]
    samples = np.concatenate([a[seg] + frac[:, None] * (b[seg] - a[seg]), points])
    owners = np.concatenate([own[seg], owner])
    ij = np.floor((samples - origin) / cell).astype(np.int64)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
    flat = ij[ok, 1] * nx + ij[ok, 0]
    # distinct (trajectory, cell) pairs, then count per cell
    pairs = np.unique(owners[ok] * (nx * ny) + flat)
    counts = np.bincount(pairs % (nx * ny), minlength=nx * ny).reshape(ny, nx)
    return OccupancyGrid(counts, origin, cell)


def mask_outline(mask: np.ndarray) -> list[np.ndarray]:
    """Closed outlines of a boolean mask's components, as (M, 2) grid-corner coordinates
    (column, row), counter-clockwise around filled cells (clockwise around holes);
    collinear corners removed. Diagonal contacts are kept apart (4-connectivity)."""
    m = np.pad(np.asarray(mask, dtype=bool), 1)
    ny, nx = m.shape
    ii, jj = np.nonzero(m[1:-1, 1:-1])
    ii, jj = ii + 1, jj + 1
    starts, ends = [], []
    # directed cell sides with the filled cell on the left (corners as (col, row))
    for di, dj, s, e in (
        (-1, 0, (0, 0), (1, 0)),  # free below: left to right
        (0, 1, (1, 0), (1, 1)),  # free right: upward
        (1, 0, (1, 1), (0, 1)),  # free above: right to left
        (0, -1, (0, 1), (0, 0)),  # free left: downward
    ):
        sel = ~m[ii + di, jj + dj]
        ci, cj = ii[sel], jj[sel]
        starts.append(np.stack([cj + s[0], ci + s[1]], 1))
        ends.append(np.stack([cj + e[0], ci + e[1]], 1))
    S, E = np.concatenate(starts), np.concatenate(ends)
    key = lambda p: int(p[1]) * (nx + 1) + int(p[0])  # noqa: E731
    out_edges: dict[int, list[int]] = {}
    for k in range(len(S)):
        out_edges.setdefault(key(S[k]), []).append(k)
    used = np.zeros(len(S), dtype=bool)
    loops = []
    for k0 in range(len(S)):
        if used[k0]:
            continue
        loop, k = [], k0
        while not used[k]:
            used[k] = True
            loop.append(S[k])
            options = [c for c in out_edges[key(E[k])] if not used[c]]
            if not options:
                break
            if len(options) > 1:
                # a pinch: take the sharpest left turn, which keeps diagonal cells apart
                d_in = E[k] - S[k]
                turn = [d_in[0] * (E[c] - S[c])[1] - d_in[1] * (E[c] - S[c])[0] for c in options]
                options = [options[int(np.argmax(turn))]]
            k = options[0]
        pts = np.array(loop, dtype=np.float64) - 1.0  # undo the padding
        loops.append(_drop_collinear(pts))
    return loops


def _drop_collinear(pts: np.ndarray) -> np.ndarray:
    prev, nxt = np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0)
    cross = (pts[:, 0] - prev[:, 0]) * (nxt[:, 1] - pts[:, 1]) - (pts[:, 1] - prev[:, 1]) * (
        nxt[:, 0] - pts[:, 0]
    )
    return pts[np.abs(cross) > 1e-12]


def _dp(points: np.ndarray, tol: float) -> np.ndarray:
    """Douglas-Peucker on an open chain (keeps both ends), iterative."""
    keep = np.zeros(len(points), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(points) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = points[i], points[j]
        ab = b - a
        seg = points[i + 1 : j] - a
        norm = np.hypot(*ab)
        if norm == 0:
            d = np.hypot(*seg.T)
        else:
            d = np.abs(ab[0] * seg[:, 1] - ab[1] * seg[:, 0]) / norm
        k = int(np.argmax(d))
        if d[k] > tol:
            keep[i + 1 + k] = True
            stack.extend([(i, i + 1 + k), (i + 1 + k, j)])
    return points[keep]


def simplify_polygon(poly: np.ndarray, tol: float) -> np.ndarray:
    """Douglas-Peucker simplification of a closed polygon, kept simple: the tolerance is
    halved until the result does not self-intersect."""
    poly = np.asarray(poly, dtype=np.float64)
    if tol <= 0 or len(poly) <= 4:
        return poly
    # split the ring at its two most distant vertices so both halves are open chains
    i = 0
    j = int(np.argmax(np.hypot(*(poly - poly[i]).T)))
    i = int(np.argmax(np.hypot(*(poly - poly[j]).T)))
    ring = np.roll(poly, -i, axis=0)
    j = (j - i) % len(poly)
    while tol > 1e-9:
        first = _dp(ring[: j + 1], tol)
        second = _dp(np.vstack([ring[j:], ring[:1]]), tol)
        out = np.vstack([first[:-1], second[:-1]])
        if len(out) >= 3 and abs(geo.signed_area(out)) > 0 and geo.is_simple(out):
            return out
        tol /= 2
    return poly


def discover_region(
    trajectories,
    cell: float = 0.5,
    min_count: int = 1,
    closing: float = 1.0,
    simplify: float | None = None,
    grid: OccupancyGrid | None = None,
) -> np.ndarray:
    """The walkable region: outline of the largest occupied component (cells visited by
    at least ``min_count`` trajectories), gaps up to ``closing`` metres closed and holes
    filled, simplified to ``simplify`` metres (default: one cell). Counter-clockwise."""
    grid = grid if grid is not None else occupancy_grid(trajectories, cell)
    occ = grid.counts >= min_count
    r = int(round(closing / grid.cell))
    if r > 0:
        occ = ndimage.binary_closing(occ, structure=_disk(r), border_value=0)
    labels, n = ndimage.label(occ)
    if n == 0:  # a setting, not a fault in the tracks: one line from the command
        raise ConfigError(f"discover_region: no cell is walked by min_count={min_count} "
                          f"trajectories (at most {int(grid.counts.max())} pass one cell); "
                          "lower min_count")
    sizes = np.bincount(labels.ravel())[1:]
    main = ndimage.binary_fill_holes(labels == 1 + int(np.argmax(sizes)))
    loops = mask_outline(main)
    outer = max(loops, key=geo.signed_area)
    poly = grid.to_world(outer)
    tol = grid.cell if simplify is None else simplify
    return simplify_polygon(poly, tol)


def _disk(r: int) -> np.ndarray:
    y, x = np.mgrid[-r : r + 1, -r : r + 1]
    return x * x + y * y <= r * r


def discover_obstacles(
    trajectories,
    region: np.ndarray,
    cell: float = 0.25,
    min_area: float = 1.0,
    min_count: int = 1,
    clearance: float = 0.3,
    opening: float = 0.0,
    shape: str = "hull",
    simplify: float | None = None,
    grid: OccupancyGrid | None = None,
) -> list[np.ndarray]:
    """Obstacles as holes of the occupancy grid inside ``region`` ((M, 2) polygon).

    A cell is free when fewer than ``min_count`` trajectories pass it; a hole is a
    4-connected set of free cells with centres inside the region that does not touch a
    cell outside it. Each hole is eroded by ``clearance`` metres (people's distance
    from an obstacle's edge), kept when its area is at least ``min_area`` m^2, and
    returned as its convex hull (``shape="hull"``) or its simplified outline
    (``"outline"``), counter-clockwise, largest first. ``opening`` (metres) first removes
    the parts of a hole narrower than twice it.
    """
    if shape not in ("hull", "outline"):
        raise ValueError(f"shape must be 'hull' or 'outline', got {shape!r}")
    region = geo.as_polygon(region, "discover_obstacles region")
    if grid is None:
        bounds = np.stack([region.min(axis=0), region.max(axis=0)])
        grid = occupancy_grid(trajectories, cell, bounds=bounds)
    c = grid.cell
    inside = geo.contains(region, grid.centres().reshape(-1, 2)).reshape(grid.shape)
    free = grid.counts < min_count
    # free cells joined (4-connected) to a cell outside the region are open floor
    labels, n = ndimage.label(free | ~inside)
    outside = np.unique(labels[~inside])
    hole_labels = np.setdiff1d(np.arange(1, n + 1), outside)
    r = int(np.floor(clearance / c + 1e-9))
    r_open = int(np.floor(opening / c + 1e-9))
    found = []
    for lab in hole_labels:
        hole = labels == lab
        if r_open > 0:
            hole = ndimage.binary_opening(hole, structure=_disk(r_open))
        if r > 0:
            hole = ndimage.binary_erosion(hole, structure=_disk(r))
        if hole.sum() * c * c < min_area:
            continue
        if shape == "hull":
            ii, jj = np.nonzero(hole)
            corners = np.concatenate(
                [np.stack([jj + dx, ii + dy], 1) for dx in (0, 1) for dy in (0, 1)]
            )
            poly = grid.to_world(corners[ConvexHull(corners).vertices])
        else:
            # the largest piece when erosion splits the hole
            lab2, n2 = ndimage.label(hole)
            big = lab2 == 1 + int(np.argmax(np.bincount(lab2.ravel())[1:]))
            outer = max(mask_outline(big), key=geo.signed_area)
            poly = simplify_polygon(grid.to_world(outer), c / 2 if simplify is None else simplify)
        found.append(poly)
    found.sort(key=lambda p: -abs(geo.signed_area(p)))
    log.info("discover_obstacles: %d holes, %d kept (area >= %g)", len(hole_labels),
             len(found), min_area)
    return found


def _ray_conflicts(direction: np.ndarray, obstacles: Sequence[Obstacle], region: np.ndarray):
    hits = 0
    for k, obs in enumerate(obstacles):
        length = geo.ray_exit_length(obs.reference_point, direction, region)
        for j, other in enumerate(obstacles):
            if j != k and geo.ray_hits_polygon(obs.reference_point, direction, length,
                                               other.polygon):
                hits += 1
    return hits


def choose_ray_direction(
    obstacles: Sequence[Obstacle | np.ndarray],
    region: np.ndarray,
    preferred: Sequence[float] = (0.0, 1.0),
    n_directions: int = 72,
) -> np.ndarray:
    """The direction closest to ``preferred`` (of ``n_directions`` around the circle)
    whose rays from every obstacle reach the boundary without touching another obstacle;
    raises when none does."""
    obs = [o if isinstance(o, Obstacle) else Obstacle(o) for o in obstacles]
    pref = np.asarray(preferred, dtype=np.float64)
    pref = pref / np.hypot(*pref)
    base = np.arctan2(pref[1], pref[0])
    offsets = sorted(
        (2 * np.pi * k / n_directions for k in range(n_directions)),
        key=lambda a: min(a, 2 * np.pi - a),
    )
    for a in offsets:
        d = np.array([np.cos(base + a), np.sin(base + a)])
        d[np.abs(d) < 1e-12] = 0.0
        if _ray_conflicts(d, obs, region) == 0:
            return d
    raise ConfigError(
        f"no ray direction among {n_directions} keeps every ray clear of the other "
        "obstacles; set one per scene by hand"
    )


def discover_scene(
    trajectories,
    cell: float = 0.25,
    min_area: float = 1.0,
    min_count: int = 1,
    clearance: float = 0.3,
    region: np.ndarray | None = None,
    region_cell: float | None = None,
    region_min_count: int | None = None,
    closing: float = 1.0,
    shape: str = "hull",
    preferred_ray: Sequence[float] = (0.0, 1.0),
    name: str = "",
) -> Scene:
    """Region (found unless given), obstacles and a clear ray direction, as a Scene.

    Obstacles are numbered largest first.
    """
    if region is None:
        region = discover_region(
            trajectories,
            cell=region_cell or 2 * cell,
            min_count=region_min_count or min_count,
            closing=closing,
        )
    polys = discover_obstacles(
        trajectories, region, cell=cell, min_area=min_area, min_count=min_count,
        clearance=clearance, shape=shape,
    )
    # a hole may come out touching the simplified region edge: keep only clear ones
    kept = [p for p in polys if geo.polygon_inside(p, region)]
    if len(kept) < len(polys):
        log.warning("discover_scene: %d obstacles cross the region outline, left out",
                    len(polys) - len(kept))
    obstacles = [Obstacle(np.round(p, 3), name=f"hole{k}") for k, p in enumerate(kept, 1)]
    ray = choose_ray_direction(obstacles, region, preferred_ray) if obstacles else preferred_ray
    return Scene(boundary=np.round(region, 3), obstacles=obstacles, ray_direction=ray, name=name)
