"""Fast movie frames: a figure of which only a few artists change, drawn in layers, and a
GIF writer that maps every frame onto one palette.

A movie writer prints the whole figure once per frame; matplotlib then lays out and draws
every text, tick and legend again, although only a few artists moved. Inside
``layered(figure, moving, sliding)`` the figure prints from layers instead: what is drawn
before the first moving artist is one background, drawn once; each run of unchanging
artists between moving ones is an image with alpha, drawn once and blended in; the moving
artists are drawn afresh. A sliding axis (of an axes whose limits follow something) is
drawn again only when its ticks change (one enters or leaves the view); in between, its
image (ticks, grid lines, tick labels) is blended in shifted by as many whole pixels as its
ticks moved, its label where it was. The artists are drawn in matplotlib's own order (by
z-order, as ``Figure.draw`` and ``Axes.draw`` sort them), so a frame is the one a whole draw
gives, up to the rounding of the blends and, for a sliding axis, to a pixel.

``gif_writer()`` is matplotlib's PillowWriter but for its end: rather than Pillow's median
cut of each frame (20 ms a frame), the frames are mapped onto one palette, the median cut of
a few of them, each colour to its nearest (in RGB) through a table of the colours met.

matplotlib is imported when first used (``dajax.pictures.animation`` imports it when the
first animation is made).
"""

from __future__ import annotations

from collections.abc import Iterable
from contextlib import contextmanager
from functools import cache
from typing import Any

import numpy as np


def draw_order(figure) -> list:
    """The figure's artists in the order a draw draws them, axes opened into theirs.

    As ``Figure.draw`` and ``Axes.draw`` do: the patch first, then the other children sorted
    (stably) by z-order, without the figure's animated ones; an axes' spines and axis only
    where it draws them.
    """
    from matplotlib.axes import Axes

    def children(parent) -> list:
        kids = [a for a in parent.get_children() if a is not parent.patch]
        if isinstance(parent, Axes):
            if not (parent.axison and parent.get_frame_on()):
                kids = [a for a in kids if a not in parent.spines.values()]
            if not parent.axison:
                kids = [a for a in kids if a not in parent._axis_map.values()]
        else:  # (an axes draws its animated artists too when it prints)
            kids = [a for a in kids if not a.get_animated()]
        kids = sorted(kids, key=lambda a: a.get_zorder())
        framed = not isinstance(parent, Axes) or (parent.axison and parent.get_frame_on())
        order = [parent.patch] if framed else []
        for kid in kids:
            order += children(kid) if isinstance(kid, Axes) else [kid]
        return order

    return children(figure)


def _cropped(buffer: np.ndarray):
    """(x, y, image) of what is drawn in an RGBA ``buffer`` (rows top down) on a clear one:
    the smallest box with all its non-transparent pixels, x, y its lower left corner
    [pixels, from the lower left], or None if nothing is drawn."""
    drawn = buffer[..., 3] > 0
    rows, cols = np.flatnonzero(drawn.any(1)), np.flatnonzero(drawn.any(0))
    if rows.size == 0:
        return None
    top, bottom, left, right = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    image = buffer[top:bottom, left:right][::-1].copy()  # (draw_image: rows bottom up)
    return int(left), int(buffer.shape[0] - bottom), image


def _drawn(renderer, artists: Iterable):
    """(x, y, image) of ``artists`` drawn alone on a clear renderer (or None)."""
    renderer.clear()
    for artist in artists:
        artist.draw(renderer)
    return _cropped(np.asarray(renderer.buffer_rgba()))


def _blend(renderer, drawn, shift=(0, 0)) -> None:
    """Blend an (x, y, image) of ``_drawn`` onto the renderer, moved ``shift`` pixels."""
    if drawn is not None:
        x, y, image = drawn
        gc = renderer.new_gc()
        renderer.draw_image(gc, x + shift[0], y + shift[1], image)
        gc.restore()


