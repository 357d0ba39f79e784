"""The one home of splitting: train / test, the validation carve-out, and k-fold folds.

Every split is seeded and disjoint, and counts what it leaves out in ``info["steps"]``.

- :class:`SplitSpec` is the one specification of a dataset's split, checked when it is
  made: every dataset factory takes one (``split=``), and :meth:`SplitSpec.apply` splits
  any :class:`~topotorch.data.trajectories.TrajectorySet` by it, so the same
  specification gives the same split whichever factory built the set. A dataset config
  holds it as its ``split`` node, SplitSpec's fields by name (``dataset.split.n_train=200``,
  ``dataset.split.method=per_class``; :func:`config_fields`), which the factory takes as
  it is (:func:`as_split`).
- :func:`split_random` and :func:`split_per_class` split a filtered set into train and
  test (the paper's random split and the authors' per-class recipe); :func:`time_parts`
  splits the windows of one recording in time (ETH/UCY).
- :func:`carve_validation` takes the validation set out of the training part, after the
  train/test split, so the test split does not depend on it.
- :func:`stratified_folds` and :func:`fold_splits` give the k folds of stratified
  cross-validation for small recordings: every track is tested exactly once.
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from topotorch.data._steps import class_table, record
from topotorch.data.trajectories import DatasetSplits, TrajectorySet
from topotorch.errors import ConfigError, DataError
from topotorch.topology.words import Word, format_word

__all__ = [
    "FILE_SPLITS",
    "PAPER_SPLIT",
    "SET_SPLITS",
    "SPLIT_FIELDS",
    "SplitSpec",
    "as_split",
    "carve_validation",
    "check_validation_settings",
    "config_fields",
    "fold_splits",
    "split_parameter",
    "split_per_class",
    "split_random",
    "stratified_folds",
    "time_parts",
]

log = logging.getLogger(__name__)

# independent random streams for the same user seed: the validation draw must not
# mirror the train/test permutation, nor the fold assignment
_VAL_STREAM = 0x76616C  # "val"
_FOLD_STREAM = 0x666F6C64  # "fold"


def _class_order(words: Sequence[Word]) -> dict[Word, list[int]]:
    """Indices of each class, classes in a fixed order (shorter, then smaller word)."""
    by_class: dict[Word, list[int]] = {}
    for i, w in enumerate(words):
        by_class.setdefault(tuple(w), []).append(i)
    return {w: by_class[w] for w in sorted(by_class, key=lambda w: (len(w), w))}


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def check_validation_settings(val_fraction: float, n_val: int | None) -> None:
    """ConfigError unless ``val_fraction`` is in [0, 1) and ``n_val`` is None or an int >= 0."""
    if isinstance(val_fraction, bool) or not isinstance(val_fraction, numbers.Real):
        raise ConfigError(f"val_fraction must be a number in [0, 1), got {val_fraction!r}")
    if not 0 <= val_fraction < 1:
        raise ConfigError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
    if n_val is not None and (not _is_int(n_val) or n_val < 0):
        raise ConfigError(f"n_val must be null or an integer >= 0, got {n_val!r}")


# --- the specification ----------------------------------------------------------------

SET_SPLITS = ("random", "per_class")
"""The splits of a TrajectorySet (:meth:`SplitSpec.apply`): those of every factory but
ETH/UCY's."""
FILE_SPLITS = ("auto", "time", "scene", "fold")
"""The splits of ETH/UCY recordings, file by file
(:func:`~topotorch.data.eth_ucy.make_eth_ucy_dataset`)."""
SPLIT_FIELDS: dict[str, tuple[str, ...]] = {
    "random": ("n_train", "n_test", "test_fraction", "test_seed", "val_fraction", "n_val"),
    "per_class": ("per_class_caps", "min_class_train", "train_fraction", "val_fraction",
                  "n_val"),
    "auto": ("test_fraction", "val_fraction", "test_scene"),
    "time": ("test_fraction", "val_fraction"),
    "scene": ("val_fraction", "test_scene"),
    "fold": ("test_scene",),
}
"""The :class:`SplitSpec` fields each split method reads."""


