"""The one atomic write: every output goes to a temporary name beside it, then is renamed.

A reader (or a later run) sees the old file or the new one, never a half-written one;
a write that fails leaves the old file as it was and no temporary file behind. An
output that is a symbolic link is replaced by the new file: the file it pointed to
is never written. A disk that fills (or a file size limit, ``ulimit -f``) is reported
as :class:`~topotorch.errors.DiskFullError`, one line naming the file and the free space.
"""

from __future__ import annotations

import errno
import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from topotorch.errors import DiskFullError

__all__ = ["atomic_write", "disk_full_error", "disk_full_message",
           "open_temporaries", "same_file"]

# the temporary files this process created and has not yet renamed or removed: cleaning
# up after a failed run removes these, by exact name, never whatever matches the glob
_OPEN: set[Path] = set()
_FULL = {errno.ENOSPC, errno.EFBIG, getattr(errno, "EDQUOT", errno.ENOSPC)}


def _temporary(path: Path) -> tuple[int, Path]:
    """A new file beside ``path`` (same file system, so the rename is atomic), opened for
    writing with the permissions an ordinary ``open`` would give it."""
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:  # pragma: no cover - 32 random bits taken
            continue
        _OPEN.add(tmp)
        return fd, tmp


def open_temporaries(folder: str | os.PathLike) -> list[Path]:
    """The temporary files this process created in ``folder`` (or below it) and has not
    renamed into place or removed yet."""
    folder = Path(folder).absolute()
    return sorted(p for p in _OPEN if folder in p.absolute().parents)


def _disk_full_cause(err: BaseException) -> OSError | None:
    """The disk-full OSError behind ``err`` (torch wraps the one its writer got)."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, OSError) and err.errno in _FULL:
            return err
        err = err.__cause__ or err.__context__
    return None


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    raise AssertionError  # pragma: no cover


def disk_full_message(path: str | os.PathLike, err: OSError, kept: bool = True) -> str:
    """``could not write <path>: <why> (<free> free in <folder>); ...`` on one line;
    ``kept``: the write was atomic, so the previous file is as it was."""
    path = Path(path)
    try:
        free = f"{_size(shutil.disk_usage(path.parent).free)} free in {path.parent}"
    except OSError:
        free = f"free space in {path.parent} unknown"
    if err.errno == errno.EFBIG:
        why, fix = "the file size limit (ulimit -f) was reached", "raise the limit"
    elif err.errno == getattr(errno, "EDQUOT", None):
        why, fix = "the disk quota is used up", "free some space"
    else:
        why, fix = "no space left on the device", "free some space"
    previous = (f"the previous {path.name}, if any, is kept unchanged" if kept
                else "the run did not start")
    return f"could not write {path}: {why} ({free}); {previous}: {fix} and run again"


@contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w",
                 encoding: str | None = "utf-8") -> Iterator[IO[Any]]:
    """``with atomic_write(path, "w") as fh:`` writes ``fh`` to ``path`` in one rename.

    ``mode`` is ``"w"`` (text, ``encoding``) or ``"wb"``. The file is flushed to the
    disk before the rename. Any error inside the block leaves ``path`` untouched.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temporary(path)
    try:
        with open(fd, mode, encoding=None if "b" in mode else encoding) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _OPEN.discard(tmp)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        _OPEN.discard(tmp)
        full = disk_full_error(err, path)
        if full is not None:
            raise full from err
        raise


def disk_full_error(err: BaseException, path: str | os.PathLike,
                    kept: bool = True) -> DiskFullError | None:
    """The one-line :class:`DiskFullError` for ``err`` while writing ``path``, or None when
    ``err`` does not come from a full disk (or file size limit)."""
    full = _disk_full_cause(err)
    return None if full is None else DiskFullError(disk_full_message(path, full, kept))


def same_file(output: str | os.PathLike, source: str | os.PathLike) -> str | None:
    """How ``output`` is the file ``source`` (``"the same path"``, ``"a hard link to it"``,
    ``"a symbolic link to it"``), or None when it is another file or either is missing.
    ``os.path.samefile`` sees hard links and symbolic links, which comparing paths does not.
    """
    output, source = Path(output), Path(source)
    try:
        if not os.path.samefile(output, source):
            return None
    except OSError:  # nothing to overwrite, or an input error that its reader reports
        return None
    if output.is_symlink():
        return "a symbolic link to it"
    if output.resolve() == source.resolve():
        return "the same path"
    return "a hard link to it"
