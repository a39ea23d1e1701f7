"""The consistency test: figure of merit, best match over time, weak test, stretches and Table 1.

Everything here is computed from the per-frame contingency tables of :class:`FrameOverlaps`
(segments of one frame are disjoint, so every union of segments is a sum of table entries); no
function in this module makes a second pass over the pixels of the frames. All frames are handled
at once on the concatenated columns with sorts and cumulative sums, never with a loop over frames.

References
----------
.. [1] ``docs/method.md`` in the segconsist repository: the figure of merit, the weak test, the
   exact best union with its proof, Table 1 and every heuristic with its default. The method
   comes from a paper on a consistency test that cross-checks the image segmentations of
   model-based vehicle tracking and optical-flow motion segmentation (on PETS 2000 and an
   inner-city intersection sequence): its equations (1) and (2), its Table 1 and its weak
   consistency test.
"""

from __future__ import annotations

import numbers

import numpy as np

from ._analysis import table1 as _table1
from ._analysis.edges import (
    EdgeRecorder,
    border_touch_rows,
    edge_coordinates,
    stack_edge_labels,
    touching_rows,
)
from ._analysis.scores import analyse, group_starts, match_columns
from ._analysis.table1 import CATEGORIES
from ._shared.arrays import is_stack, need_pandas
from ._shared.checks import (
    check_count,
    check_frame_numbers,
    check_label,
    check_nonnegative,
    check_threshold,
)
from .tables import overlap_frames

#: The paper's operating point, every default of the flag: a frame is good above THRESHOLD,
#: and a stretch counts once it lasts MIN_FRAMES frames.
THRESHOLD, MIN_FRAMES = 0.33, 5

__all__ = [
    "CATEGORIES",
    "Consistency",
    "OVERSEGMENTED",
    "SPILL_OVER",
    "border_labels",
    "consistency",
    "consistency_from_overlaps",
]

#: The categories of the paper's Table 1 (columns A to E), in the order of the table.

#: Why an object's track ended, as reported by :meth:`Consistency.summary`.

#: The kinds of stretch found by :meth:`Consistency.patterns` (``review.csv``'s ``kind`` column,
#: beside ``"critical"`` for the stretches of :meth:`Consistency.review_list`).
OVERSEGMENTED = "over-segmented"
SPILL_OVER = "spill-over"

#: Over-segmented: the exact best union beats the best segment by at least this much (the
#: report's "well above") ...
SPLIT_GAIN = 0.1
#: ... in at least this many consecutive frames (an occlusion by a pole lasts a few).
SPLIT_FRAMES = 3
#: Spill-over: the best segment's consistency at least this ...
SPILL_LOW = 0.35
#: ... and at most this ...
SPILL_HIGH = 0.65
#: ... while the unions add less than this ...
SPILL_GAIN = 0.05
#: ... in at least this many consecutive frames.
SPILL_FRAMES = 25

_VALUE_COLUMNS = (
    "max_consistency",
    "consistency_k2",
    "consistency_best_prefix",
    "consistency_best_union",
)


def _pandas():
    return need_pandas("segconsist's consistency tables need pandas")


# --------------------------------------------------------------------------------------------
# Argument checks
# --------------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------------
# Which objects touch the edge of the image or of the mask
# --------------------------------------------------------------------------------------------


def border_labels(frame, *, mask=None, background=0):
    """Labels of one frame of A that touch the image border or the edge of the mask.

    A pixel is on the edge when it is counted (inside ``mask``) and one of its ``2 * ndim`` axis
    neighbours lies outside the image or outside the mask. Only edge pixels are read, so this is
    cheap next to the contingency table; the command line and dask layers call it per frame to
    build the ``border_touch`` argument of :func:`consistency_from_overlaps`.

    Parameters
    ----------
    frame : array_like of int or bool
        One label image of segmentation A (any ndim >= 1).
    mask : array_like of bool, optional
        The region of interest, same shape as ``frame``. Without it, the edge is the image border.
    background : int, optional
        The label of A that means "no object"; it is left out of the result. Default 0.

    Returns
    -------
    numpy.ndarray
        The sorted unique labels (``frame``'s dtype) found on the edge.

    Raises
    ------
    TypeError
        If ``background`` is not an integer.
    ValueError
        If ``mask`` does not have the frame's shape, or ``frame`` is 0-dimensional.

    Examples
    --------
    >>> import numpy as np
    >>> frame = np.array([[0, 0, 0, 0],
    ...                   [0, 1, 1, 0],
    ...                   [2, 2, 0, 0]])
    >>> border_labels(frame)
    array([2])
    """
    background = check_label(background, "background")
    frame = np.asarray(frame)
    if frame.ndim == 0:
        raise ValueError("frame must have at least one dimension, got a scalar")
    values = frame[edge_coordinates(frame.shape, mask)]
    return np.unique(values[values != background])


