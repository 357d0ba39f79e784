"""Run-folder outputs, each written to a temporary name and renamed into place."""

from __future__ import annotations

import csv
import io
import json
import os
import time
from pathlib import Path

STATUS_FILE = "status.json"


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

    def _write(self, status: str, **extra) -> None:
        write_json(self.path, {"status": status, "started": self.started,
                               "updated": time.time(), **extra})

    def start(self) -> None:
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
