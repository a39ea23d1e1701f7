"""The paper's figures: consistency over time for one object, and crops of the two segmentations.

matplotlib is an optional extra (``pip install 'segconsist[plot]'``), imported when a function is
called. The functions draw on a :class:`matplotlib.figure.Figure` that pyplot does not track, so
a report can render thousands of them without leaking memory; show one in a notebook by leaving
it as the cell's value, or pass ``ax=`` to draw into a pyplot figure of your own.

References
----------
.. [1] ``docs/method.md``, "Reading the curves"; the source paper (see
   :mod:`segconsist.analysis`) draws the same curves and crops in its figures.
"""

from __future__ import annotations

import functools
import numbers
import struct
import textwrap
import zlib

import numpy as np

from .analysis import MIN_FRAMES, THRESHOLD

__all__ = ["plot_overlay", "plot_series"]

# the overlay's colours: A_i green, B_j red, their intersection blue, blended at ALPHA
GREEN = np.array([0.0, 0.8, 0.0])
RED = np.array([0.9, 0.0, 0.0])
BLUE = np.array([0.0, 0.3, 1.0])
ALPHA = 0.6


def best_segment(inside, b, *, background_b=0):
    """The segments of ``b`` that overlap the object ``inside`` (a bool mask), and the best.

    The table's rules: IoU over every pixel of the frame, ties to the lowest id, B's background
    never a segment. Returns the overlapping segment labels, the best one (None when there is
    none) and its IoU.
    """
    area = int(np.count_nonzero(inside))
    segments, counts = np.unique(b[inside], return_counts=True)
    keep = segments != background_b
    segments, counts = segments[keep], counts[keep]
    if not segments.size:
        return segments, None, 0.0
    # |B_j| over the whole frame, for the overlapping segments only
    sizes = np.array([np.count_nonzero(b == s) for s in segments], dtype=np.int64)
    iou = counts / (area + sizes - counts)
    first = np.lexsort((segments, -iou))[0]  # ties: lowest id
    return segments, segments[first], float(iou[first])


@functools.lru_cache(maxsize=1)
def _palette():
    from matplotlib import colormaps

    # looking a colormap up copies it: do it once
    return np.array(colormaps["tab20"].colors)[:, :3]


def blend(picture, obj, seg_crop, segments, best, *, all_segments, alpha=ALPHA, palette=None):
    """Paint a crop in place: A_i green, the best segment red, both blue; or every segment of
    ``segments`` in its own colour of ``palette`` (default matplotlib's tab20; with
    ``all_segments``); at ``alpha``."""
    if all_segments:
        palette = _palette() if palette is None else palette
        for k, segment in enumerate(segments):
            where = seg_crop == segment
            picture[where] = (1 - alpha) * picture[where] + alpha * palette[k % len(palette)]
        return picture
    segment = (seg_crop == best) if best is not None else np.zeros_like(obj)
    for where, colour in ((obj & ~segment, GREEN), (segment & ~obj, RED), (obj & segment, BLUE)):
        picture[where] = (1 - alpha) * picture[where] + alpha * colour
    return picture


def _figure(figsize, dpi=100):
    try:
        from matplotlib.figure import Figure
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(
            "segconsist's figures need matplotlib: pip install 'segconsist[plot]'"
        ) from error
    return Figure(figsize=figsize, dpi=dpi)


def _save(fig, path):
    if path is not None:
        # no bbox_inches="tight": the PNG keeps the figure's exact pixel size
        fig.savefig(path, format="png", dpi=fig.dpi)


#: What "best two" is, as the curve figure says it.
BEST_TWO_NOTE = (
    "best two: the union of the best segment and the second best; it falls below the best "
    "segment where the second adds more pixels outside the object than inside it"
)
# the smallest text of a figure, in points: 11.8 pixels at the report's 100 dpi, shown unscaled
_SMALLEST = 8.5
# the weak curves are drawn only where they differ from the best segment by more than this
_SAME = 0.01


def _where_different(values, reference):
    values = np.asarray(values, dtype=np.float64)
    return np.where(np.abs(values - reference) > _SAME, values, np.nan)


def _frames_and_gaps(consistency, rows, object):
    """The object's frame numbers, and where to break its lines: after every jump in position
    in the sequence (frames where the object is absent)."""
    position = consistency._frame_index[consistency.table["object"].to_numpy() == object]
    frames = rows["frame"].to_numpy().astype(np.float64)
    return frames, np.flatnonzero(np.diff(position) > 1) + 1


