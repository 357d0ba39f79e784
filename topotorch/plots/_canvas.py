"""The canvas every figure shares: matplotlib on the Agg backend, the one atomic PNG
writer, the class colours, the method styles and the word labels."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from topotorch._atomic import atomic_write  # noqa: E402
from topotorch.topology.words import Word, format_word  # noqa: E402

__all__ = ["class_colors", "plt", "save", "style", "word_label"]


def class_colors(classes: list[Word]) -> dict[Word, tuple]:
    cmap = plt.get_cmap("tab10" if len(classes) <= 10 else "tab20")
    return {w: cmap(i % cmap.N) for i, w in enumerate(classes)}


def word_label(word: Word) -> str:
    return f"({format_word(word).replace(' ', ', ')})"


def save(fig, path) -> None:
    """Write a figure atomically (temporary name, then rename) and close it."""
    path = Path(path)
    try:
        with atomic_write(path, "wb") as fh:
            fig.savefig(fh, dpi=120, bbox_inches="tight", format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)


METHOD_STYLE = {"ours": ("tab:green", "topology-informed"), "naive": ("tab:red", "naive GMM"),
                "constant_velocity": ("tab:purple", "constant velocity")}


def style(method: str) -> tuple:
    """The (colour, label) a method is drawn with."""
    return METHOD_STYLE.get(method, ("tab:blue", method))
