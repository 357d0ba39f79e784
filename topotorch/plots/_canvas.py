"""The canvas every figure shares: matplotlib on the Agg backend, the one atomic PNG
writer, the class colours, the method styles and the word labels."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.backend_bases import FigureCanvasBase  # noqa: E402

from topotorch._atomic import atomic_write  # noqa: E402
from topotorch.errors import ConfigError  # noqa: E402
from topotorch.topology.words import Word, format_word  # noqa: E402

__all__ = ["class_colors", "figure_format", "plt", "save", "style", "word_label"]


def class_colors(classes: list[Word]) -> dict[Word, tuple]:
    cmap = plt.get_cmap("tab10" if len(classes) <= 10 else "tab20")
    return {w: cmap(i % cmap.N) for i, w in enumerate(classes)}


def word_label(word: Word) -> str:
    return f"({format_word(word).replace(' ', ', ')})"


def figure_format(path, given: str | None = None) -> str:
    """The format a figure at ``path`` is written in, from its extension (PNG without
    one); an unknown extension is a ConfigError naming the option as ``given`` (such as
    ``--plot fig.jpgg``) and the extensions allowed: a command checks before any work."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    allowed = FigureCanvasBase.get_supported_filetypes()
    if fmt not in allowed:
        raise ConfigError(f"{given or f'figure {path}'}: .{fmt} is not a figure format; "
                          "give a file "
                          f"ending in one of " + ", ".join(f".{e}" for e in sorted(allowed)))
    return fmt


def save(fig, path) -> None:
    """Write a figure atomically (temporary name, then rename) and close it."""
    path = Path(path)
    try:
        fmt = figure_format(path)
        with atomic_write(path, "wb") as fh:
            fig.savefig(fh, dpi=120, bbox_inches="tight", format=fmt)
    finally:
        plt.close(fig)


METHOD_STYLE = {"ours": ("tab:green", "topology-informed"), "naive": ("tab:red", "naive GMM"),
                "constant_velocity": ("tab:purple", "constant velocity")}


def style(method: str) -> tuple:
    """The (colour, label) a method is drawn with."""
    return METHOD_STYLE.get(method, ("tab:blue", method))