class CurveCanvas:
    """One object's consistency curve drawn on one reused matplotlib figure (Agg canvas).

    Building a figure, laying it out and drawing its legend costs far more than drawing the
    curves: a canvas builds all of that once, with a fixed layout, and :meth:`draw` only sets
    the line data, the axis limits, the title and the shaded good stretches. Two panels: the
    best segment with the unions of segments drawn only where they rise above it (the weak
    test), and a thin panel below with the union of the best two segments.

    Parameters
    ----------
    consistency : Consistency
    threshold, min_frames : float, int
        The good-stretch test (the threshold line and the shading).
    """

    WIDTH, HEIGHT, DPI = 8.0, 4.2, 100
    # the axes, as fractions of the figure (left, bottom, width, height): fixed, no tight layout
    MAIN = (0.07, 0.40, 0.64, 0.52)
    LOWER = (0.07, 0.12, 0.64, 0.17)

    def __init__(self, consistency, *, threshold=THRESHOLD, min_frames=MIN_FRAMES):
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.consistency = consistency
        self.threshold = threshold
        stretches = consistency.good_stretches(threshold, min_frames=min_frames)
        self._stretches = {
            int(obj): list(zip(group["first_frame"], group["last_frame"]))
            for obj, group in stretches.groupby("object", sort=False)
        }
        self.figure = fig = _figure((self.WIDTH, self.HEIGHT), self.DPI)
        self.canvas = FigureCanvasAgg(fig)
        self.main = main = fig.add_axes(self.MAIN)
        self.lower = lower = fig.add_axes(self.LOWER, sharex=main)
        self._shading: list = []
        for ax in (main, lower):
            ax.axhline(threshold, color="0.4", linestyle=(0, (4, 3)), linewidth=0.8)
            ax.set_ylim(0.0, 1.02)
        main.lines[0].set_label(f"threshold {threshold:g}")
        (self.best,) = main.plot([], [], color="k", linewidth=1.4, label="best segment")
        (self.union,) = main.plot(
            [],
            [],
            color="tab:purple",
            linestyle="-.",
            linewidth=1.1,
            label="best union, where higher",
        )
        (self.prefix,) = main.plot(
            [],
            [],
            color="tab:red",
            linestyle=":",
            linewidth=1.4,
            label="k best, where different",
        )
        (self.lower_best,) = lower.plot([], [], color="0.65", linewidth=0.8)
        (self.two,) = lower.plot(
            [], [], color="tab:blue", linestyle="--", linewidth=1.0, label="best two"
        )
        main.set_ylabel("consistency (IoU)")
        main.tick_params(labelbottom=False)
        lower.set_yticks([0.0, 0.5, 1.0])
        lower.set_xlabel("frame")
        lower.set_ylabel("best two", fontsize=_SMALLEST)
        self._legends = self._curve_legends()
        self._shown_legend = self._legends[False, False]
        lower.legend(
            handles=[self.two, self.lower_best],
            labels=["best two", "best segment"],
            loc="upper left",
            bbox_to_anchor=(1.01, 1.25),
            fontsize=_SMALLEST,
            frameon=False,
        )
        fig.text(
            0.735,
            0.03,
            textwrap.fill(BEST_TWO_NOTE, 31),  # wrapped here: wrap=True lays out on every draw
            fontsize=_SMALLEST,
            color="0.3",
            va="bottom",
            ha="left",
        )
        self.title = main.set_title("")
        # Blitting: what is the same for every object (the note, the y axes, the frames of the
        # axes, and each legend on a copy of its own) is drawn once; draw() paints the rest
        # over the copy with the legend it shows.
        self._dynamic = [
            main.lines[0],
            lower.lines[0],
            self.best,
            self.union,
            self.prefix,
            self.lower_best,
            self.two,
            main.xaxis,
            lower.xaxis,
            self.title,
        ]
        for artist in self._dynamic:
            artist.set_animated(True)
        self.canvas.draw()
        plain = self.canvas.copy_from_bbox(fig.bbox)
        self._fix_axis_labels()
        self._backgrounds = {}
        for shown, legend in self._legends.items():
            # outside the axes, where nothing drawn later reaches: the same pixels as a legend
            # drawn last
            self.canvas.restore_region(plain)
            fig.draw_artist(legend)
            self._backgrounds[shown] = self.canvas.copy_from_bbox(fig.bbox)

    def _fix_axis_labels(self):
        """Place the x axes' labels once, where matplotlib puts them, and keep them there.

        Left to itself, every draw of an x axis measures the tick labels of both shared axes
        to place its label: a third of the axis' cost. The tick labels are numbers of one
        height on every curve, so the place found for one frame range is every curve's."""
        self.main.set_xlim(0.0, 1000.0)
        for axis in (self.main.xaxis, self.lower.xaxis):
            self.figure.draw_artist(axis)  # lays the label out (the canvas is restored after)
            label = axis.label
            axis.set_label_coords(*label.get_position(), transform=label.get_transform())

    def _curve_legends(self):
        """One legend per set of curves an object can show (the weak curves are drawn only
        where they differ), built once: :meth:`draw` shows the one naming just what it drew."""
        from matplotlib.legend import Legend

        legends = {}
        for union_drawn in (False, True):
            for prefix_drawn in (False, True):
                handles = [self.main.lines[0], self.best]
                handles += [self.union] * union_drawn + [self.prefix] * prefix_drawn
                legend = Legend(
                    self.main,
                    handles,
                    [h.get_label() for h in handles],
                    loc="upper left",
                    bbox_to_anchor=(1.01, 1.0),
                    fontsize="small",
                    frameon=False,
                )
                legend.set_animated(True)
                self.main.add_artist(legend)
                legends[union_drawn, prefix_drawn] = legend
        return legends

    def _rows(self, object):
        rows = self.consistency.series(object)
        return rows, *_frames_and_gaps(self.consistency, rows, object)

    def draw(self, object):
        """Draw one object's curves; returns the axes' extents for a cursor (see below).

        Returns
        -------
        dict
            ``first``/``last``: the frame numbers at the plot's left and right edges;
            ``left``/``right``/``top``/``bottom``: where the plotting area lies, as fractions
            of the image's width and height from its top-left corner.
        """
        rows, frames, gap = self._rows(object)

        def with_gaps(values):
            return np.insert(np.asarray(values, dtype=np.float64), gap, np.nan)

        x = with_gaps(frames)
        best = rows["max_consistency"].to_numpy(dtype=np.float64)
        union = rows["consistency_best_union"].to_numpy(dtype=np.float64)
        prefix = rows["consistency_best_prefix"].to_numpy(dtype=np.float64)
        self.best.set_data(x, with_gaps(best))
        self.union.set_data(x, with_gaps(np.where(union > best + _SAME, union, np.nan)))
        prefix_shown = np.where(
            (np.abs(prefix - union) > _SAME) & (prefix > best + _SAME), prefix, np.nan
        )
        self.prefix.set_data(x, with_gaps(prefix_shown))
        shown = (
            bool(np.isfinite(self.union.get_ydata()).any()),
            bool(np.isfinite(prefix_shown).any()),
        )
        self._shown_legend = self._legends[shown]
        self.lower_best.set_data(x, with_gaps(best))
        self.two.set_data(x, with_gaps(rows["consistency_k2"]))
        for shading in self._shading:
            shading.remove()
        self._shading = self._shade(self._stretches.get(int(object), []))
        # a margin of at least 1.2 % of the width: a cursor on the first or last frame stays
        # clear of the axes' frame
        pad = max(0.5, 0.012 * (frames.max() - frames.min())) if frames.size else 0.5
        low, high = (frames.min() - pad, frames.max() + pad) if frames.size else (0.0, 1.0)
        self.main.set_xlim(low, high)
        self.title.set_text(f"object {object}")
        self.canvas.restore_region(self._backgrounds[shown])
        for artist in self._shading + self._dynamic:
            self.figure.draw_artist(artist)
        left, bottom, width, height = self.MAIN
        lower_bottom = self.LOWER[1]
        return {
            "first": float(low),
            "last": float(high),
            "left": left,
            "right": left + width,
            "top": 1.0 - (bottom + height),
            "bottom": 1.0 - lower_bottom,
        }

    def _shade(self, stretches):
        """The good stretches shaded green on both panels, one collection a panel (an
        ``axvspan`` a stretch cost most of the drawing of an object with many stretches)."""
        from matplotlib.collections import PolyCollection

        if not len(stretches):
            return []
        spans = [
            [(first - 0.5, 0.0), (first - 0.5, 1.0), (last + 0.5, 1.0), (last + 0.5, 0.0)]
            for first, last in stretches
        ]
        shading = []
        for ax in (self.main, self.lower):
            collection = PolyCollection(
                spans,
                transform=ax.get_xaxis_transform(),  # x in frames, y from the panel's foot
                facecolors="tab:green",
                alpha=0.15,
                linewidths=0,
                animated=True,
            )
            ax.add_collection(collection, autolim=False)
            shading.append(collection)
        return shading

    def release(self):
        """Make every artist an ordinary one again, so that drawing the figure anew (in a
        notebook, ``savefig``) shows the curves; the canvas is not drawn on after that."""
        for artist in self._shading + self._dynamic:
            artist.set_animated(False)
        for legend in self._legends.values():
            # the legend of the last draw stays; the others go
            if legend is not self._shown_legend:
                legend.remove()
        self._shown_legend.set_animated(False)
        return self.figure

    def save(self, path):
        """Write the figure drawn last as an RGB PNG (the figure's exact pixel size) to a path
        or a binary file."""
        data = _png_bytes(np.asarray(self.canvas.buffer_rgba())[..., :3])
        if hasattr(path, "write"):
            path.write(data)
        else:
            with open(path, "wb") as file:
                file.write(data)


