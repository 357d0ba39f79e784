"""Full and partial h-signatures of trajectories, vectorised over points and obstacles.

Crossing rule (half-open, so a vertex on a ray counts once): a point is on the
*right* of ray k when its signed offset ``v = (x - r_k) . n >= 0`` (``n`` the
ray's left-to-right normal) and on the *left* when ``v < 0``. A segment whose
endpoints lie on different sides crosses ray k when the crossing point lies on
the ray, i.e. at distance ``u in [0, length_k)`` from the reference point.
Left to right gives ``+k``, right to left ``-k``. Several crossings inside one
segment are ordered by where they happen along it. A segment running along a
ray crosses nothing. Rows containing NaN are dropped before anything else.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from topotorch.errors import CollisionWarning, DataError
from topotorch.topology.scene import Scene
from topotorch.topology.words import Word, push_reduced

__all__ = ["partial_signatures", "signature", "signatures", "SignatureTracker"]


def _flatten(trajs) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Concatenate trajectories; return points (P,2), trajectory offsets (N+1,), valid masks."""
    if isinstance(trajs, np.ndarray) and trajs.ndim == 3:
        if trajs.shape[-1] != 2:
            raise DataError(f"trajectories: expected shape (N, T, 2), got {trajs.shape}")
        points = np.asarray(trajs, dtype=np.float64).reshape(-1, 2)
        if np.isfinite(points).all():  # fast path: nothing to drop
            n, t = trajs.shape[:2]
            valid = np.ones(t, dtype=bool)
            return points, np.arange(n + 1, dtype=np.int64) * t, [valid] * n
    try:
        arrays = list(trajs)
    except TypeError:
        raise DataError(
            f"trajectories: expected an (N, T, 2) array or a list of (T, 2) arrays, "
            f"got {type(trajs).__name__}"
        ) from None
    pieces, valids, lengths = [], [], []
    for i, a in enumerate(arrays):
        try:
            a = np.asarray(a, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataError(f"trajectory {i}: expected a (T, 2) array of numbers") from None
        if a.ndim != 2 or a.shape[1] != 2:
            raise DataError(f"trajectory {i}: expected shape (T, 2), got {a.shape}")
        valid = ~np.isnan(a).any(axis=1)
        if np.isinf(a[valid]).any():
            raise DataError(f"trajectory {i}: contains inf coordinates")
        pieces.append(a[valid])
        valids.append(valid)
        lengths.append(int(valid.sum()))
    offsets = np.zeros(len(arrays) + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    points = np.concatenate(pieces) if pieces else np.zeros((0, 2))
    return points, offsets, valids


def _crossings(points: np.ndarray, offsets: np.ndarray, scene: Scene):
    """All ray crossings: (segment index into points, position along it, letter), ordered."""
    n_obs = scene.n_obstacles
    empty = (np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64))
    if n_obs == 0 or len(points) < 2:
        return empty
    refs, normals, dirs = scene.reference_points, scene.ray_normals, scene.ray_directions
    # signed offset across each ray (P, n)
    if (normals == normals[0]).all():  # one shared direction: one product for all rays
        v = (points @ normals[0])[:, None] - (refs @ normals[0])[None]
    else:  # per-obstacle directions: one column per ray
        v = np.empty((len(points), n_obs))
        for k in range(n_obs):
            np.subtract(points @ normals[k], refs[k] @ normals[k], out=v[:, k])
    right = v >= 0
    change = right[:-1] != right[1:]  # (P-1, n)
    # a segment joins points of one trajectory only
    seg_ok = np.ones(len(points) - 1, dtype=bool)
    inner = offsets[1:-1]
    seg_ok[inner[(inner > 0) & (inner < len(points))] - 1] = False
    change &= seg_ok[:, None]
    seg, obs = np.nonzero(change)
    if len(seg) == 0:
        return empty
    va, vb = v[seg, obs], v[seg + 1, obs]
    lam = va / (va - vb)  # va and vb lie on opposite sides, so va != vb
    # distance along the ray, only where a segment changes side
    d, r = dirs[obs], refs[obs]
    ua = np.einsum("ij,ij->i", points[seg] - r, d)
    ub = np.einsum("ij,ij->i", points[seg + 1] - r, d)
    u_cross = ua + lam * (ub - ua)
    on_ray = (u_cross >= 0) & (u_cross < scene.ray_lengths[obs])
    seg, obs, lam = seg[on_ray], obs[on_ray], lam[on_ray]
    letters = np.where(right[seg, obs], -(obs + 1), obs + 1)  # started right -> moving left
    order = np.lexsort((lam, seg))
    return seg[order], lam[order], letters[order]


class SignatureTracker:
    """The reduced partial signature of a path that arrives one point at a time.

    Each new point adds the crossings of the segment from the previous one, found by
    the same kernel as :func:`signatures` (so the online and batch words agree,
    per-obstacle ray directions included); the reduced word is kept as a stack.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        self._offsets = np.array([0, 2], dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        self._last: np.ndarray | None = None
        self._stack: list[int] = []

    @property
    def word(self) -> Word:
        """The reduced partial signature so far."""
        return tuple(self._stack)

    def update(self, point) -> list[int]:
        """Add ``point`` (2,); returns the letters its segment adds, in crossing order."""
        p = np.asarray(point, dtype=np.float64).reshape(2)
        letters: list[int] = []
        if self._last is not None:
            _, _, found = _crossings(np.stack([self._last, p]), self._offsets, self.scene)
            letters = found.tolist()
            for a in letters:
                push_reduced(self._stack, a)
        self._last = p
        return letters


def _reduce_prefixes(letters: Sequence[int]) -> list[Word]:
    """Reduced word after each letter (index 0: the empty word), by one stack pass."""
    stack: list[int] = []
    out: list[Word] = [()]
    for a in letters:
        push_reduced(stack, a)
        out.append(tuple(stack))
    return out


def _report_collisions(trajs_points: np.ndarray, offsets: np.ndarray, scene: Scene, mode: str):
    if mode == "ignore" or scene.n_obstacles == 0 or len(trajs_points) == 0:
        return
    inside = scene.in_obstacle(trajs_points)
    if not inside.any():
        return
    owners = np.unique(np.searchsorted(offsets, np.nonzero(inside)[0], side="right") - 1)
    msg = (
        f"{len(owners)} trajectories have points inside an obstacle (first: trajectory "
        f"{owners[:5].tolist()}); their words may not mean what they say"
    )
    if mode == "raise":
        raise DataError(msg)
    warnings.warn(msg, CollisionWarning, stacklevel=3)


def signatures(
    trajs, scene: Scene, reduce: bool = True, on_collision: str = "warn"
) -> list[Word]:
    """Words of N trajectories: an (N, T, 2) array or a list of (T_i, 2) arrays.

    ``on_collision`` ("warn", "raise" or "ignore") says what to do with
    trajectories that have points inside an obstacle.
    """
    points, offsets, _ = _flatten(trajs)
    _report_collisions(points, offsets, scene, on_collision)
    seg, _, letters = _crossings(points, offsets, scene)
    bounds = np.searchsorted(seg, offsets, side="left")
    out = []
    for i in range(len(offsets) - 1):
        word = letters[bounds[i] : bounds[i + 1]].tolist()
        out.append(_reduce_prefixes(word)[-1] if reduce else tuple(word))
    return out


def signature(traj, scene: Scene, reduce: bool = True, on_collision: str = "warn") -> Word:
    """The (reduced by default) h-signature of one (T, 2) trajectory."""
    return signatures([traj], scene, reduce=reduce, on_collision=on_collision)[0]


def partial_signatures(trajs, scene: Scene, on_collision: str = "ignore"):
    """Reduced partial signature after each point.

    For one (T, 2) trajectory, a list of T words; for a batch ((N, T, 2) or a
    list of arrays), a list of such lists. A NaN row repeats the word before it.
    """
    single = isinstance(trajs, np.ndarray) and trajs.ndim == 2
    batch = [trajs] if single else trajs
    points, offsets, valids = _flatten(batch)
    _report_collisions(points, offsets, scene, on_collision)
    seg, _, letters = _crossings(points, offsets, scene)
    # crossings seen once point j (global index) is observed: those on segments < j
    seen = np.searchsorted(seg, np.arange(len(points)), side="left")
    bounds = np.searchsorted(seg, offsets, side="left")
    out = []
    for i, valid in enumerate(valids):
        lo, hi = offsets[i], offsets[i + 1]
        snaps = _reduce_prefixes(letters[bounds[i] : bounds[i + 1]].tolist())
        table = np.empty(len(snaps), dtype=object)
        table[:] = snaps
        words = table[seen[lo:hi] - bounds[i]]  # one word per valid point
        if valid.all():
            out.append(words.tolist())
        else:
            # each original row takes the word of the last valid point at or before it
            last = np.cumsum(valid) - 1
            out.append([words[j] if j >= 0 else () for j in last.tolist()])
    return out[0] if single else out
