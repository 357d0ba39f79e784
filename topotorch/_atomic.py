"""The one atomic write: every output goes to a temporary name beside it, then is renamed.

A reader (or a later run) sees the old file or the new one, never a half-written one;
a write that fails leaves the old file as it was and no temporary file behind. An
output that is a symbolic link is replaced by the new file: the file it pointed to
is never written. A disk that fills (or a file size limit, ``ulimit -f``) is reported
as :class:`~topotorch.errors.DiskFullError`, one line naming the file and the free space.

A FIFO, a character device (a terminal, ``/dev/null``) and a file descriptor's link
(``/dev/stdout``, ``/proc/self/fd/1``) are written in place, appending, as a shell's
``>>`` would: renaming a file over them would take them from their reader.
"""

from __future__ import annotations

import errno
import os
import secrets
import shutil
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from topotorch.errors import DiskFullError

__all__ = ["atomic_write", "disk_full_error", "disk_full_message",
           "open_temporaries", "same_file", "same_output", "written_in_place"]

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


def written_in_place(path: str | os.PathLike) -> bool:
    """Whether ``path`` is written in place: it is (a link to) a FIFO or a character
    device, or a link through a process's file descriptors (``/dev/stdout`` of a command
    whose output is redirected to a file), which only the descriptor reaches."""
    try:
        kind = os.stat(path).st_mode
        if stat.S_ISFIFO(kind) or stat.S_ISCHR(kind):
            return True
    except OSError:  # nothing there yet (or a dangling link): an ordinary new file
        return False
    hop = Path(path)
    for _ in range(40):  # the kernel's own limit on links followed
        if not hop.is_symlink():
            return False
        folder = Path(os.path.realpath(hop.parent))
        if folder.name == "fd" and folder.parent.parent == Path("/proc"):
            return True
        hop = hop.parent / os.readlink(hop)
    return False


@contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w",
                 encoding: str | None = "utf-8") -> Iterator[IO[Any]]:
    """``with atomic_write(path, "w") as fh:`` writes ``fh`` to ``path`` in one rename.

    ``mode`` is ``"w"`` (text, ``encoding``) or ``"wb"``. The file is flushed to the
    disk before the rename. Any error inside the block leaves ``path`` untouched. A
    special file is written in place (:func:`written_in_place`).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    if written_in_place(path):  # nothing to rename, and a pipe cannot be fsynced
        with open(path, mode.replace("w", "a"),
                  encoding=None if "b" in mode else encoding) as fh:
            yield fh
        return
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


def same_output(first: str | os.PathLike, second: str | os.PathLike) -> str | None:
    """How two outputs are one file (as :func:`same_file` says, or ``"the same path"``
    when they resolve to one path, which neither need exist for), or None."""
    how = same_file(first, second)
    if how is None and Path(first).resolve() == Path(second).resolve():
        how = "the same path"
    return how
