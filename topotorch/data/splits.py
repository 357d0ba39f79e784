"""The one home of splitting: train / test, the validation carve-out, and k-fold folds.

Every split is seeded and disjoint, and counts what it leaves out in ``info["steps"]``.

- :func:`split_random` and :func:`split_per_class` split a filtered set into train and
  test (the paper's random split and the authors' per-class recipe).
- :func:`carve_validation` takes the validation set out of the training part, after the
  train/test split, so the test split does not depend on it.
- :func:`stratified_folds` and :func:`fold_splits` give the k folds of stratified
  cross-validation for small recordings: every track is tested exactly once.
"""

from __future__ import annotations

import logging
import numbers
from collections.abc import Sequence

import numpy as np

from topotorch.data._steps import class_table, record
from topotorch.data.trajectories import DatasetSplits, TrajectorySet
from topotorch.errors import ConfigError, DataError
from topotorch.topology.words import Word, format_word

__all__ = [
    "carve_validation",
    "check_validation_settings",
    "fold_splits",
    "split_per_class",
    "split_random",
    "stratified_folds",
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
            raise ConfigError(f"dataset.test_fraction must be in (0, 1), got {test_fraction}")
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