def _family(method: str) -> tuple[str, ...]:
    return SET_SPLITS if method in SET_SPLITS else FILE_SPLITS


def _key(field: str) -> str:
    """The config key of a SplitSpec field: the dataset config's ``split`` node holds them."""
    return f"dataset.split.{field}"


def _bad(field: str, what: str, value: Any) -> ConfigError:
    return ConfigError(f"{_key(field)} must be {what}, got {value!r}")


def _count(key: str, value: Any, low: int, optional: bool = True) -> int | None:
    if value is None and optional:
        return None
    if not _is_int(value) or value < low:
        raise _bad(key, f"{'null or ' if optional else ''}an integer >= {low}", value)
    return int(value)


def _fraction(key: str, value: Any, closed: bool) -> float:
    interval = "[0, 1)" if closed else "(0, 1)"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _bad(key, f"a number in {interval}", value)
    if not ((0 <= value < 1) if closed else (0 < value < 1)):
        raise _bad(key, f"in {interval}", value)
    return float(value)


@dataclasses.dataclass(frozen=True)
class SplitSpec:
    """How a dataset is split into train, validation and test: one specification,
    checked when it is made (a bad value is a ConfigError naming its key), that every
    dataset factory takes as ``split=`` and applies the same way.

    A dataset config holds it as its ``split`` node, the fields by name
    (``dataset.split.n_train=200``, ``dataset.split.method=per_class``); see
    :func:`config_fields`.

    Parameters
    ----------
    method : {"random", "per_class", "auto", "time", "scene", "fold"}, default="random"
        ``random``: a seeded random split (:func:`split_random`); ``per_class``: the
        authors' per-class recipe (:func:`split_per_class`). These two split any
        TrajectorySet (:meth:`apply`). ``time``, ``scene`` and ``auto`` split ETH/UCY
        recordings file by file: the last ``test_fraction`` of each file's frames
        test (``time``), or the files of ``test_scene`` do (``scene``); ``fold``
        reads the leave-one-scene-out fold of ``test_scene`` as it is stored (a
        folder of ``<scene>/{train,val,test}/`` files: each file's windows go to its
        folder's split); ``auto``: ``fold`` when the path is such a folder and
        ``test_scene`` is given, ``scene`` when only ``test_scene`` is, else ``time``.
    n_train : int, optional
        Training tracks of the random split; None: every track not in test.
    n_test : int, optional
        Test tracks of the random split; None: ``test_fraction`` of the tracks.
    test_fraction : float, default=0.2
        The share of tracks (``random``) or of each file's frames (``time``) tested.
    test_seed : int, optional
        Draw the random split's test set first, by this seed alone, so that runs
        differing in their seed or ``n_train`` (a learning curve) share one test set.
    val_fraction : float, default=0.1
        The share of the training part carved out for validation, after the train /
        test split (so the test split does not depend on it); 0: none.
    n_val : int, optional
        Validation tracks instead of ``val_fraction`` (not for ETH/UCY).
    per_class_caps : (int or None, int or None), default=(100, 20)
        ``per_class``: at most this many train and test tracks a class (None: no cap).
    min_class_train : int, default=100
        ``per_class``: classes with fewer training tracks are dropped.
    train_fraction : float, default=0.8
        ``per_class``: the share of each class that trains.
    test_scene : str or tuple of str, optional
        ``scene``: the scene(s) left out for test (a file's path, its scene name or a
        word of it, ``hotel``); ``fold``: the fold's folder name (one scene).

    Examples
    --------
    >>> from topotorch.data import SplitSpec, make_toy_dataset
    >>> data = make_toy_dataset(200, split=SplitSpec(n_test=40, n_val=20))
    >>> data.sizes
    {'train': 140, 'val': 20, 'test': 40}
    """

    method: str = "random"
    n_train: int | None = None
    n_test: int | None = None
    test_fraction: float = 0.2
    test_seed: int | None = None
    val_fraction: float = 0.1
    n_val: int | None = None
    per_class_caps: tuple[int | None, int | None] = (100, 20)
    min_class_train: int = 100
    train_fraction: float = 0.8
    test_scene: str | tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        methods = (*SET_SPLITS, *FILE_SPLITS)
        if not isinstance(self.method, str) or self.method not in methods:
            raise _bad("method", f"one of {methods}", self.method)
        caps = self.per_class_caps
        if isinstance(caps, (str, bytes)) or not isinstance(caps, Sequence) or len(caps) != 2:
            raise _bad("per_class_caps", "a pair [train cap, test cap], each null or an "
                       "integer >= 1", caps)
        checked = {
            "n_train": _count("n_train", self.n_train, 1),
            "n_test": _count("n_test", self.n_test, 1),
            "test_fraction": _fraction("test_fraction", self.test_fraction, closed=False),
            "test_seed": _count("test_seed", self.test_seed, 0),
            "val_fraction": _fraction("val_fraction", self.val_fraction, closed=True),
            "n_val": _count("n_val", self.n_val, 0),
            "per_class_caps": tuple(_count("per_class_caps", c, 1) for c in caps),
            "min_class_train": _count("min_class_train", self.min_class_train, 1,
                                      optional=False),
            "train_fraction": _fraction("train_fraction", self.train_fraction, closed=False),
            "test_scene": self._scenes(self.test_scene),
        }
        for key, value in checked.items():
            object.__setattr__(self, key, value)
        if self.test_seed is not None and self.method != "random":
            raise ConfigError(f"{_key('test_seed')}={self.test_seed} fixes the random split's "
                              f"test set; {_key('method')}={self.method} has none (use "
                              "method=random or test_seed=null)")
        if self.test_scene is not None and self.method not in ("auto", "scene", "fold"):
            raise ConfigError(f"{_key('test_scene')}={self.test_scene!r} leaves a scene out, "
                              f"which {_key('method')}={self.method} does not (use "
                              "method=auto or method=scene)")
        if self.method in ("scene", "fold") and self.test_scene is None:
            raise ConfigError(f"{_key('method')}={self.method} leaves a scene out: name it "
                              f"with {_key('test_scene')} (e.g. hotel)")
        if self.method == "fold" and len(self.test_scenes) != 1:
            raise ConfigError(f"{_key('method')}=fold reads one stored fold: "
                              f"{_key('test_scene')} must name one scene, got "
                              f"{self.test_scene!r}")

    @staticmethod
    def _scenes(value: Any) -> str | tuple[str, ...] | None:
        if value is None or isinstance(value, str):
            return value or None
        if isinstance(value, Sequence) and all(isinstance(v, str) and v for v in value):
            return tuple(value) or None
        raise _bad("test_scene", "null, a scene or a list of scenes", value)

    @property
    def test_scenes(self) -> list[str]:
        """:attr:`test_scene` as a list (empty: none)."""
        if self.test_scene is None:
            return []
        return [self.test_scene] if isinstance(self.test_scene, str) else list(self.test_scene)

    def check_method(self, methods: Sequence[str]) -> None:
        """ConfigError unless :attr:`method` is one of ``methods`` (those a factory
        takes) and every field none of them reads is at its default."""
        if self.method not in methods:
            raise _bad("method", f"one of {tuple(methods)}", self.method)
        read = {key for m in methods for key in SPLIT_FIELDS[m]}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name != "method" and f.name not in read and value != f.default:
                raise ConfigError(f"{_key(f.name)}={value!r}: the {'/'.join(methods)} "
                                  f"splits do not read it (leave it at {f.default!r})")

    def apply(self, data: TrajectorySet, seed: int = 0,
              info: dict | None = None) -> DatasetSplits:
        """Split ``data`` into train, validation and test.

        Train and test by :attr:`method` (seeded by ``seed``; see :func:`split_random`
        and :func:`split_per_class`), then the validation set carved out of the
        training part (per class for ``per_class``; :func:`carve_validation`), so the
        test split does not depend on it.

        Parameters
        ----------
        data : TrajectorySet
            The tracks to split (filtered and labelled).
        seed : int, default=0
            Seeds the draws (the test draw too, unless :attr:`test_seed` is set).
        info : dict, optional
            Updated in place and returned as the splits' ``info``: ``split``, ``seed``,
            ``val_fraction``, the steps' counts (``steps``), ``n_val`` and the class
            tables ``train_classes``, ``val_classes``, ``test_classes``.

        Returns
        -------
        DatasetSplits
            Disjoint train, validation and test sets, each in ``data``'s order.
        """
        self.check_method(SET_SPLITS)
        info = {} if info is None else info
        info.update({"split": self.method, "seed": seed, "val_fraction": self.val_fraction})
        if self.method == "random":
            train, test = split_random(data, self.n_train, self.n_test, seed, info,
                                       self.test_fraction, test_seed=self.test_seed)
        else:
            max_train, max_test = self.per_class_caps
            train, test = split_per_class(data, self.train_fraction, max_train, max_test,
                                          self.min_class_train, seed, info)
        train, val = carve_validation(train, self.val_fraction, self.n_val, seed,
                                      stratify=self.method == "per_class")
        info["n_val"] = len(val)
        info["train_classes"] = class_table(train.words)
        info["val_classes"] = class_table(val.words)
        info["test_classes"] = class_table(test.words)
        return DatasetSplits(train=train, val=val, test=test, info=info)


