"""Run-folder outputs, each written to a temporary name and renamed into place."""

from __future__ import annotations

import csv
import io
import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from topotorch.errors import ConfigError

try:  # POSIX; elsewhere runs go unlocked
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

STATUS_FILE = "status.json"
LOCK_FILE = ".lock"


def write_text(path: str | os.PathLike, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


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
        self._write("failed", error=error)


def read_status(run_dir: str | os.PathLike) -> dict:
    try:
        return json.loads((Path(run_dir) / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return {}


def is_completed(run_dir: str | os.PathLike) -> bool:
    return read_status(run_dir).get("status") == "completed"


def remove_partial_files(run_dir: str | os.PathLike) -> None:
    """Delete temporary files an interrupted write left behind."""
    for tmp in Path(run_dir).glob(".*.tmp"):
        tmp.unlink(missing_ok=True)


@contextmanager
def run_folder_lock(run_dir: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on a run folder while a run writes it.

    A second run into the same folder is refused with a ConfigError naming the
    folder and the process holding it, instead of both writing and the last one
    silently winning. The lock is the operating system's (released if the holder dies).
    """
    folder = Path(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    if fcntl is None:  # pragma: no cover
        yield
        return
    fh = open(folder / LOCK_FILE, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "unknown"
            raise ConfigError(
                f"run folder {folder} is in use by another run (pid {holder}); give this "
                "run another hydra.run.dir"
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        yield
    finally:
        fh.close()  # closing releases the lock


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