def _png_bytes(pixels, *, level=3):
    """An RGB uint8 picture (H, W, 3) as a PNG file's bytes: rows unfiltered, deflated at
    zlib ``level``.

    Pillow tries the five PNG row filters on every row and keeps the best, most of its time on
    a plot; a plot is mostly runs of one colour, which deflate as small unfiltered (the curves
    of the demo: a third of Pillow's time, files 3 % smaller than its default).
    """
    pixels = np.asarray(pixels, dtype=np.uint8)
    if pixels.ndim != 3 or pixels.shape[2] != 3:
        raise ValueError(f"expected an RGB picture (H, W, 3), got shape {pixels.shape}")
    height, width = pixels.shape[:2]
    rows = np.zeros((height, 1 + 3 * width), dtype=np.uint8)  # each row: filter 0, then RGB
    rows[:, 1:] = pixels.reshape(height, 3 * width)
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8 bits, RGB, no interlace

    def chunk(kind, body):
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    return b"".join(
        (
            b"\x89PNG\r\n\x1a\n",
            chunk(b"IHDR", header),
            chunk(b"IDAT", zlib.compress(rows.tobytes(), level)),
            chunk(b"IEND", b""),
        )
    )


def plot_series(
    consistency,
    object,
    *,
    threshold=THRESHOLD,
    min_frames=MIN_FRAMES,
    weak=False,
    ax=None,
    path=None,
):
    """Plot max_consistency against frame number for one object (the paper's figures 3 and 10).

    The threshold is drawn as a horizontal line and the good stretches (see
    :meth:`Consistency.good_stretches`) are shaded green. Frames in which the object is absent
    leave a gap in the curves.

    Parameters
    ----------
    consistency : Consistency
        The result of :func:`segconsist.consistency`.
    object : int
        The object (label of A) to plot.
    threshold : float, optional
        Consistency a good frame must exceed. Default 0.33.
    min_frames : int, optional
        Shortest good stretch that is shaded. Default 5.
    weak : bool, optional
        Also draw the weak test as in figure 10, each curve only where it differs from the
        best segment (which stays solid black), so that the plot shows what the unions add:
        the exact best union of any segments (dash-dot), the best union M_k of the k best
        (dotted), and the best two segments (dashed; in a thin panel of its own below the
        curve when the figure is drawn here, with a note on what it includes). Default False.
    ax : matplotlib.axes.Axes, optional
        Draw into these axes (one panel); default a new figure of 800 x 420 pixels at 100 dpi
        (with ``weak``, the two panels of :class:`CurveCanvas`).
    path : str or path-like, optional
        Also save the figure there as PNG.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (``ax.figure`` when ``ax`` is given).

    Raises
    ------
    KeyError
        If the object appears in no frame.
    ImportError
        If matplotlib is not installed.

    References
    ----------
    .. [1] ``docs/method.md``, "Reading the curves".

    Examples
    --------
    >>> c = segconsist.consistency(a, b)  # doctest: +SKIP
    >>> plot_series(c, 7, weak=True, path="object7.png")  # doctest: +SKIP
    """
    if ax is None and weak:
        canvas = CurveCanvas(consistency, threshold=threshold, min_frames=min_frames)
        canvas.draw(object)
        if path is not None:
            canvas.save(path)
        return canvas.release()
    rows = consistency.series(object)
    stretches = consistency.good_stretches(threshold, min_frames=min_frames)
    stretches = stretches[stretches["object"].to_numpy() == object]
    if ax is None:
        fig = _figure((CurveCanvas.WIDTH, CurveCanvas.HEIGHT))
        ax = fig.add_subplot()
    else:
        fig = ax.figure

    frames, gap = _frames_and_gaps(consistency, rows, object)

    def with_gaps(values):
        return np.insert(np.asarray(values, dtype=np.float64), gap, np.nan)

    x = with_gaps(frames)
    best = rows["max_consistency"].to_numpy(dtype=np.float64)
    for first, last in zip(stretches["first_frame"], stretches["last_frame"]):
        ax.axvspan(first - 0.5, last + 0.5, color="tab:green", alpha=0.15, linewidth=0)
    ax.axhline(
        threshold,
        color="0.4",
        linestyle=(0, (4, 3)),
        linewidth=0.8,
        label=f"threshold {threshold:g}",
    )
    ax.plot(x, with_gaps(best), color="k", linestyle="-", linewidth=1.2, label="best segment")
    if weak:
        for column, colour, style, width, label in (
            ("consistency_k2", "tab:blue", "--", 1.0, "best two"),
            ("consistency_best_prefix", "tab:red", ":", 1.4, "best union of the k best"),
            ("consistency_best_union", "tab:purple", "-.", 0.9, "best union (exact)"),
        ):
            ax.plot(
                x,
                with_gaps(_where_different(rows[column], best)),
                color=colour,
                linestyle=style,
                linewidth=width,
                label=label,
            )
    ax.set_ylim(0.0, 1.02)
    if frames.size:
        ax.set_xlim(frames.min() - 0.5, frames.max() + 0.5)
    ax.set_xlabel("frame")
    ax.set_ylabel("consistency (IoU)")
    ax.set_title(f"object {object}")
    # outside the axes: the curves fill the whole height
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)
    fig.tight_layout()
    _save(fig, path)
    return fig