def _ticks(axis):
    """(key, anchor) of a sliding ``axis``: its ticks in the view, labels and their spacing
    [pixels]; the first one's place [pixels] along the axis (0 if none)."""
    lo, hi = sorted(axis.get_view_interval())
    locs = np.asarray(axis.get_majorticklocs(), dtype=float)
    labels = axis.get_major_formatter().format_ticks(locs)
    tol = 1e-10 * (hi - lo)  # (as matplotlib: a tick on the view's edge is drawn)
    inside = (locs >= lo - tol) & (locs <= hi + tol)
    column = 0 if axis.axis_name == "x" else 1
    places = axis.axes.transData.transform(np.repeat(locs[inside, None], 2, 1))[:, column]
    anchor = float(places[0]) if places.size else 0.0
    spacing = tuple(np.round(places - anchor, 3))
    labels = tuple(label for label, keep in zip(labels, inside) if keep)
    return (labels, spacing, axis.get_major_formatter().get_offset()), anchor


class _Sliding:
    """What is kept of a sliding axis: its ticks' key and anchor, its image and label's."""

    def __init__(self, axis):
        self.axis, self.key, self.anchor, self.now = axis, None, 0.0, 0.0
        self.image = self.label = None

    def update(self, renderer) -> None:
        """Draw the axis again (alone: this clears the renderer) if its ticks changed."""
        key, self.now = _ticks(self.axis)
        if key != self.key:
            self.key, self.anchor = key, self.now
            label = self.axis.label
            visible = label.get_visible()
            label.set_visible(False)
            try:
                self.image = _drawn(renderer, [self.axis])
            finally:
                label.set_visible(visible)
            self.label = _drawn(renderer, [label])  # (placed by the axis' draw just made)

    def blend(self, renderer) -> None:
        """Blend the axis in, shifted as far as its ticks moved, and its label."""
        moved = round(self.now - self.anchor)
        _blend(renderer, self.image, (moved, 0) if self.axis.axis_name == "x" else (0, moved))
        _blend(renderer, self.label)


class _Layers:
    """What a frame is composed of, built from the figure as it is drawn at one size."""

    def __init__(self, canvas, moving: set, sliding: list):
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        figure = canvas.figure
        FigureCanvasAgg.draw(canvas)  # a whole draw: aspect, title positions, tick labels
        self.key = canvas.get_width_height(physical=True) + (figure.dpi,)
        self.positions = [ax.get_position().bounds for ax in figure.axes]
        renderer = canvas.get_renderer()
        order = draw_order(figure)
        live = [i for i, a in enumerate(order) if id(a) in moving or any(a is x for x in sliding)]
        first = live[0] if live else len(order)
        renderer.clear()
        for artist in order[:first]:
            artist.draw(renderer)
        self.background = renderer.copy_from_bbox(figure.bbox)
        self.sliding = [_Sliding(axis) for axis in sliding]
        slides = {id(s.axis): s for s in self.sliding}
        # ops: ("draw", artist) | ("image", (x, y, image) or None) | ("slide", _Sliding)
        self.ops: list[tuple[str, Any]] = []
        run: list = []
        for artist in [*order[first:], None]:
            if artist is None or id(artist) in moving or id(artist) in slides:
                if run:
                    self.ops.append(("image", _drawn(renderer, run)))
                    run = []
                if artist is not None:
                    slide = slides.get(id(artist))
                    self.ops.append(("slide", slide) if slide else ("draw", artist))
            else:
                run.append(artist)


def _same_boxes(positions, figure) -> bool:
    """Whether the axes' boxes are still at ``positions``, but for rounding (1e-6 of the
    figure: a thousandth of a pixel; limits moved at a fixed aspect move them by 1e-16)."""
    now = [ax.get_position().bounds for ax in figure.axes]
    return len(now) == len(positions) and np.allclose(now, positions, rtol=0, atol=1e-6)


@cache
def _canvas_class():
    from matplotlib import cbook
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    class LayeredCanvas(FigureCanvasAgg):
        """An Agg canvas whose raw (RGBA) prints are composed of layers, see the module."""

        def __init__(self, figure, moving: set, sliding: list):
            super().__init__(figure)
            self._moving, self._sliding, self._layers = moving, sliding, None

        def draw_idle(self, *args, **kwargs) -> None:
            """Nothing: no screen shows this canvas; each print draws its frame."""

        def print_raw(self, filename_or_obj, *, metadata=None, **_print_figure) -> None:
            # (_print_figure: facecolor, edgecolor, ..., which print_figure has set already)
            if metadata is not None:
                raise ValueError("metadata not supported for raw/rgba")
            renderer = self._compose()
            with cbook.open_file_cm(filename_or_obj, "wb") as fh:
                fh.write(renderer.buffer_rgba())

        print_rgba = print_raw

        def _compose(self):
            figure, layers = self.figure, self._layers
            for ax in figure.axes:  # (what a draw does first; moved limits may resize a box)
                ax.apply_aspect()
            if (
                layers is None
                or layers.key != self.get_width_height(physical=True) + (figure.dpi,)
                or not _same_boxes(layers.positions, figure)
            ):
                layers = self._layers = _Layers(self, self._moving, self._sliding)
            renderer = self.get_renderer()
            for slide in layers.sliding:  # (first: drawing one alone clears the renderer)
                slide.update(renderer)
            renderer.restore_region(layers.background)
            for kind, what in layers.ops:
                if kind == "draw":
                    what.draw(renderer)
                elif kind == "image":
                    _blend(renderer, what)
                else:
                    what.blend(renderer)
            return renderer

    return LayeredCanvas