PAPER_SPLIT = SplitSpec(n_train=5538, n_test=1000)
"""The paper's split: 5,538 train and 1,000 test tracks at random (ATC, Grand Central)."""


def as_split(value: SplitSpec | str | Mapping[str, Any] | None,
             default: SplitSpec) -> SplitSpec:
    """The SplitSpec a factory whose default is ``default`` was given as ``split``.

    A SplitSpec is taken as it is; None is ``default``; a method's name is ``default``
    with that method; a mapping of field names is ``default`` with those fields changed.
    The method must be one of ``default``'s family (:data:`SET_SPLITS` or
    :data:`FILE_SPLITS`), and a field none of them reads must be at its default.
    """
    family = _family(default.method)
    if value is None:
        spec = default
    elif isinstance(value, SplitSpec):
        spec = value
    elif isinstance(value, str):
        if value not in family:
            raise _bad("method", f"one of {family}", value)
        spec = dataclasses.replace(default, method=value)
    elif isinstance(value, Mapping):
        names = [f.name for f in dataclasses.fields(SplitSpec)]
        unknown = [k for k in value if k not in names]
        if unknown:
            raise ConfigError(f"dataset.split: {unknown[0]!r} is not a field of SplitSpec (one of "
                              f"{', '.join(names)})")
        spec = dataclasses.replace(default, **value)
    else:
        raise ConfigError("split must be a SplitSpec, the name of a split method or a "
                          f"mapping of SplitSpec fields, got {type(value).__name__}")
    spec.check_method(family)
    return spec


