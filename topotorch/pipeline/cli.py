"""Entry-point guard: topotorch errors become one clear line and a non-zero exit."""

from __future__ import annotations

import os
import signal
import sys
import threading

from topotorch.errors import TopotorchError


def guarded(fn, cfg):
    """Call ``fn(cfg)``; a TopotorchError prints its message and exits with code 2.

    ``HYDRA_FULL_ERROR=1`` or ``TOPOTORCH_DEBUG=1`` shows the full traceback instead.
    """
    def _terminate(signum, frame):
        # turn SIGTERM into an exception so the run marks itself failed and cleans up
        raise SystemExit(128 + signum)

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return fn(cfg)
    except TopotorchError as err:
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or os.environ.get("TOPOTORCH_DEBUG") == "1":
            raise
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
