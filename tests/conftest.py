import numpy as np
import pytest

from topotorch.topology.scene import Obstacle, Scene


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