def split_parameter(fn: Callable) -> inspect.Parameter | None:
    """The parameter of ``fn`` that takes its :class:`SplitSpec` (the one a SplitSpec
    defaults), or None."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return None
    return next((p for p in params if isinstance(p.default, SplitSpec)), None)


def config_fields(default: SplitSpec) -> tuple[str, ...]:
    """The keys of the ``split`` node of a dataset config whose factory defaults to
    ``default``: ``method`` and every field the methods of its family read, in the order
    of SplitSpec's fields (the config schema types and defaults them as those fields)."""
    read = {key for m in _family(default.method) for key in SPLIT_FIELDS[m]}
    return tuple(f.name for f in dataclasses.fields(SplitSpec)
                 if f.name == "method" or f.name in read)


def time_parts(starts: np.ndarray, ends: np.ndarray, first: float, last: float,
               val_fraction: float, test_fraction: float) -> np.ndarray:
    """The part of each window ``[starts[i], ends[i]]`` of a recording that runs from
    ``first`` to ``last`` (frames or seconds), split in time: the last ``test_fraction``
    of the span tests, the ``val_fraction`` before it validates, the earlier frames
    train. Returns "train", "val", "test", or "" for a window that straddles a boundary
    (a fraction of 0: no such part)."""
    span = last - first
    test_start = first + (1.0 - test_fraction) * span if test_fraction > 0 else np.inf
    val_start = (first + (1.0 - test_fraction - val_fraction) * span if val_fraction > 0
                 else test_start)
    starts, ends = np.asarray(starts, dtype=float), np.asarray(ends, dtype=float)
    return np.select([ends < val_start, starts >= test_start,
                      (starts >= val_start) & (ends < test_start)],
                     ["train", "test", "val"], default="")


