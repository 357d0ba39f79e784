import os

# One BLAS / OpenMP thread per process (subprocesses inherit it): the suite's matrices are
# small, and on a machine of few cores, busy already, threads waiting for work cost far more
# than they save. A value set in the environment wins.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from topotorch.topology.scene import Obstacle, Scene  # noqa: E402


def square(cx: float, cy: float, half: float = 0.2) -> np.ndarray:
    return np.array(
        [[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half],
         [cx - half, cy + half]]
    )


def make_scene_a() -> Scene:
    """reference-notes.md's Scene A: small squares at (0, 0) and (2, 0), rays up."""
    return Scene(
        boundary=[[-10, -10], [10, -10], [10, 10], [-10, 10]],
        obstacles=[Obstacle(square(0, 0)), Obstacle(square(2, 0))],
    )


@pytest.fixture
def scene_a() -> Scene:
    return make_scene_a()
