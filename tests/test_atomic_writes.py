"""Every write is atomic: a failed write keeps the old file; a full disk is one line; locks
left by killed runs are taken over."""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import subprocess
import sys

import numpy as np
import pytest

from topotorch._atomic import atomic_write, same_file
from topotorch.errors import ConfigError, DiskFullError
from topotorch.pipeline.outputs import LOCK_FILE, run_folder_lock, write_json


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("old\n")
    with pytest.raises(RuntimeError, match="half way"):
        with atomic_write(path) as fh:
            fh.write("new, but not finished")
            raise RuntimeError("half way")
    assert path.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["metrics.json"]
    write_json(path, {"a": 1})
    assert path.read_text() == '{\n  "a": 1\n}\n' and os.listdir(tmp_path) == ["metrics.json"]


def test_an_output_that_is_a_link_is_replaced_not_written_through(tmp_path):
    target = tmp_path / "recording.csv"
    target.write_text("the recording\n")
    link, hard = tmp_path / "out.txt", tmp_path / "hard.txt"
    link.symlink_to(target)
    os.link(target, hard)
    for out in (link, hard):
        with atomic_write(out) as fh:
            fh.write("output\n")
        assert out.read_text() == "output\n" and not out.is_symlink()
    assert target.read_text() == "the recording\n"


def test_new_files_get_the_permissions_of_an_ordinary_open(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "a.txt") as fh:
            fh.write("x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644


def test_same_file_sees_hard_and_symbolic_links(tmp_path):
    src = tmp_path / "t.csv"
    src.write_text("rows\n")
    os.link(src, tmp_path / "hard.csv")
    (tmp_path / "sym.csv").symlink_to(src)
    (tmp_path / "other.csv").write_text("rows\n")
    assert same_file(tmp_path / "hard.csv", src) == "a hard link to it"
    assert same_file(tmp_path / "sym.csv", src) == "a symbolic link to it"
    assert same_file(tmp_path / "." / "t.csv", src) == "the same path"
    assert same_file(tmp_path / "other.csv", src) is None
    assert same_file(tmp_path / "missing.csv", src) is None


def test_a_full_disk_is_one_line_naming_the_file_and_the_free_space(tmp_path):
    path = tmp_path / "model.pt"
    path.write_bytes(b"previous")
    with pytest.raises(DiskFullError) as info:
        with atomic_write(path, "wb") as fh:
            fh.write(b"x" * 100)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    message = str(info.value)
    assert "\n" not in message and isinstance(info.value, OSError)
    assert message.startswith(f"could not write {path}: no space left on the device (")
    assert f"B free in {tmp_path}); the previous model.pt, if any, is kept" in message
    assert path.read_bytes() == b"previous" and os.listdir(tmp_path) == ["model.pt"]


def test_a_file_size_limit_during_torch_save_is_reported_not_a_raw_runtime_error(tmp_path):
    # the kernel's own EFBIG (ulimit -f), which torch.save wraps in a RuntimeError
    resource = pytest.importorskip("resource")
    from topotorch.io import save_file

    path = tmp_path / "model.pt"
    path.write_bytes(b"previous")
    payload = {"weights": np.zeros(20_000)}
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (16 * 1024, hard))
    try:
        with pytest.raises(DiskFullError, match=r"the file size limit \(ulimit -f\) was reached"):
            save_file(path, "test", payload)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert path.read_bytes() == b"previous" and os.listdir(tmp_path) == ["model.pt"]


def test_a_lock_released_cleanly_leaves_no_pid_and_no_warning(tmp_path, caplog):
    with run_folder_lock(tmp_path):
        assert (tmp_path / LOCK_FILE).read_text().split()[0] == str(os.getpid())
    assert (tmp_path / LOCK_FILE).read_text() == ""
    with caplog.at_level(logging.WARNING, logger="topotorch"):
        with run_folder_lock(tmp_path):
            pass
    assert "stale lock" not in caplog.text


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_lock_a_dead_run_left_to_a_process_it_started_is_explained(tmp_path):
    # the holder named in the file is dead, but the lock is held (by a process it forked)
    import socket

    dead = _dead_pid()
    with open(tmp_path / LOCK_FILE, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write(f"{dead} {socket.gethostname()}\n")
        held.flush()
        with pytest.raises(ConfigError, match=rf"run folder {tmp_path} is locked, and its "
                                              rf"holder pid {dead} is no longer running"):
            with run_folder_lock(tmp_path):
                pass


def test_a_stale_lock_of_another_host_is_named_with_its_host(tmp_path, caplog):
    (tmp_path / LOCK_FILE).write_text("12345 some-other-host\n")
    with caplog.at_level(logging.WARNING, logger="topotorch"):
        with run_folder_lock(tmp_path):
            pass
    assert (f"run folder {tmp_path}: taking over the stale lock left by pid 12345 on host "
            "some-other-host") in caplog.text


def test_a_disk_full_before_the_run_starts_is_one_line_not_hydras_traceback(
        tmp_path, capsys, monkeypatch):
    # Hydra writes .hydra/config.yaml itself, before the command's own error handler runs
    resource = pytest.importorskip("resource")
    import hydra.core.utils as hydra_utils
    from omegaconf import OmegaConf

    from topotorch.cli._guard import guard_hydra_writes

    monkeypatch.delenv("TOPOTORCH_DEBUG", raising=False)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    guard_hydra_writes()
    wrapped = hydra_utils._save_config
    guard_hydra_writes()  # once is enough: not wrapped twice
    assert hydra_utils._save_config is wrapped
    cfg = OmegaConf.create({"note": "x" * 8000})
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1024, hard))
    try:
        with pytest.raises(SystemExit) as info:
            hydra_utils._save_config(cfg, "config.yaml", tmp_path / ".hydra")
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith(f"error: could not write {tmp_path / '.hydra' / 'config.yaml'}: the "
                          "file size limit (ulimit -f) was reached (")
    assert err.rstrip().endswith("the run did not start: raise the limit and run again")