# --- train / test ---------------------------------------------------------------------


def split_random(
    data: TrajectorySet,
    n_train: int | None = 5538,
    n_test: int | None = 1000,
    seed: int = 0,
    info: dict | None = None,
    test_fraction: float = 0.2,
    test_seed: int | None = None,
) -> tuple[TrajectorySet, TrajectorySet]:
    """A seeded random split into ``n_train`` and ``n_test`` trajectories (the paper).

    ``n_test=None`` holds out ``test_fraction`` of them; ``n_train=None`` puts every
    trajectory not in the test set into training; the rest (when the two counts do not
    use everything) is logged as unused.

    With ``test_seed`` the test set is drawn first, by ``test_seed`` alone, and the
    training set from the rest by ``seed``: runs that differ in ``seed`` or ``n_train``
    (a learning curve) then share one fixed test set. Without it one permutation by
    ``seed`` gives both (train first), as before.
    """
    n = len(data)
    if n_test is None:
        if not 0.0 < float(test_fraction) < 1.0:
            raise ConfigError(f"{_key('test_fraction')} must be in (0, 1), got {test_fraction}")
        n_test = max(1, int(round(test_fraction * n)))
    if n < 2:
        raise DataError(
            f"random split: {n} {'trajectory' if n == 1 else 'trajectories'} passed the "
            "filters, too few to split: train and test need at least 2 (one each; add "
            "tracks or relax the filters)"
        )
    if n_train is None:
        n_train = n - n_test
    if n_train < 1 or n_test < 1 or n_train + n_test > n:
        raise DataError(
            f"random split: asked for {n_train} train + {n_test} test trajectories but "
            f"{n} passed the filters (lower n_train/n_test or relax the filters)"
        )
    if test_seed is None:
        perm = np.random.default_rng(seed).permutation(n)
        train, test = np.sort(perm[:n_train]), np.sort(perm[n_train : n_train + n_test])
    else:
        if not _is_int(test_seed):
            raise ConfigError(f"test_seed must be an integer or None, got {test_seed!r}")
        order = np.random.default_rng(int(test_seed)).permutation(n)
        test, rest = np.sort(order[:n_test]), order[n_test:]
        train = np.sort(rest[np.random.default_rng(seed).permutation(len(rest))[:n_train]])
    rec = record("split_random", n - n_train - n_test, n, "not drawn for train or test")
    if info is not None:
        info.setdefault("steps", []).append(rec)
        if test_seed is not None:
            info["test_seed"] = int(test_seed)
    return data.subset(train), data.subset(test)


