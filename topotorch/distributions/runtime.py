"""Thread limits every sampler, trainer and conditioning step runs under.

Both helpers restore the caller's setting when the block ends (also on error), so that
nothing a call changes outlives it.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

import torch

__all__ = ["blas_threads", "torch_threads"]


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch threads (None: as set), restoring the count after."""
    before = torch.get_num_threads()
    if n is not None and int(n) != before:
        torch.set_num_threads(int(n))
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


@functools.cache
def _blas_controller():
    """threadpoolctl's view of the loaded BLAS libraries, found once.

    Finding them scans every shared object of the process (milliseconds, the cost of
    ``threadpool_limits`` on each call); limiting those already found is cheap. numpy's
    and scipy's libraries are loaded first so that the scan sees both.
    """
    import scipy.linalg  # noqa: F401 - loads scipy's own BLAS before the scan
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController().select(user_api="blas")


@contextlib.contextmanager
def blas_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` BLAS threads (numpy's and scipy's; None: as set),
    restoring each library's count after."""
    if n is None:
        yield
        return
    with _blas_controller().limit(limits=int(n)):
        yield
