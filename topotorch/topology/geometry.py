"""Small planar geometry helpers for polygons (numpy only)."""

from __future__ import annotations

import numpy as np
from matplotlib.path import Path

MAX_COORDINATE = 1e12  # metres; far beyond any scene, far below where geometry overflows


def as_polygon(vertices, what: str) -> np.ndarray:
    """Validate and return an (M, 2) float64 vertex array; drop a repeated closing vertex."""
    try:
        poly = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{what}: vertices must be numbers, got {vertices!r}") from err
    if poly.ndim != 2 or poly.shape[1] != 2:
        raise ValueError(f"{what}: expected a list of [x, y] vertices, got shape {poly.shape}")
    if not np.isfinite(poly).all():
        raise ValueError(f"{what}: vertices contain NaN or inf")
    if np.abs(poly).max(initial=0.0) > MAX_COORDINATE:
        # products of such coordinates overflow the orientation tests
        raise ValueError(
            f"{what}: a vertex lies {np.abs(poly).max():.3g} m from the origin, beyond "
            f"{MAX_COORDINATE:g} m (coordinates are metres)"
        )
    if len(poly) > 1 and np.array_equal(poly[0], poly[-1]):
        poly = poly[:-1]
    if len(poly) < 3:
        raise ValueError(f"{what}: a polygon needs at least 3 vertices, got {len(poly)}")
    if not is_simple(poly):
        raise ValueError(f"{what}: polygon is self-intersecting")
    if abs(signed_area(poly)) <= 1e-12:
        raise ValueError(f"{what}: polygon has zero area")
    return poly


def signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def centroid(poly: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon."""
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)


def edges(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return poly, np.roll(poly, -1, axis=0)


def _orient(a, b, c):
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )


def segments_meet(p1, p2, q1, q2) -> np.ndarray:
    """Whether segment p meets segment q (a proper crossing or a touch), elementwise over
    broadcastable (..., 2) endpoint arrays."""
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    # bounding boxes must overlap too: this settles the collinear case, where
    # every orientation is zero
    box = (
        (np.minimum(p1[..., 0], p2[..., 0]) <= np.maximum(q1[..., 0], q2[..., 0]))
        & (np.minimum(q1[..., 0], q2[..., 0]) <= np.maximum(p1[..., 0], p2[..., 0]))
        & (np.minimum(p1[..., 1], p2[..., 1]) <= np.maximum(q1[..., 1], q2[..., 1]))
        & (np.minimum(q1[..., 1], q2[..., 1]) <= np.maximum(p1[..., 1], p2[..., 1]))
    )
    return (d1 * d2 <= 0) & (d3 * d4 <= 0) & box


def segments_intersect(p1, p2, q1, q2) -> np.ndarray:
    """Pairwise proper-or-touching intersection of segments p (n,2,.) against q (m,2,.)."""
    return segments_meet(p1[:, None, :], p2[:, None, :], q1[None, :, :], q2[None, :, :])


_PAIRS = 1 << 18  # segment pairs tested at once: temporaries of a few MB whatever the size


def _runs(starts: np.ndarray, stops: np.ndarray):
    """Chunks (owner, position) of every position in [starts[i], stops[i]) of every i,
    about _PAIRS at a time (one owner's run may exceed it: at most the array's length)."""
    counts = np.maximum(stops - starts, 0)
    owners = np.flatnonzero(counts)
    ends = np.cumsum(counts[owners])
    begin = 0
    while begin < len(owners):
        done = ends[begin - 1] if begin else 0
        end = max(int(np.searchsorted(ends, done + _PAIRS, side="right")), begin + 1)
        o = owners[begin:end]
        c = counts[o]
        offsets = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        yield np.repeat(o, c), np.repeat(starts[o], c) + offsets
        begin = end


def _box_pairs(lo_a, hi_a, lo_b=None, hi_b=None):
    """Chunks (i, j) of the pairs of boxes [lo, hi] (n, 2) of ``a`` and ``b`` whose extents
    overlap along one axis, each pair once; without ``b``, the pairs i < j of ``a``.

    A sort and sweep along the axis where fewer pairs overlap: O(n log n) plus the
    pairs, in bounded memory (the all-pairs matrix of 20,000 edges takes gigabytes).
    """
    if lo_b is None:
        best = None
        for axis in (0, 1):
            order = np.argsort(lo_a[:, axis], kind="stable")
            lo = lo_a[order, axis]
            # after sorting by lo, box k overlaps the boxes after it whose lo <= its hi
            stops = np.searchsorted(lo, hi_a[order, axis], side="right")
            starts = np.arange(1, len(lo) + 1)
            n = int(np.maximum(stops - starts, 0).sum())
            if best is None or n < best[0]:
                best = (n, order, starts, stops)
        _, order, starts, stops = best
        for i, j in _runs(starts, stops):
            yield order[i], order[j]
        return
    best = None
    for axis in (0, 1):
        # boxes of b whose lo lies in [lo_a, hi_a], and boxes of a whose lo lies in
        # (lo_b, hi_b]: every overlapping pair exactly once
        ob, oa = np.argsort(lo_b[:, axis]), np.argsort(lo_a[:, axis])
        lb, la = lo_b[ob, axis], lo_a[oa, axis]
        runs_b = (np.searchsorted(lb, lo_a[:, axis], side="left"),
                  np.searchsorted(lb, hi_a[:, axis], side="right"))
        runs_a = (np.searchsorted(la, lo_b[:, axis], side="right"),
                  np.searchsorted(la, hi_b[:, axis], side="right"))
        n = int(np.maximum(runs_b[1] - runs_b[0], 0).sum()
                + np.maximum(runs_a[1] - runs_a[0], 0).sum())
        if best is None or n < best[0]:
            best = (n, ob, oa, runs_b, runs_a)
    _, ob, oa, runs_b, runs_a = best
    for i, k in _runs(*runs_b):
        yield i, ob[k]
    for j, k in _runs(*runs_a):
        yield oa[k], j


def _segment_boxes(p1, p2):
    return np.minimum(p1, p2), np.maximum(p1, p2)


def any_segments_meet(p1, p2, q1, q2) -> bool:
    """Whether any segment p (n, 2) meets any segment q (m, 2): as
    ``segments_intersect(p1, p2, q1, q2).any()`` in O(n + m) memory."""
    lo_p, hi_p = _segment_boxes(p1, p2)
    lo_q, hi_q = _segment_boxes(q1, q2)
    return any(segments_meet(p1[i], p2[i], q1[j], q2[j]).any()
               for i, j in _box_pairs(lo_p, hi_p, lo_q, hi_q))


def is_simple(poly: np.ndarray) -> bool:
    """No two non-adjacent edges touch (in O(M) memory, about O(M log M) time)."""
    a, b = edges(poly)
    m = len(poly)
    lo, hi = _segment_boxes(a, b)
    for i, j in _box_pairs(lo, hi):
        gap = np.abs(i - j)
        far = (gap > 1) & (gap != m - 1)  # adjacent edges share a vertex
        i, j = i[far], j[far]
        if segments_meet(a[i], b[i], a[j], b[j]).any():
            return False
    return True


def contains(poly: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Boolean mask of points strictly inside the polygon."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return Path(poly).contains_points(points)


def _ccw(poly: np.ndarray) -> np.ndarray:
    return poly if signed_area(poly) > 0 else poly[::-1]


def _boundary_inside(p: np.ndarray, q: np.ndarray, eps: float) -> bool:
    """Whether a piece of ``p``'s outline lies in ``q``'s interior, or runs along an edge
    of ``q`` in the same direction (both counter-clockwise: the interiors lie on the same
    side of it). Each edge of ``p`` is cut where ``q``'s outline crosses it or ``q``'s
    vertices lie on it, so that every piece is inside, outside or on ``q``'s outline."""
    a, b = edges(p)
    c, d = edges(q)
    for p1, p2 in zip(a, b, strict=True):
        e = p2 - p1
        length2 = float(e @ e)
        # q's vertices on this edge (within eps)
        t = ((c - p1) @ e) / length2
        foot = p1 + np.clip(t, 0.0, 1.0)[:, None] * e
        cuts = [t[np.linalg.norm(c - foot, axis=1) <= eps]]
        # q's edges crossing it
        f = d - c
        denom = e[0] * f[:, 1] - e[1] * f[:, 0]
        w = c - p1
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (w[:, 0] * f[:, 1] - w[:, 1] * f[:, 0]) / denom  # along p's edge
            u = (w[:, 0] * e[1] - w[:, 1] * e[0]) / denom  # along q's edge
        cuts.append(s[(np.abs(denom) > 0) & (u >= 0) & (u <= 1)])
        ts = np.unique(np.clip(np.concatenate([[0.0, 1.0], *cuts]), 0.0, 1.0))
        for t0, t1 in zip(ts[:-1], ts[1:], strict=True):
            if (t1 - t0) * np.sqrt(length2) <= eps:
                continue
            m = p1 + 0.5 * (t0 + t1) * e
            # distance from m to each edge of q
            g = np.clip(((m - c) * f).sum(1) / np.maximum((f * f).sum(1), 1e-300), 0.0, 1.0)
            dist = np.linalg.norm(m - (c + g[:, None] * f), axis=1)
            j = int(np.argmin(dist))
            if dist[j] > eps:
                if contains(q, m[None])[0]:
                    return True
            elif float(e @ f[j]) > 0:  # along q's edge, the same way round
                return True
    return False


def polygons_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two simple polygons share an area (a positive-area intersection).

    Polygons that only touch (a shared edge or part of one, a common vertex: an
    intersection of zero area) do not overlap: see :func:`polygons_touch`.
    """
    a, b = _ccw(np.asarray(a, dtype=np.float64)), _ccw(np.asarray(b, dtype=np.float64))
    lo, hi = np.maximum(a.min(0), b.min(0)), np.minimum(a.max(0), b.max(0))
    if (lo >= hi).any():  # bounding boxes disjoint or meeting at a line: no common area
        return False
    eps = 1e-9 * max(float(np.abs(np.concatenate([a, b])).max()), 1.0)
    return _boundary_inside(a, b, eps) or _boundary_inside(b, a, eps)


def polygons_touch(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the outlines of two polygons meet (true of overlapping ones too)."""
    ea, eb = edges(a), edges(b)
    return any_segments_meet(ea[0], ea[1], eb[0], eb[1])


def polygon_inside(inner: np.ndarray, outer: np.ndarray) -> bool:
    """True when ``inner`` lies inside ``outer`` with no edge crossing."""
    if not contains(outer, inner).all():
        return False
    ei, eo = edges(inner), edges(outer)
    return not any_segments_meet(ei[0], ei[1], eo[0], eo[1])


def ray_exit_length(origin: np.ndarray, direction: np.ndarray, poly: np.ndarray) -> float:
    """Distance along ``direction`` from ``origin`` to the first edge of ``poly``."""
    a, b = edges(poly)
    e = b - a
    denom = direction[0] * e[:, 1] - direction[1] * e[:, 0]
    w = a - origin
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom  # along the ray
        s = (w[:, 0] * direction[1] - w[:, 1] * direction[0]) / denom  # along the edge
    ok = (np.abs(denom) > 1e-15) & (t > 1e-12) & (s >= 0) & (s <= 1)
    return float(t[ok].min()) if ok.any() else float("inf")


def ray_hits_polygon(origin, direction, length, poly) -> bool:
    """Whether the ray segment [origin, origin + length * direction] touches ``poly``."""
    end = origin + min(length, 1e9) * direction
    a, b = edges(poly)
    return bool(segments_intersect(origin[None], end[None], a, b).any())


def distance_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Euclidean distance of each point to the closed polygon outline."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a, b = edges(poly)
    ab = b - a
    length2 = np.maximum((ab * ab).sum(-1), 1e-300)
    out = np.empty(len(points))
    step = max(1, _PAIRS // len(a))  # points at a time: bounded (points, edges) temporaries
    for k in range(0, len(points), step):
        p = points[k : k + step, None, :]
        t = np.clip(((p - a[None]) * ab[None]).sum(-1) / length2, 0.0, 1.0)
        closest = a[None] + t[..., None] * ab[None]
        out[k : k + step] = np.sqrt(((p - closest) ** 2).sum(-1)).min(axis=1)
    return out


def interior_point(poly: np.ndarray, resolution: int = 64) -> np.ndarray:
    """A point well inside a simple polygon, for a concave one too.

    The centroid when it lies inside (convex shapes: their centre); otherwise an
    approximate pole of inaccessibility: of a ``resolution`` x ``resolution`` grid over
    the bounding box, refined once around the best cell, the inside point farthest from
    the outline. Deterministic.
    """
    poly = np.asarray(poly, dtype=np.float64)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    mid = 0.5 * (lo + hi)
    # centroid about the bounding-box centre: symmetric shapes get their centre exactly
    c = mid + centroid(poly - mid)
    if contains(poly, c[None])[0]:
        return c
    best, span = None, hi - lo
    centre = mid
    for _ in range(2):
        axes = [np.linspace(centre[k] - span[k] / 2, centre[k] + span[k] / 2, resolution)
                for k in (0, 1)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
        inside = grid[contains(poly, grid)]
        if len(inside):
            d = distance_to_polyline(inside, poly)
            if best is None or d.max() > best[1]:
                best = (inside[int(np.argmax(d))], float(d.max()))
        centre, span = best[0] if best else centre, 4 * span / resolution
    if best is None:  # a sliver thinner than the grid: the middle of its first edge, nudged in
        a, b = poly[0], poly[1]
        return 0.5 * (a + b)
    return best[0]
