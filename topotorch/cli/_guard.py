"""The one error handler of every command: a topotorch error becomes one line and exit 2,
a Ctrl-C one line saying what was kept and exit 130.

``TOPOTORCH_DEBUG=1`` (or Hydra's ``HYDRA_FULL_ERROR=1``) shows the full traceback instead.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

from topotorch._atomic import disk_full_error
from topotorch.errors import TopotorchError

# what a user's input can cause: our own errors, and files that cannot be read or written
EXPECTED = (TopotorchError, OSError)
INTERRUPTED = 128 + signal.SIGINT  # the exit status a shell gives a command stopped by Ctrl-C


def _debugging() -> bool:
    return os.environ.get("TOPOTORCH_DEBUG") == "1" or os.environ.get("HYDRA_FULL_ERROR") == "1"


# "<job>: <error>" of each job of this process's multirun that failed (see guarded)
FAILED_JOBS: list[str] = []


def _sweep_job() -> str | None:
    """``job <num> (<overrides>)`` while Hydra runs a job of a multirun, else None."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hydra_cfg = HydraConfig.get()
    except (ImportError, ValueError):  # no Hydra app running
        return None
    from omegaconf.errors import OmegaConfBaseException

    try:
        if hydra_cfg.mode != RunMode.MULTIRUN:
            return None
        return f"job {hydra_cfg.job.num} ({hydra_cfg.job.override_dirname or 'no override'})"
    except OmegaConfBaseException:  # a multirun's config left behind after its jobs ended
        return None


def guarded(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Call ``fn(*args, **kwargs)``; an expected error prints ``error: <one line>`` and exits 2.

    In a job of a multirun the line names the job, the job's value is NaN and the sweep
    goes on with its other jobs; the command then ends with :func:`exit_if_jobs_failed`.
    SIGTERM becomes ``SystemExit`` while ``fn`` runs, so a run that is stopped marks
    itself failed and releases its folder. A Ctrl-C (KeyboardInterrupt) prints
    ``interrupted: <what was kept>`` and exits 130; what was kept is the notes the code
    that knows it added on the way out (``err.add_note``).
    """
    def _terminate(signum, frame):
        raise SystemExit(128 + signum)

    def _unraisable(info) -> None:
        # a signal handled inside a weakref callback or a __del__ raises where Python
        # ignores exceptions: the stop would be lost, so the signal is sent again, from
        # another thread a moment later (sent from here, it would be handled here, where
        # it is ignored again), to be raised at the next point that can raise
        tb = info.exc_traceback
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        if isinstance(info.exc_value, SystemExit) and tb is not None and \
                tb.tb_frame.f_code is _terminate.__code__:
            signum = int(info.exc_value.code) - 128

            def resend() -> None:
                if running.is_set():  # not once the work is over and the handler restored
                    os.kill(os.getpid(), signum)

            again = threading.Timer(0.01, resend)
            again.daemon = True
            again.start()
            return
        unraisable_before(info)

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    unraisable_before = sys.unraisablehook
    running = threading.Event()
    if main_thread:
        running.set()
        sys.unraisablehook = _unraisable
    try:
        return fn(*args, **kwargs)
    except EXPECTED as err:
        if _debugging():
            raise
        message = " ".join(str(err).split()) or type(err).__name__  # one line, whatever its layout
        job = _sweep_job()
        if job is not None:  # one job's bad setting does not drop the rest of the sweep
            FAILED_JOBS.append(f"{job}: {message}")
            print(f"error: {job}: {message}", file=sys.stderr)
            return float("nan")
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt as err:
        if _debugging():
            raise
        kept = "; ".join(" ".join(n.split()) for n in getattr(err, "__notes__", ()))
        print(f"interrupted: {kept or 'stopped before it finished'}", file=sys.stderr)
        raise SystemExit(INTERRUPTED) from None
    finally:
        if main_thread:
            running.clear()
            signal.signal(signal.SIGTERM, previous)
            sys.unraisablehook = unraisable_before


def number(kind: type, minimum: float = 0, inclusive: bool = False) -> Callable[[str], Any]:
    """An argparse ``type``: ``kind`` (int or float), finite, above ``minimum`` (or at
    least it, ``inclusive``); anything else is argparse's one-line error naming the flag."""
    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a{'n integer' if kind is int else ' number'}") from None
        if not math.isfinite(value) or value < minimum or (value == minimum and not inclusive):
            bound = ("finite" if minimum == -math.inf else
                     "positive" if minimum == 0 and not inclusive else
                     f"{'at least' if inclusive else 'above'} {minimum:g}")
            raise argparse.ArgumentTypeError(f"{text!r} must be {bound}")
        return value

    convert.__name__ = kind.__name__  # argparse names the type in its message
    return convert


def guard_hydra_writes() -> None:
    """Hydra writes ``.hydra/*.yaml`` before the command runs, outside :func:`guarded`: a disk
    that is full already then gives the same one line (naming the file and the free
    space) and exit 2, not Hydra's traceback. Wraps Hydra's private ``_save_config`` once;
    a Hydra without it is left alone."""
    import hydra.core.utils as hydra_utils

    save = getattr(hydra_utils, "_save_config", None)
    if save is None or getattr(save, "_topotorch_guarded", False):
        return

    def _save_config(cfg, filename, output_dir):
        try:
            return save(cfg, filename, output_dir)
        except OSError as err:
            full = disk_full_error(err, os.path.join(str(output_dir), filename), kept=False)
            if full is None or _debugging():
                raise
            # SystemExit passes Hydra's report of exceptions, as a SIGTERM does
            print(f"error: {full}", file=sys.stderr)
            raise SystemExit(2) from None

    _save_config._topotorch_guarded = True
    hydra_utils._save_config = _save_config


def exit_if_jobs_failed() -> None:
    """After a multirun: when some of its jobs failed, one line counting and naming them,
    and exit status 2 (the other jobs ran, and the sweep summary covers them)."""
    failed = list(FAILED_JOBS)
    FAILED_JOBS.clear()  # the next command in this process starts with none
    if not failed:
        return
    first = failed[0] + ("" if len(failed) == 1 else f"; and {len(failed) - 1} more")
    print(f"error: {len(failed)} job(s) of the sweep failed, the others ran: {first}",
          file=sys.stderr)
    raise SystemExit(2)


# keys whose values are paths: Hydra's own sweep folders hold '=' (1_seed=1)
PATH_KEYS = ("run_dir", "model_path", "hydra.run.dir", "hydra.sweep.dir", "dataset.path",
             "dataset.scene", "dataset.root")


def quote_path_values(argv: list[str]) -> list[str]:
    """``run_dir=S/1_seed=1`` as ``run_dir='S/1_seed=1'``: Hydra's override grammar takes no
    unquoted '=' in a value (``mismatched input '='``). Only the :data:`PATH_KEYS`, and
    only plain values: one already quoted, a sweep (``a,b``) or a list is left alone."""
    out = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        plain = not any(c in value for c in "'\",[]()") and not value.startswith("$")
        if sep and key.lstrip("+") in PATH_KEYS and "=" in value and plain:
            arg = f"{key}='{value}'"
        out.append(arg)
    return out