def _as_rgb(image, shape):
    """The frame as an (H, W, 3) float image in [0, 1]; grey when there is no image."""
    if image is None:
        return np.full(shape + (3,), 0.5)
    image = np.asarray(image)
    if (
        image.shape[:2] != shape
        or image.ndim not in (2, 3)
        or (image.ndim == 3 and image.shape[2] not in (3, 4))
    ):
        raise ValueError(
            f"image has shape {image.shape}; expected {shape} (grey) or {shape + (3,)} (RGB) "
            "to match the label frames"
        )
    image = image.astype(np.float64)
    if image.ndim == 3:
        image = image[..., :3]
    low, high = np.nanmin(image), np.nanmax(image)
    image = (image - low) / (high - low) if high > low else np.zeros_like(image)
    return np.repeat(image[..., None], 3, axis=2) if image.ndim == 2 else image


def _position_of(frame, frame_numbers, n_frames):
    """The position in a stack of frame number ``frame``."""
    numbers = np.arange(n_frames) if frame_numbers is None else np.asarray(frame_numbers)
    if numbers.shape != (n_frames,):
        raise ValueError(
            f"frame_numbers must hold one number per frame of the stacks ({n_frames}); "
            f"got shape {numbers.shape}"
        )
    where = np.flatnonzero(numbers == frame)
    if not where.size:
        span = f"{numbers.min()}–{numbers.max()}" if numbers.size else "none"
        raise ValueError(
            f"frame {frame} is not in the stacks (their frame numbers: {span}); frame= is a "
            "frame number as in the table, not a position"
        )
    return int(where[0])


