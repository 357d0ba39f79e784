"""The thread limits: set inside the block, the caller's counts back after it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg  # noqa: F401 - its BLAS loaded, so that both libraries are seen
import torch
from threadpoolctl import threadpool_info

from topotorch.distributions import blas_threads, torch_threads


def _blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_blas_threads_limits_every_blas_inside_and_restores_after():
    before = _blas_threads()
    with blas_threads(1):
        assert _blas_threads() == [1] * len(before)
        with blas_threads(1):  # nested: the inner block restores the outer one's limit
            pass
        assert _blas_threads() == [1] * len(before)
        np.linalg.cholesky(np.eye(3))
    assert _blas_threads() == before
    with pytest.raises(RuntimeError), blas_threads(1):
        raise RuntimeError("the block failed")
    assert _blas_threads() == before


def test_none_leaves_the_counts_as_set():
    before = _blas_threads(), torch.get_num_threads()
    with blas_threads(None), torch_threads(None):
        assert (_blas_threads(), torch.get_num_threads()) == before


def test_torch_threads_restores_the_count_after_an_error():
    before = torch.get_num_threads()
    with pytest.raises(RuntimeError), torch_threads(1):
        assert torch.get_num_threads() == 1
        raise RuntimeError("the block failed")
    assert torch.get_num_threads() == before