def split_per_class(
    data: TrajectorySet,
    train_fraction: float = 0.8,
    max_train: int | None = 100,
    max_test: int | None = 20,
    min_train: int = 100,
    seed: int = 0,
    info: dict | None = None,
) -> tuple[TrajectorySet, TrajectorySet]:
    """The authors' per-class split: each class shuffled and split ``train_fraction`` /
    rest; classes whose train share is under ``min_train`` dropped; then at most
    ``max_train`` train and ``max_test`` test kept per class."""
    if not 0 < train_fraction < 1:
        raise ConfigError(f"train_fraction must be in (0, 1), got {train_fraction}")
    rng = np.random.default_rng(seed)
    by_class = _class_order(data.words)
    train: list[int] = []
    test: list[int] = []
    dropped_classes: list[Word] = []
    n_dropped = n_capped = 0
    for w, members in by_class.items():
        idx = np.array(members)[rng.permutation(len(members))]
        n_tr = int(np.floor(train_fraction * len(idx)))
        if n_tr < min_train:
            dropped_classes.append(w)
            n_dropped += len(idx)
            continue
        tr, te = idx[:n_tr], idx[n_tr:]
        if max_train is not None:
            tr = tr[:max_train]
        if max_test is not None:
            te = te[:max_test]
        n_capped += len(idx) - len(tr) - len(te)
        train.extend(tr.tolist())
        test.extend(te.tolist())
    n = len(data)
    recs = [
        record(
            "split_per_class_min_train",
            n_dropped,
            n,
            f"{len(dropped_classes)} classes with under {min_train} train trajectories",
        ),
        record(
            "split_per_class_caps",
            n_capped,
            n - n_dropped,
            f"over the caps of {max_train} train / {max_test} test per class",
        ),
    ]
    if not train or not test:
        raise DataError(
            f"per-class split: no class has {min_train} train trajectories "
            f"(largest class: {max((len(v) for v in by_class.values()), default=0)})"
        )
    if info is not None:
        info.setdefault("steps", []).extend(recs)
        info["dropped_classes"] = [format_word(w) for w in dropped_classes]
    return data.subset(sorted(train)), data.subset(sorted(test))


# --- validation -----------------------------------------------------------------------


def _stratified_quota(sizes: np.ndarray, target: int) -> np.ndarray:
    """``target`` split over classes of ``sizes`` in proportion (largest remainder), each
    class keeping at least one member for training."""
    cap = sizes - 1
    if target > cap.sum():
        raise ConfigError(
            f"n_val: a stratified validation set of {target} tracks would take the last "
            f"training track of a class (at most {int(cap.sum())} here)"
        )
    share = target * sizes / sizes.sum()
    quota = np.minimum(np.floor(share).astype(int), cap)
    # the rest by largest remainder (ties: class order), to classes with room left
    order = np.argsort(-(share - np.floor(share)), kind="stable")
    while quota.sum() < target:
        for c in order:
            if quota.sum() == target:
                break
            if quota[c] < cap[c]:
                quota[c] += 1
    return quota


def carve_validation(
    train: TrajectorySet,
    val_fraction: float = 0.1,
    n_val: int | None = None,
    seed: int = 0,
    stratify: bool = False,
) -> tuple[TrajectorySet, TrajectorySet]:
    """Take a seeded validation set out of ``train``; returns ``(train, val)``, disjoint,
    each in the original order.

    The validation set is ``n_val`` tracks if given, else ``round(val_fraction *
    len(train))``; 0 gives an empty validation set (with a warning: choices then fall back
    to internal holdouts of the training set). ``stratify=True`` takes the share per class
    (proportional, largest remainder), never a class's last training track.
    """
    check_validation_settings(val_fraction, n_val)
    n = len(train)
    if n_val is None:
        k = int(round(val_fraction * n))
        if k >= n > 0:
            raise ConfigError(
                f"val_fraction={val_fraction} of {n} training tracks leaves none to train on "
                "(lower val_fraction)"
            )
    else:
        k = int(n_val)
        if k >= max(n, 1):
            raise ConfigError(
                f"n_val must be below the {n} tracks of the training part (to leave some to "
                f"train on), got {n_val}"
            )
    rng = np.random.default_rng([_VAL_STREAM, seed])
    if k == 0:
        log.warning(
            "validation set is empty (val_fraction=%s, n_val=%s): choices that need "
            "validation data fall back to internal holdouts of the training set",
            val_fraction, n_val,
        )
        chosen = np.zeros(0, dtype=int)
    elif stratify:
        by_class = _class_order(train.words)
        sizes = np.array([len(v) for v in by_class.values()])
        quota = _stratified_quota(sizes, k)
        parts = [
            np.asarray(members)[rng.permutation(len(members))[:q]]
            for members, q in zip(by_class.values(), quota, strict=True)
        ]
        chosen = np.concatenate(parts)
    else:
        chosen = rng.permutation(n)[:k]
    is_val = np.zeros(n, dtype=bool)
    is_val[chosen] = True
    return train.subset(np.flatnonzero(~is_val)), train.subset(np.flatnonzero(is_val))