@contextmanager
def layered(figure, moving: Iterable, sliding: Iterable = (), dpi=None):
    """A context in which ``figure`` prints raw and RGBA frames from layers (see the module).

    Inside it, only the ``moving`` artists and the limits of the ``sliding`` axes' axes may
    change. A print at another size or resolution, or after an axes' box moved, draws the
    layers again. The figure's canvas and resolution are put back when the context ends.

    Args:
        figure: the matplotlib Figure.
        moving: the artists drawn afresh in every frame.
        sliding: the axes (matplotlib Axis: ``ax.xaxis``, say) whose view moves.
        dpi: the figure's resolution inside the context (that of the prints, so that each
            does not change it and back), or None to leave it.

    Yields:
        The layered canvas (a matplotlib FigureCanvasAgg).
    """
    old, old_dpi = figure.canvas, figure.dpi
    canvas = _canvas_class()(figure, {id(a) for a in moving}, list(sliding))
    try:
        if dpi is not None:
            figure.dpi = dpi
        yield canvas
    finally:
        figure.dpi = old_dpi
        figure.set_canvas(old)


def _palette(frames: list):
    """One palette for RGB ``frames`` (PIL images): the median cut, Pillow's GIF default
    for one frame, of six of them, first and last among them, every other row of each."""
    from PIL import Image

    picked = [frames[i] for i in np.linspace(0, len(frames) - 1, min(6, len(frames))).astype(int)]
    rows = np.concatenate([np.asarray(f)[::2] for f in picked])
    return Image.fromarray(rows).quantize(256, method=Image.Quantize.MEDIANCUT)


def _indexed(frames: list) -> list:
    """``frames`` (RGB PIL images) as P images on one palette, each colour its nearest."""
    from PIL import Image

    palette = _palette(frames)
    colours = np.asarray(palette.getpalette()[:768], dtype=float).reshape(-1, 3)
    table = np.full(1 << 24, -1, dtype=np.int16)  # packed RGB -> palette index, once met
    indexed = []
    for frame in frames:  # (RGBX bytes read as little-endian uint32: R + G << 8 + B << 16)
        packed = np.frombuffer(frame.convert("RGBX").tobytes(), np.uint32) & 0xFFFFFF
        index = table[packed]
        if (index < 0).any():
            new = np.unique(packed[index < 0]).astype(np.int32)
            parts = np.stack([new & 255, (new >> 8) & 255, new >> 16], axis=1).astype(float)
            # nearest: the least |c|^2 - 2 x.c (exact in float64: integers < 2^53)
            table[new] = np.argmin((colours**2).sum(1) - 2 * parts @ colours.T, axis=1)
            index = table[packed]
        image = Image.frombytes("P", frame.size, index.astype(np.uint8).tobytes())
        image.putpalette(palette.getpalette())
        indexed.append(image)
    return indexed


@cache
def gif_writer():
    """matplotlib's PillowWriter, but that writes its RGB frames on one palette (a class)."""
    from matplotlib.animation import PillowWriter

    class GifWriter(PillowWriter):
        """A PillowWriter whose frames share one palette, see the module."""

        def finish(self) -> None:
            if not self._frames or any(f.mode != "RGB" for f in self._frames):
                return super().finish()  # (frames with transparency: Pillow's own way)
            frames = _indexed(self._frames)
            frames[0].save(
                self.outfile,
                save_all=True,
                append_images=frames[1:],
                duration=int(1000 / self.fps),
                loop=0,
            )

    return GifWriter