def plot_overlay(
    image,
    a,
    b,
    object,
    *,
    frame=None,
    frame_numbers=None,
    all_segments=False,
    background_b=0,
    margin=16,
    path=None,
):
    """A crop around one object with the two segmentations overlaid (figures 2, 4 and 9).

    By default A_i is green, the best-matching segment B_j red, and their intersection blue, over
    a grey version of the frame. With ``all_segments`` every segment that overlaps A_i gets its
    own colour and A_i is outlined in green instead (figure 4).

    Parameters
    ----------
    image : array_like or None
        The video frame, grey (H, W) or RGB(A) (H, W, 3|4), or a stack of them when ``frame``
        is given; ``None`` draws on a plain grey background.
    a, b : array_like of int or bool
        The label frames (H, W), or stacks (T, H, W) with ``frame`` selecting one.
    object : int
        The label of A to show.
    frame : int, optional
        With stacks: the frame to show, by its frame number as in ``Consistency.table``
        (the stacks' positions are numbered 0..T-1 unless ``frame_numbers`` says otherwise,
        as :func:`segconsist.consistency` numbers them).
    frame_numbers : array_like of int, optional
        The frame number of each position of the stacks (what ``frame_numbers=`` gave
        :func:`segconsist.consistency`).
    all_segments : bool, optional
        Show every overlapping segment instead of the best one. Default False.
    background_b : int, optional
        The label of B that is "no segment" (never drawn, never best). Default 0.
    margin : int, optional
        Pixels added around the object's bounding box. Default 16.
    path : str or path-like, optional
        Also save the figure there as PNG.

    Returns
    -------
    matplotlib.figure.Figure
        A 4 x 4.4 inch figure at 100 dpi (400 x 440 pixels), titled with the frame, the object,
        the best segment and its IoU.

    Raises
    ------
    ValueError
        If the object is absent from the frame, the shapes do not match, stacks are given
        without ``frame``, or ``frame`` is not one of the stacks' frame numbers.
    TypeError
        If ``margin`` or ``frame`` is not an integer.
    ImportError
        If matplotlib is not installed.

    Notes
    -----
    The best segment is found here from the two frames with the same rules as the table (IoU,
    ties to the lowest id), counting every pixel: use the same frames as for the table, without
    ``ignore``/``mask``, for the two to agree.

    References
    ----------
    .. [1] ``docs/method.md``, "Good stretches and the review list" (the crops' colours).

    Examples
    --------
    >>> c = segconsist.consistency(a, b, frame_numbers=numbers)  # doctest: +SKIP
    >>> plot_overlay(video, a, b, 7, frame=470, frame_numbers=numbers)  # doctest: +SKIP
    """
    if isinstance(margin, (bool, np.bool_)) or not isinstance(
        margin, (numbers.Integral, np.integer)
    ):
        raise TypeError(f"margin must be an integer number of pixels, got {margin!r}")
    if margin < 0:
        raise ValueError(f"margin must be non-negative, got {margin}")
    a = np.asarray(a)
    b = np.asarray(b)
    if frame is not None:
        if isinstance(frame, (bool, np.bool_)) or not isinstance(
            frame, (numbers.Integral, np.integer)
        ):
            raise TypeError(f"frame must be an integer frame number, got {frame!r}")
        if a.ndim != 3 or b.ndim != 3:
            raise ValueError(
                f"frame= needs stacks shaped (T, H, W); got a {a.shape} and b {b.shape}"
            )
        stack_shape = a.shape
        position = _position_of(frame, frame_numbers, stack_shape[0])
        a, b = a[position], b[position]
        if image is not None:
            image = np.asarray(image)
            if image.shape[: len(stack_shape)] == stack_shape:
                image = image[position]
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(
            f"a and b must be two frames of the same 2-d shape (or stacks with frame=); "
            f"got a {a.shape} and b {b.shape}"
        )
    rgb = _as_rgb(image, a.shape)

    inside = a == object
    if not inside.any():
        raise ValueError(f"object {object!r} is not in this frame")
    segments, best, best_iou = best_segment(inside, b, background_b=background_b)

    rows, cols = np.nonzero(inside)
    r0, r1 = max(0, rows.min() - margin), min(a.shape[0], rows.max() + margin + 1)
    c0, c1 = max(0, cols.min() - margin), min(a.shape[1], cols.max() + margin + 1)
    crop = (slice(r0, r1), slice(c0, c1))
    grey = rgb[crop].mean(axis=2, keepdims=True)
    picture = np.repeat(grey, 3, axis=2) * 0.6 + 0.2
    obj = inside[crop]
    seg_crop = b[crop]

    fig = _figure((4, 4.4))
    ax = fig.add_subplot()
    ax.imshow(
        blend(picture, obj, seg_crop, segments, best, all_segments=all_segments),
        interpolation="nearest",
    )
    if all_segments:
        ax.contour(obj.astype(float), levels=[0.5], colors=[GREEN], linewidths=1.5)
        title = f"object {object}: {segments.size} overlapping segments"
    else:
        match = "no segment" if best is None else f"segment {best}, IoU {best_iou:.2f}"
        title = f"object {object}: {match}"
    ax.set_title(title if frame is None else f"frame {frame}, {title}", fontsize="small")
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    _save(fig, path)
    return fig
