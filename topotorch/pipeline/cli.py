"""Entry-point guard: topotorch errors become one clear line and a non-zero exit."""

from __future__ import annotations

import os
import sys

from topotorch.errors import TopotorchError


def guarded(fn, cfg):
    """Call ``fn(cfg)``; a TopotorchError prints its message and exits with code 2.

    ``HYDRA_FULL_ERROR=1`` or ``TOPOTORCH_DEBUG=1`` shows the full traceback instead.
    """
    try:
        return fn(cfg)
    except TopotorchError as err:
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or os.environ.get("TOPOTORCH_DEBUG") == "1":
            raise
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