# --- cross-validation -----------------------------------------------------------------


def stratified_folds(words: Sequence[Word], n_folds: int, seed: int = 0) -> list[np.ndarray]:
    """The (sorted) test indices of each of ``n_folds`` folds, stratified by class.

    Each class is shuffled (seeded) and dealt round-robin over the folds, each class
    continuing from the fold where the previous one stopped: so every class's count per
    fold differs by at most one, and so do the fold sizes. Classes with fewer members
    than ``n_folds`` cannot be stratified; they are spread the same way, which keeps the
    folds balanced. Every index is in exactly one fold.
    """
    n = len(words)
    if not _is_int(n_folds) or not 2 <= n_folds <= n:
        raise ConfigError(
            f"n_folds must be an integer in [2, {n}] (at least 2 folds, at most one per "
            f"track), got {n_folds!r}"
        )
    rng = np.random.default_rng([_FOLD_STREAM, seed])
    fold_of = np.empty(n, dtype=int)
    start = 0
    small = []
    for w, members in _class_order(words).items():
        idx = np.asarray(members)[rng.permutation(len(members))]
        fold_of[idx] = (start + np.arange(len(idx))) % n_folds
        start = (start + len(idx)) % n_folds
        if len(idx) < n_folds:
            small.append(w)
    if small:
        log.info(
            "stratified_folds: %d classes have fewer than n_folds=%d tracks (not in every "
            "fold; spread round-robin): %s",
            len(small), n_folds, ", ".join(format_word(w) or "()" for w in small[:10]),
        )
    return [np.flatnonzero(fold_of == f) for f in range(n_folds)]


def fold_splits(
    data: TrajectorySet | DatasetSplits,
    n_folds: int,
    val_fraction: float = 0.1,
    n_val: int | None = None,
    seed: int = 0,
) -> list[DatasetSplits]:
    """k-fold cross-validation: fold ``i`` tests on :func:`stratified_folds` fold ``i``
    and trains on the rest, less its own validation carve-out (seeded per fold).

    ``data`` may be a DatasetSplits, whose :meth:`~DatasetSplits.pooled` tracks are used.
    Each fold's ``info`` holds ``fold``, ``n_folds``, ``seed``, ``sizes``, ``n_val``,
    ``val_fraction`` and the class tables of its three parts.
    """
    check_validation_settings(val_fraction, n_val)
    if isinstance(data, DatasetSplits):
        data = data.pooled()
    folds = stratified_folds(data.words, n_folds, seed)
    out = []
    for i, test_idx in enumerate(folds):
        rest = np.setdiff1d(np.arange(len(data)), test_idx)
        fold_seed = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
        train, val = carve_validation(data.subset(rest), val_fraction, n_val, fold_seed)
        test = data.subset(test_idx)
        info = {
            "fold": i,
            "n_folds": n_folds,
            "seed": seed,
            "val_fraction": val_fraction,
            "n_val": len(val),
            "sizes": {"train": len(train), "val": len(val), "test": len(test)},
            "train_classes": class_table(train.words),
            "val_classes": class_table(val.words),
            "test_classes": class_table(test.words),
        }
        out.append(DatasetSplits(train=train, val=val, test=test, info=info))
    return out
