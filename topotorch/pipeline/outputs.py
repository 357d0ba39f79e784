"""Run-folder outputs, each written to a temporary name and renamed into place."""

from __future__ import annotations

import csv
import io
import json
import logging
import os
import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from topotorch._atomic import atomic_write, open_temporaries
from topotorch.errors import ConfigError, DataError, add_note

try:  # POSIX; elsewhere runs go unlocked
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

STATUS_FILE = "status.json"
MODEL_FILE = "model.pt"
LOCK_FILE = ".lock"

log = logging.getLogger("topotorch")


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` atomically (:func:`topotorch._atomic.atomic_write`)."""
    with atomic_write(path, "w") as fh:
        fh.write(text)


def write_json(path, data) -> None:
    write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


def write_csv(path, rows: list[dict]) -> None:
    buf = io.StringIO()
    if rows:
        fields = list(rows[0])
        for r in rows[1:]:
            fields += [k for k in r if k not in fields]
        writer = csv.DictWriter(buf, fieldnames=fields)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    write_text(path, buf.getvalue())


class RunStatus:
    """``status.json`` says whether a run is running, finished or failed.

    It is written ``running`` first and ``completed`` last, so a run folder
    whose status is not ``completed`` did not finish.
    """

    def __init__(self, run_dir: str | os.PathLike):
        self.path = Path(run_dir) / STATUS_FILE
        self.started = time.time()
        self.kind: str | None = None  # "train" or "evaluate", once started

    def _write(self, status: str, **extra) -> None:
        kind = {"kind": self.kind} if self.kind else {}
        write_json(self.path, {"status": status, "started": self.started,
                               "updated": time.time(), **kind, **extra})

    def start(self, kind: str | None = None) -> None:
        self.kind = kind
        self._write("running", pid=os.getpid())

    def finish(self, **extra) -> None:
        self._write("completed", wall_s=round(time.time() - self.started, 2), **extra)

    def fail(self, error: str) -> None:
        """Mark the run failed; a Ctrl-C being handled gets a note saying so, which the
        command prints as its one line."""
        marked = f"{self.path.parent} is marked failed in {STATUS_FILE}"
        try:
            self._write("failed", error=error)
        except OSError as err:  # the full disk that failed the run may refuse this too
            log.error("could not mark %s failed (%s): it still says running", self.path, err)
            marked = f"{self.path} could not be marked failed ({err}): it still says running"
        handled = sys.exc_info()[1]
        if isinstance(handled, KeyboardInterrupt):
            add_note(handled, f"{marked}; its files are whole but the run is not complete")


def read_status(run_dir: str | os.PathLike) -> dict:
    """A run folder's ``status.json`` ({} when it has none, or it cannot be read); one that
    is not a mapping is a DataError naming the file."""
    path = Path(run_dir) / STATUS_FILE
    try:
        status = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(status, dict):
        raise DataError(f"{path}: not a run status (a {type(status).__name__}; expected a "
                        "mapping such as {\"status\": \"completed\", ...})")
    return status


def is_completed(run_dir: str | os.PathLike) -> bool:
    return read_status(run_dir).get("status") == "completed"


def remove_partial_files(run_dir: str | os.PathLike) -> None:
    """Delete the temporary files this run's interrupted writes left in ``run_dir``, by
    their exact names: a user's own ``.notes.tmp`` there is not the run's to delete."""
    for tmp in open_temporaries(run_dir):
        tmp.unlink(missing_ok=True)


def _holder(text: str) -> tuple[int | None, str | None]:
    """(pid, host) from a lock file's ``<pid> <host>`` (older files hold the pid alone)."""
    parts = text.split()
    pid = int(parts[0]) if parts and parts[0].isdigit() else None
    return pid, (parts[1] if len(parts) > 1 else None)


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _describe_holder(pid: int | None, host: str | None) -> str:
    here = host in (None, socket.gethostname())
    return f"pid {pid}" + ("" if here else f" on host {host}")


# run folders whose lock this process took before Hydra wrote into them (claim_run_folder)
_CLAIMED: dict[Path, IO] = {}


def _key(run_dir) -> Path:
    return Path(os.path.abspath(run_dir))


def _acquire(folder: Path) -> IO:
    """The open ``.lock`` of ``folder``, exclusively locked and naming this process."""
    folder.mkdir(parents=True, exist_ok=True)
    fh = open(folder / LOCK_FILE, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            pid, host = _holder(fh.read())
            if pid is not None and host == socket.gethostname() and not _running(pid):
                # a process the dead run started (and that inherited its lock) still runs
                raise ConfigError(
                    f"run folder {folder} is locked, and its holder pid {pid} is no longer "
                    f"running: a process it started still holds {folder / LOCK_FILE}; end that "
                    "process, or give this run another hydra.run.dir"
                ) from None
            raise ConfigError(
                f"run folder {folder} is in use by another run "
                f"({_describe_holder(pid, host) if pid is not None else 'pid unknown'}); "
                "give this run another hydra.run.dir"
            ) from None
        fh.seek(0)
        pid, host = _holder(fh.read())
        if pid is not None and pid != os.getpid():
            if host not in (None, socket.gethostname()):
                state = "it did not release it"
            else:
                state = ("no longer running" if not _running(pid)
                         else "a process of that number runs, but does not hold the lock")
            log.warning("run folder %s: taking over the stale lock left by %s (%s: that run "
                        "was killed or crashed)", folder, _describe_holder(pid, host), state)
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()} {socket.gethostname()}\n")
        fh.flush()
    except BaseException:
        fh.close()
        raise
    return fh


def _release(fh: IO) -> None:
    try:  # released cleanly: no pid left for the next run to find
        fh.seek(0)
        fh.truncate()
        fh.flush()
    except OSError:  # pragma: no cover - the next run then warns, nothing worse
        pass
    finally:
        fh.close()  # closing releases the lock


def claim_run_folder(run_dir: str | os.PathLike) -> None:
    """Take ``run_dir``'s lock now, before anything is written into it (a ConfigError as
    :func:`run_folder_lock` gives when another run holds it); this process's next
    :func:`run_folder_lock` of the folder keeps it, :func:`release_run_folder` gives it up."""
    if fcntl is None or _key(run_dir) in _CLAIMED:  # pragma: no cover
        return
    _CLAIMED[_key(run_dir)] = _acquire(_key(run_dir))


def release_run_folder(run_dir: str | os.PathLike) -> None:
    """Give up a claim that no run took over (the run failed before it started)."""
    fh = _CLAIMED.pop(_key(run_dir), None)
    if fh is not None:
        _release(fh)


@contextmanager
def run_folder_lock(run_dir: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on a run folder while a run writes it.

    A second run into the same folder is refused with a ConfigError naming the
    folder and the process holding it, instead of both writing and the last one
    silently winning. The lock is the operating system's (released if the holder dies);
    ``.lock`` records the holder as ``<pid> <host>`` and is emptied on release, so a
    pid found there by the next run was left by a run that was killed or crashed: that
    run takes the lock over and logs a warning naming the folder and the dead pid. A
    lock this process claimed already (:func:`claim_run_folder`) is the one held.
    """
    folder = Path(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    if fcntl is None:  # pragma: no cover
        yield
        return
    fh = _CLAIMED.pop(_key(folder), None) or _acquire(folder)
    try:
        yield
    finally:
        _release(fh)


def config_differences(old, new, prefix: str = "") -> list[str]:
    """``key: old -> new`` for every leaf that differs between two nested config dicts."""
    out = []
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in old:
                out.append(f"{name}: (absent) -> {new[key]!r}")
            elif key not in new:
                out.append(f"{name}: {old[key]!r} -> (absent)")
            else:
                out += config_differences(old[key], new[key], name)
    elif old != new:
        out.append(f"{prefix}: {old!r} -> {new!r}")
    return out
