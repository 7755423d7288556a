"""Writing a figure to a PNG file, atomically."""

from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.storage import atomic_write_bytes

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

#: Resolution of ``save_figure`` [dots per inch].
DPI = 120


def save_figure(fig: Figure, path) -> Path:
    """Write a figure to a PNG file at ``DPI`` dots per inch, and close it.

    The parent folder is created if needed. The image goes to a temporary file in the same
    folder first and is moved into place with ``os.replace``, so ``path`` never holds a
    partial image.

    Args:
        fig: a matplotlib Figure (from pyplot or not).
        path: the file to write.

    Returns:
        ``path``, as a Path.
    """
    from matplotlib.backend_bases import FigureCanvasBase
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if type(fig.canvas) is FigureCanvasBase:  # a bare Figure(): give it an Agg canvas
        FigureCanvasAgg(fig)  # attaches itself as fig.canvas; needs no pyplot or backend
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    atomic_write_bytes(path, buffer.getvalue())
    pyplot = sys.modules.get("matplotlib.pyplot")
    if pyplot is not None:  # a figure made through pyplot is released from its registry
        pyplot.close(fig)
    return Path(path)