def _windows(stack, window_bytes=64 << 20):
    """The frames of a stack that is not in memory (zarr, HDF5), read a window at a time."""
    shape = tuple(stack.shape)
    frame_bytes = max(1, int(np.prod(shape[1:], dtype=np.int64)) * np.dtype(stack.dtype).itemsize)
    step = max(1, window_bytes // frame_bytes)
    for t0 in range(0, shape[0], step):
        yield from np.asarray(stack[t0 : t0 + step])


# --------------------------------------------------------------------------------------------
# The figure of merit from the concatenated contingency tables
# --------------------------------------------------------------------------------------------


def _frame_count(fo):
    return len(np.asarray(fo.label_offsets_a)) - 1


# --------------------------------------------------------------------------------------------
# Public constructors
# --------------------------------------------------------------------------------------------


def consistency_from_overlaps(
    frame_overlaps,
    *,
    background_a=0,
    background_b=0,
    frame_numbers=None,
    frame_shape=None,
    border_touch=None,
):
    """The consistency test from contingency tables that are already computed.

    For callers that build the :class:`FrameOverlaps` themselves (the command line reading frames
    from disk, the dask layer merging blocks). :func:`consistency` is this function plus the
    kernel and the border detection.

    Parameters
    ----------
    frame_overlaps : FrameOverlaps
        The per-frame contingency tables of A against B (any object with FrameOverlaps'
        concatenated columns: ``labels_a``, ``areas_a``, ``label_frames_a``, ``label_offsets_a``,
        ``areas_b``, ``pairs_a``, ``pairs_b``, ``intersections``, ``index_a``, ``index_b``).
    background_a : int, optional
        The label of A that means "no object"; it gets no row. Default 0.
    background_b : int, optional
        The label of B that means "no segment". Its pixels still count in the object's area
        |A_i| (they belong to the object), they just match no segment. To leave pixels out of
        every count, pass their label in ``ignore_b`` to the kernel instead. Default 0.
    frame_numbers : array_like of int, optional
        The frame number to report for each of the T frames (e.g. the file numbers of a
        sequence that starts at 300). Default ``0..T-1``. Runs of consecutive frames are always
        judged by position in the sequence, not by these numbers.
    frame_shape : tuple of int, optional
        The shape of one frame, kept as :attr:`Consistency.frame_shape` for reports.
    border_touch : optional
        Which objects touch the image border or the mask edge, in one of two forms: a bool array
        aligned with ``frame_overlaps.labels_a``; or a sequence of T label arrays, the labels of A
        on the edge of frame t (see :func:`border_labels`). Default: no object touches it (the
        "other" category then only sees area drops, and no track "left the field of view").

    Returns
    -------
    Consistency

    Raises
    ------
    TypeError
        If a background is not an integer, or ``frame_numbers`` or ``border_touch`` has the wrong
        type.
    ValueError
        If ``frame_numbers`` or ``border_touch`` does not have one entry per frame (or per label).

    See Also
    --------
    consistency : the same from two stacks of frames.

    References
    ----------
    .. [1] ``docs/method.md``: the figure of merit and the weak test (the source paper's
       equations (1) and (2) and its weak consistency test).

    Examples
    --------
    >>> import numpy as np
    >>> import segconsist
    >>> a = np.array([[[0, 1, 1, 0]]])
    >>> b = np.array([[[2, 2, 2, 2]]])
    >>> fo = segconsist.overlap_frames(a, b)
    >>> c = segconsist.consistency_from_overlaps(fo, frame_numbers=[300])
    >>> c.table[["frame", "object", "max_consistency"]]
       frame  object  max_consistency
    0    300       1              0.5
    """
    background_a = check_label(background_a, "background_a")
    background_b = check_label(background_b, "background_b")
    n_frames = _frame_count(frame_overlaps)
    frame_numbers = check_frame_numbers(frame_numbers, n_frames)
    touching = border_touch_rows(border_touch, frame_overlaps, n_frames)
    return _result(frame_overlaps, background_a, background_b, frame_numbers, touching, frame_shape)


def _result(fo, background_a, background_b, frame_numbers, touching, frame_shape):
    """The analysis of checked tables, wrapped in a :class:`Consistency`."""
    table, frame_index, pairs = analyse(fo, background_a, background_b, frame_numbers, touching)
    return Consistency(
        table,
        frame_index=frame_index,
        pairs=pairs,
        frame_numbers=frame_numbers,
        frame_shape=None if frame_shape is None else tuple(int(n) for n in frame_shape),
        background_a=background_a,
        background_b=background_b,
    )


def consistency(
    a,
    b,
    *,
    background_a=0,
    background_b=0,
    ignore_a=(),
    ignore_b=(),
    mask=None,
    threads=None,
    frame_numbers=None,
):
    """How well the objects of A agree with the segments of B, frame by frame.

    For every frame t and every object i of A present in t, the figure of merit (eq. 1 of [1]_)
    ``consistency(i, j) = |A_i & B_j| / |A_i | B_j|`` against every overlapping segment j of B,
    its maximum over j (eq. 2), and the weak test of section 6: the IoU of A_i with the union of
    the two best segments, with the best union of the k best (IoU order), and with the exact best
    union of any segments.

    Parameters
    ----------
    a, b : array_like or iterable of array_like
        Two stacks shaped (T, ...) of integer or bool label images, or two equally long iterables
        of frames (read once), as for :func:`overlap_frames`. A holds the objects (ids persist
        over frames), B the segments (labels need not persist).
    background_a : int, optional
        The label of A that is "no object". Default 0.
    background_b : int, optional
        The label of B that is "no segment": its pixels count in |A_i| but match no segment
        (the image border and untextured areas that B leaves unsegmented). Default 0.
    ignore_a, ignore_b : sequence of int, optional
        Labels whose pixels are left out of every count, as in :func:`overlap_frames`.
    mask : array_like of bool, optional
        Region of interest: one frame-shaped mask for all frames, or a (T, ...) stack. Pixels
        outside it are left out of every count, and its edge counts as border for the "other"
        category.
    threads : int, optional
        Threads for the kernel (default: all cores).
    frame_numbers : array_like of int, optional
        Frame numbers to report instead of ``0..T-1``.

    Returns
    -------
    Consistency
        Its :attr:`~Consistency.table` has one row per (frame, object); empty for no frames
        (a (0, ...) stack or empty iterables).

    Raises
    ------
    TypeError
        If a background is not an integer, or the frames are not integer or bool arrays.
    ValueError
        If the stacks or the mask do not fit together.

    Notes
    -----
    Whether an object touches the border is read from the edge pixels of A only: the image border
    without a mask, else the mask pixels next to a masked-out pixel or the image border (with a
    per-frame mask, one pass over the boolean mask finds its edges). Ties for the best segment go
    to the lowest segment id. Objects without any overlapping segment get ``max_consistency`` 0
    and a missing (``<NA>``) ``best_segment``.

    References
    ----------
    .. [1] ``docs/method.md``: the figure of merit and the weak test (the source paper's
       equations (1) and (2) and its weak consistency test).

    Examples
    --------
    Object 1 has three pixels: segment 2 covers two of them, segment 3 the third and one more.

    >>> import numpy as np
    >>> import segconsist
    >>> a = np.array([[[1, 1, 1, 0]]])
    >>> b = np.array([[[2, 2, 3, 3]]])
    >>> c = segconsist.consistency(a, b, background_b=0)
    >>> row = c.table.iloc[0]
    >>> float(row.max_consistency), int(row.best_segment), float(row.consistency_best_union)
    (0.6666666666666666, 2, 0.75)
    """

    background_a = check_label(background_a, "background_a")
    background_b = check_label(background_b, "background_b")
    options = dict(ignore_a=ignore_a, ignore_b=ignore_b, threads=threads)
    if isinstance(a, np.ndarray) and is_stack(b):
        # the kernel validates shapes, dtypes and the mask first; then one gather reads the
        # edge pixels of every frame
        fo = overlap_frames(a, b, mask=mask, **options)
        frames, labels = stack_edge_labels(
            a, None if mask is None else np.asarray(mask), background_a
        )
        frame_shape = a.shape[1:]
    else:
        # streams, and stacks that are not in memory: the frames pass the recorder on their way
        # to the kernel, so each is read once
        recorder = EdgeRecorder(background_a, mask if mask is None or is_stack(mask) else None)
        masks_follow = mask is not None and not is_stack(mask)
        frames_a = _windows(a) if is_stack(a) else a
        if is_stack(a) and is_stack(b):
            b = _windows(b)
        fo = overlap_frames(
            recorder.frames_of(frames_a, masks_follow=masks_follow),
            b,
            mask=recorder.masks_of(mask) if masks_follow else mask,
            **options,
        )
        frames, labels = recorder.result(np.asarray(fo.labels_a).dtype)
        frame_shape = recorder.frame_shape
    n_frames = _frame_count(fo)
    touching = touching_rows(np.asarray(fo.labels_a), np.asarray(fo.label_frames_a), frames, labels)
    frame_numbers = check_frame_numbers(frame_numbers, n_frames)
    return _result(fo, background_a, background_b, frame_numbers, touching, frame_shape)


# --------------------------------------------------------------------------------------------
# Runs of frames
# --------------------------------------------------------------------------------------------


def _check_fraction(value, name):
    """A finite real number in [0, 1], as a float; else the error names ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    return float(value)


def _runs(objects, frame_index, flag):
    """Maximal runs of rows (sorted by object, frame) with consecutive frames and equal flag."""
    n = flag.size
    if n == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    new = np.ones(n, dtype=bool)
    new[1:] = (
        (objects[1:] != objects[:-1])
        | (frame_index[1:] != frame_index[:-1] + 1)
        | (flag[1:] != flag[:-1])
    )
    starts = np.flatnonzero(new)
    return starts, np.diff(np.append(starts, n))


class Consistency:
    """The consistency test over a sequence: one row per (frame, object), and its readings.

    Made by :func:`consistency` or :func:`consistency_from_overlaps`, not directly.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per frame and object of A present in the frame, sorted by frame then object.
        Columns:

        ``frame``
            Frame number (int64).
        ``object``
            Object id (A's dtype).
        ``area``
            |A_i|: counted pixels of the object, including those on B's background.
        ``best_segment``
            The segment j with the highest IoU; ties go to the lowest id; ``<NA>`` when no
            segment overlaps the object (pandas nullable integer of B's dtype, bool as UInt8).
        ``max_consistency``
            Eq. (2): the highest IoU of A_i with one segment; 0 without overlapping segments.
        ``n_overlapping``
            Number of segments (not B's background) that share a pixel with A_i.
        ``consistency_k2``
            IoU of A_i with M_2, the union of the two best segments (IoU order); with a single
            overlapping segment M_2 = M_1.
        ``best_prefix_k``, ``consistency_best_prefix``
            The k (smallest on ties) whose union M_k of the k best segments has the highest IoU
            with A_i, and that IoU: the paper's weak test. k = 0 without segments.
        ``best_union_size``, ``consistency_best_union``
            The exact best union over all subsets of the overlapping segments: its number of
            segments (smallest on ties) and its IoU. It is a prefix of the segments ordered by the
            fraction of each segment inside A_i, so it costs one sort.
        ``touches_border``
            Whether the object has a pixel on the image border or the mask's edge in this frame.

        Always ``max_consistency <= consistency_best_prefix <= consistency_best_union``;
        ``consistency_k2`` lies below ``consistency_best_prefix`` and may fall below
        ``max_consistency`` when the second segment adds more outside A_i than inside.
    frame_numbers : numpy.ndarray
        The reported number of each of the T frames.
    n_frames : int
        T, the number of frames in the sequence (frames without objects included).
    frame_shape : tuple of int or None
        The shape of one frame, when known.
    background_a, background_b : int
        The background labels the table was computed with.
    """

    def __init__(
        self, table, *, frame_index, pairs, frame_numbers, frame_shape, background_a, background_b
    ):
        self.table = table
        self.frame_numbers = frame_numbers
        self.n_frames = len(frame_numbers)
        self.frame_shape = frame_shape
        self.background_a = background_a
        self.background_b = background_b
        self._frame_index = frame_index
        self._pairs = pairs
        self._pairs_table = None

    def __repr__(self):
        objects = self.table["object"].nunique()
        return (
            f"<Consistency: {self.n_frames} frames, {objects} objects, "
            f"{len(self.table)} (frame, object) rows>"
        )

    def __len__(self):
        return len(self.table)

    @property
    def objects(self):
        """numpy.ndarray: the sorted ids of all objects seen in any frame."""
        return np.unique(self.table["object"].to_numpy())

    @property
    def pairs(self):
        """pandas.DataFrame: every overlapping (frame, object, segment) with its counts and IoU.

        Columns ``frame``, ``object``, ``segment``, ``intersection``, ``area`` (|A_i|),
        ``segment_area`` (|B_j|), ``iou``; sorted by frame, object, segment.
        """
        if self._pairs_table is None:
            pd = _pandas()
            p = self._pairs
            inter = p["intersection"]
            self._pairs_table = pd.DataFrame(
                {
                    "frame": self.frame_numbers[p["frame_index"]],
                    "object": p["object"],
                    "segment": p["segment"],
                    "intersection": inter,
                    "area": p["area"],
                    "segment_area": p["segment_area"],
                    "iou": inter / (p["area"] + p["segment_area"] - inter),
                }
            )
        return self._pairs_table

    def series(self, object):
        """One object's rows over the frames it is present in, in frame order.

        Parameters
        ----------
        object : int
            The object id (label of A).

        Returns
        -------
        pandas.DataFrame
            The object's rows of :attr:`table`, indexed by frame number.

        Raises
        ------
        KeyError
            If the object appears in no frame.

        Examples
        --------
        >>> c.series(1)["max_consistency"]  # doctest: +SKIP
        """
        rows = self.table["object"].to_numpy() == object
        if not rows.any():
            raise KeyError(
                f"object {object!r} appears in no frame; objects are {self.objects.tolist()}"
            )
        return self.table[rows].set_index("frame", drop=False).rename_axis(None)

    # ---------------------------------------------------------------------------- stretches

    def _by_object(self):
        """Row order sorting the table by (object, frame position)."""
        return np.lexsort((self._frame_index, self.table["object"].to_numpy()))

    def _value_column(self, column):
        if column not in _VALUE_COLUMNS:
            raise ValueError(f"column must be one of {', '.join(_VALUE_COLUMNS)}; got {column!r}")
        return self.table[column].to_numpy()

    def _in_good_stretch(self, threshold, min_frames, column):
        """Bool per table row: inside a run of >= min_frames consecutive frames above threshold."""
        threshold = check_threshold(threshold)
        min_frames = check_count(min_frames, "min_frames")
        values = self._value_column(column)
        order = self._by_object()
        objects = self.table["object"].to_numpy()[order]
        frame_index = self._frame_index[order]
        flag = values[order] > threshold
        starts, lengths = _runs(objects, frame_index, flag)
        good = np.zeros(len(values), dtype=bool)
        good[order] = np.repeat(flag[starts] & (lengths >= min_frames), lengths)
        return good

    def _stretch_table(self, rows_flag, values):
        """Runs of consecutive frames per object where ``rows_flag`` holds."""
        pd = _pandas()
        order = self._by_object()
        order = order[rows_flag[order]]
        objects = self.table["object"].to_numpy()[order]
        frame_index = self._frame_index[order]
        starts, lengths = _runs(objects, frame_index, np.ones(order.size, dtype=bool))
        ends = starts + lengths - 1
        vals = values[order]
        if order.size:
            mean = np.add.reduceat(vals, starts) / lengths
            minimum = np.minimum.reduceat(vals, starts)
        else:
            mean = minimum = np.zeros(0)
        return pd.DataFrame(
            {
                "object": objects[starts],
                "first_frame": self.frame_numbers[frame_index[starts]],
                "last_frame": self.frame_numbers[frame_index[ends]],
                "n_frames": lengths.astype(np.int64),
                "mean_consistency": mean,
                "min_consistency": minimum,
            }
        )

    def good_stretches(
        self, threshold=THRESHOLD, *, min_frames=MIN_FRAMES, column="max_consistency"
    ):
        """Per object, the runs of consecutive frames where both segmentations agree.

        A run is good when ``column > threshold`` in at least ``min_frames`` consecutive frames
        of the sequence (a frame where the object is absent breaks the run), as for Table 1,
        column A, of [1]_.

        Parameters
        ----------
        threshold : float, optional
            The consistency a frame must exceed. Default 0.33, the paper's value.
        min_frames : int, optional
            The shortest run that counts. Default 5 (the paper says only "a number of
            consecutive frames").
        column : str, optional
            Which figure to test: ``"max_consistency"`` (default, eq. 2) or a weak-test column
            (``"consistency_k2"``, ``"consistency_best_prefix"``, ``"consistency_best_union"``).

        Returns
        -------
        pandas.DataFrame
            One row per stretch, sorted by object then first frame: ``object``, ``first_frame``,
            ``last_frame`` (inclusive frame numbers), ``n_frames``, ``mean_consistency``,
            ``min_consistency``.

        Raises
        ------
        TypeError, ValueError
            If ``threshold`` or ``min_frames`` is not a finite number / positive integer, or
            ``column`` is not a consistency column.

        References
        ----------
        .. [1] ``docs/method.md``, "Good stretches" and "Table 1" (the source paper's Table 1).

        Examples
        --------
        >>> c.good_stretches(0.33, min_frames=10)  # doctest: +SKIP
        """
        good = self._in_good_stretch(threshold, min_frames, column)
        return self._stretch_table(good, self._value_column(column))

    def review_list(self, threshold=THRESHOLD, *, min_frames=MIN_FRAMES, column="max_consistency"):
        """The critical stretches a person should look at, longest first.

        The complement of :meth:`good_stretches`: per object, each maximal run of consecutive
        frames in which the object is present but not inside a good stretch.

        Parameters
        ----------
        threshold, min_frames, column
            As for :meth:`good_stretches`.

        Returns
        -------
        pandas.DataFrame
            Columns as for :meth:`good_stretches`, sorted by ``n_frames`` descending, then object
            and first frame; the index counts from 0.

        Examples
        --------
        >>> c.review_list().head(10)  # doctest: +SKIP
        """
        good = self._in_good_stretch(threshold, min_frames, column)
        stretches = self._stretch_table(~good, self._value_column(column))
        order = np.lexsort(
            (
                stretches["first_frame"].to_numpy(),
                stretches["object"].to_numpy(),
                -stretches["n_frames"].to_numpy(),
            )
        )
        return stretches.iloc[order].reset_index(drop=True)

    def patterns(
        self,
        threshold=0.33,
        *,
        min_frames=5,
        column="max_consistency",
        split_gain=SPLIT_GAIN,
        split_frames=SPLIT_FRAMES,
        spill_low=SPILL_LOW,
        spill_high=SPILL_HIGH,
        spill_gain=SPILL_GAIN,
        spill_frames=SPILL_FRAMES,
    ):
        """Stretches outside the critical ones whose curves still tell of a problem of B.

        Two of the shapes of "Reading the curves" in [1]_, looked for in the frames that are
        inside good stretches (the critical stretches are :meth:`review_list`'s):

        ``"over-segmented"``
            At least ``split_frames`` consecutive frames in which the exact best union of
            segments beats the best segment by ``split_gain`` or more: B cuts the object into
            pieces and the weak test repairs it.
        ``"spill-over"``
            At least ``spill_frames`` consecutive frames in which the best segment's consistency
            lies in [``spill_low``, ``spill_high``] and the best union adds less than
            ``spill_gain``: one segment covers the object but reaches past it.

        Parameters
        ----------
        threshold, min_frames, column
            The good-stretch test, as for :meth:`good_stretches`.
        split_gain, split_frames : float, int
            The over-segmentation test (defaults ``SPLIT_GAIN`` 0.1, ``SPLIT_FRAMES`` 3).
        spill_low, spill_high, spill_gain, spill_frames : float, float, float, int
            The spill-over test (defaults ``SPILL_LOW`` 0.35, ``SPILL_HIGH`` 0.65,
            ``SPILL_GAIN`` 0.05, ``SPILL_FRAMES`` 25).

        Returns
        -------
        pandas.DataFrame
            Columns ``object``, ``first_frame``, ``last_frame``, ``n_frames``,
            ``mean_consistency``, ``min_consistency`` (of ``column``, as for
            :meth:`review_list`), ``mean_best_union`` and ``kind``; the over-segmented
            stretches first, then the spill-over ones, each longest first.

        Raises
        ------
        TypeError, ValueError
            If a threshold is not a finite number in [0, 1] or a run length not a positive
            integer, or ``column`` is not a consistency column.

        References
        ----------
        .. [1] ``docs/method.md``, "Reading the curves" and "Patterns outside the critical
           stretches".

        Examples
        --------
        >>> c.patterns(split_gain=0.3)  # doctest: +SKIP
        """
        pd = _pandas()
        gains = {
            name: _check_fraction(value, name)
            for name, value in (
                ("split_gain", split_gain),
                ("spill_low", spill_low),
                ("spill_high", spill_high),
                ("spill_gain", spill_gain),
            )
        }
        split_frames = check_count(split_frames, "split_frames")
        spill_frames = check_count(spill_frames, "spill_frames")
        good = self._in_good_stretch(threshold, min_frames, column)
        best = self.table["max_consistency"].to_numpy()
        union = self.table["consistency_best_union"].to_numpy()
        gain = union - best
        split = good & (gain >= gains["split_gain"])
        spill = (
            good
            & (best >= gains["spill_low"])
            & (best <= gains["spill_high"])
            & (gain < gains["spill_gain"])
        )
        found = [
            self._long_runs(split, split_frames, OVERSEGMENTED, column),
            self._long_runs(spill, spill_frames, SPILL_OVER, column),
        ]
        return pd.concat(found, ignore_index=True)

    def _long_runs(self, flag, shortest, kind, column):
        """The runs of ``flag`` of at least ``shortest`` frames, longest first, with ``kind``."""
        stretches = self._stretch_table(flag, self._value_column(column))
        union = self.table["consistency_best_union"].to_numpy()
        stretches["mean_best_union"] = self._stretch_table(flag, union)["mean_consistency"]
        stretches = stretches[stretches["n_frames"].to_numpy() >= shortest]
        order = np.lexsort(
            (
                stretches["first_frame"].to_numpy(),
                stretches["object"].to_numpy(),
                -stretches["n_frames"].to_numpy(),
            )
        )
        stretches = stretches.iloc[order].reset_index(drop=True)
        stretches["kind"] = kind
        return stretches

    # ---------------------------------------------------------------------------- Table 1

    def classify(
        self,
        speed=None,
        *,
        threshold=THRESHOLD,
        min_frames=MIN_FRAMES,
        standing_speed=0.5,
        change=0.25,
        window=9,
        area_drop=0.3,
        column="max_consistency",
    ):
        """The paper's Table 1 category of every potential tracking step (frame, object).

        Each row gets the first category that applies, in this order:

        1. ``good`` (A): inside a good stretch, see :meth:`good_stretches`.
        2. ``standing`` (B): the speed is below ``standing_speed`` (too slow to expect motion
           segments) and steady: within the centred window of ``window`` frames it varies by
           less than ``change``.
        3. ``stopping_starting`` (C): the speed is below ``standing_speed`` and varies by at least
           ``change`` within the window (the object is about to stop or start).
        4. ``other`` (E): partially visible: the object touches the image border or the mask
           edge, or its area fell below ``(1 - area_drop)`` times its largest area in the
           preceding ``window`` frames (entering occlusion, leaving the view).
        5. ``segmentation_problem`` (D): none of the above; when the speed is known it is at
           least ``standing_speed``, so a sizable consistency was to be expected.

        B and C need speeds; without them (or where a speed is missing) a row is never B or C.
        The paper assigned D and E by hand; here they are the heuristics above.

        Parameters
        ----------
        speed : pandas.DataFrame, pandas.Series or mapping, optional
            Per-object, per-frame speeds, e.g. from the tracker: a DataFrame with columns
            ``frame``, ``object``, ``speed``; a Series indexed by (frame, object); or a mapping
            from object to a Series or dict keyed by frame, to an array with one value per frame
            the object is present in (in frame order), or to one number for the whole track.
            Frame numbers as in :attr:`table`. Units are the caller's; the defaults assume image
            pixels per frame.
        threshold, min_frames, column
            The good-stretch test, as for :meth:`good_stretches`.
        standing_speed : float, optional
            Below this speed no motion segment is expected. Default 0.5 (pixels per frame: the
            flow of a slower object is hard to tell from noise).
        change : float, optional
            The speed range (max - min, same units as ``speed``) within the window that counts as
            a significant change. Default 0.25.
        window : int, optional
            Window length in frames, centred for the speed change and trailing for the area drop.
            Default 9.
        area_drop : float, optional
            Relative fall of the area that marks an object as partially visible. Default 0.3.

        Returns
        -------
        pandas.DataFrame
            Aligned with :attr:`table`: ``frame``, ``object``, the tested consistency column,
            ``speed``, ``speed_change``, ``touches_border``, ``area_dropped``, and ``category``
            (a pandas Categorical over :data:`CATEGORIES`).

        Raises
        ------
        TypeError
            If ``speed`` has an unsupported type or non-numeric values, or an option has the
            wrong type.
        ValueError
            If ``speed`` is malformed or an option is out of range.

        References
        ----------
        .. [1] ``docs/method.md``, "Good stretches" and "Table 1" (the source paper's Table 1).

        Examples
        --------
        >>> speeds = pd.DataFrame({"frame": f, "object": o, "speed": s})  # doctest: +SKIP
        >>> c.classify(speeds)["category"].value_counts()  # doctest: +SKIP
        """
        _pandas()
        standing_speed = check_nonnegative(standing_speed, "standing_speed")
        change = check_nonnegative(change, "change")
        window = check_count(window, "window")
        area_drop = check_nonnegative(area_drop, "area_drop")
        if area_drop > 1:
            raise ValueError(f"area_drop is a fraction in [0, 1], got {area_drop}")
        good = self._in_good_stretch(threshold, min_frames, column)
        return _table1.categories(
            self.table,
            good,
            _table1.speed_per_row(self.table, speed),
            self._by_object(),
            self._frame_index,
            column=column,
            standing_speed=standing_speed,
            change=change,
            window=window,
            area_drop=area_drop,
        )

    def summary(
        self,
        speed=None,
        *,
        threshold=THRESHOLD,
        min_frames=MIN_FRAMES,
        standing_speed=0.5,
        change=0.25,
        window=9,
        area_drop=0.3,
        column="max_consistency",
    ):
        """The paper's Table 1: per object its frames, how its track ended, and its categories.

        Parameters
        ----------
        speed : optional
            Per-object speeds, as for :meth:`classify`.
        threshold, min_frames, standing_speed, change, window, area_drop, column
            As for :meth:`classify`.

        Returns
        -------
        pandas.DataFrame
            Indexed by object id, then three more rows: ``"total"``, ``"percent"`` and
            ``"percent without standing"``. Columns: ``first_frame``, ``last_frame``, ``ended``
            (``"end of sequence"`` if the object is present in the last frame, ``"left field of
            view"`` if it touched the border when last seen, else ``"lost"``), ``n_frames``
            (potential tracking steps) and one count per category of :data:`CATEGORIES`.
            Percentages are rounded to one decimal; the last row leaves the standing steps out of
            the 100 % (the standing column is empty there). Counts are ints and percentages floats
            in object-dtype columns, for display; ``attrs["n_steps"]`` and
            ``attrs["n_steps_without_standing"]`` hold the two 100 % bases.

        Raises
        ------
        TypeError, ValueError
            As for :meth:`classify`.

        References
        ----------
        .. [1] ``docs/method.md``, "Table 1" (the source paper's intersection sequence: 21
           objects, 9608 steps, 11.7 % good, 28.6 % standing).

        Examples
        --------
        >>> c.summary(speeds, min_frames=10)  # doctest: +SKIP
        """
        _pandas()
        classes = self.classify(
            speed,
            threshold=threshold,
            min_frames=min_frames,
            standing_speed=standing_speed,
            change=change,
            window=window,
            area_drop=area_drop,
            column=column,
        )
        order = self._by_object()
        return _table1.table1(
            classes,
            order,
            self._frame_index,
            group_starts(classes["object"].to_numpy()[order]),
            n_frames=self.n_frames,
            frame_numbers=self.frame_numbers,
        )

    # ---------------------------------------------------------------------------- symmetric

    def symmetric(self):
        """The view from B: for each segment in each frame, its best-matching object.

        Returns
        -------
        pandas.DataFrame
            One row per (frame, segment) that overlaps at least one object: ``frame``,
            ``segment``, ``area`` (the segment's whole |B_j|), ``best_object`` (ties: lowest
            id), ``max_consistency`` and ``n_overlapping`` (objects sharing a pixel with it).

        Notes
        -----
        Only segments that share a pixel with some object appear: a segment that overlaps only
        A's background has consistency 0 with every object.

        Examples
        --------
        >>> c.symmetric().query("n_overlapping > 1")  # doctest: +SKIP
        """
        pd = _pandas()
        p = self._pairs
        frame_index = p["frame_index"]
        segment = p["segment"]
        # one group per (frame, segment); rank segments jointly to key them as int64
        values, inverse = np.unique(segment, return_inverse=True)
        key = frame_index * np.int64(max(values.size, 1)) + inverse.ravel()
        keys, first, group = np.unique(key, return_index=True, return_inverse=True)
        group = group.ravel()
        n_groups = keys.size
        out = match_columns(
            group,
            n_groups,
            p["object"],
            p["intersection"],
            p["segment_area"],
            p["area"],
            weak=False,
        )
        return pd.DataFrame(
            {
                "frame": self.frame_numbers[frame_index[first]],
                "segment": segment[first],
                "area": p["segment_area"][first],
                "best_object": out["best_label"],
                "max_consistency": out["max_consistency"],
                "n_overlapping": out["n_overlapping"],
            }
        )
