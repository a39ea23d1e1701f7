"""The consistency test: figure of merit, best match over time, weak test, stretches and Table 1.

Everything here is computed from the per-frame contingency tables of :class:`FrameOverlaps`
(segments of one frame are disjoint, so every union of segments is a sum of table entries); no
function in this module makes a second pass over the pixels of the frames. All frames are handled
at once on the concatenated columns with sorts and cumulative sums, never with a loop over frames.

References
----------
.. [1] The seed paper of segconsist: a consistency test cross-checking the image segmentations of
   model-based vehicle tracking and optical-flow motion segmentation (PETS 2000 and an inner-city
   intersection sequence); eq. (1) and (2), Table 1 and section 6 ("weak consistency test").
   Its text is kept with the project guides as ``seed-paper.txt``; ``METHOD.md`` restates it.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping

import numpy as np

__all__ = [
    "CATEGORIES",
    "Consistency",
    "border_labels",
    "consistency",
    "consistency_from_overlaps",
]

#: The categories of the paper's Table 1 (columns A to E), in the order of the table.
CATEGORIES = ("good", "standing", "stopping_starting", "segmentation_problem", "other")

#: Why an object's track ended, as reported by :meth:`Consistency.summary`.
END_REASONS = ("end of sequence", "left field of view", "lost")

_TABLE_COLUMNS = (
    "frame",
    "object",
    "area",
    "best_segment",
    "max_consistency",
    "n_overlapping",
    "consistency_k2",
    "best_prefix_k",
    "consistency_best_prefix",
    "best_union_size",
    "consistency_best_union",
    "touches_border",
)
_VALUE_COLUMNS = (
    "max_consistency",
    "consistency_k2",
    "consistency_best_prefix",
    "consistency_best_union",
)


def _pandas():
    try:
        import pandas
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(
            "segconsist's consistency tables need pandas: pip install 'segconsist[pandas]'"
        ) from error
    return pandas


# --------------------------------------------------------------------------------------------
# Argument checks
# --------------------------------------------------------------------------------------------


def _check_label(value, name):
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if not isinstance(value, (numbers.Integral, np.integer)):
        raise TypeError(f"{name} must be an integer label, got {type(value).__name__} {value!r}")
    return int(value)


def _check_threshold(threshold):
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(threshold, numbers.Real):
        raise TypeError(f"threshold must be a real number, got {threshold!r}")
    if not np.isfinite(threshold):
        raise ValueError(f"threshold must be finite, got {threshold!r}")
    return float(threshold)


def _check_count(value, name, minimum=1):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def _check_nonnegative(value, name):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and non-negative, got {value!r}")
    return float(value)


# --------------------------------------------------------------------------------------------
# Which objects touch the edge of the image or of the mask
# --------------------------------------------------------------------------------------------


def _interior(valid, lead, *, image_edge=True):
    """Valid pixels whose axis neighbours are all valid (and, with ``image_edge``,
    inside the image: the outermost pixels are then never interior).

    The first ``lead`` axes (frames) are not spatial and have no neighbours.
    """
    interior = valid.copy()
    for axis in range(lead, valid.ndim):
        before = [slice(None)] * valid.ndim
        after = [slice(None)] * valid.ndim
        before[axis] = slice(None, -1)
        after[axis] = slice(1, None)
        interior[tuple(after)] &= valid[tuple(before)]
        interior[tuple(before)] &= valid[tuple(after)]
        if not image_edge:
            continue
        first = [slice(None)] * valid.ndim
        first[axis] = 0
        interior[tuple(first)] = False
        first[axis] = -1
        interior[tuple(first)] = False
    return interior


def _edge_coordinates(frame_shape, mask):
    """Index arrays of the edge pixels of one frame: the image border, or the mask's edge."""
    if mask is None:
        valid = np.ones(frame_shape, dtype=bool)
    else:
        valid = np.asarray(mask, dtype=bool)
        if valid.shape != tuple(frame_shape):
            raise ValueError(
                f"mask has shape {valid.shape}, frames have shape {tuple(frame_shape)}"
            )
    return np.nonzero(valid & ~_interior(valid, lead=0))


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
    background = _check_label(background, "background")
    frame = np.asarray(frame)
    if frame.ndim == 0:
        raise ValueError("frame must have at least one dimension, got a scalar")
    values = frame[_edge_coordinates(frame.shape, mask)]
    return np.unique(values[values != background])


def _stack_edge_labels(a, mask, background):
    """(frame index, label) of every edge pixel of a (T, ...) stack that is not background.

    Reads only the edge pixels (a few thousand per frame) of all frames at once.
    """
    n_frames, frame_shape = a.shape[0], a.shape[1:]
    if mask is not None and np.ndim(mask) == a.ndim:
        # a mask per frame: its edge differs per frame, found in one pass over the boolean mask
        # (never over the labels)
        valid = np.asarray(mask, dtype=bool)
        if valid.shape != a.shape:
            raise ValueError(f"mask has shape {valid.shape}, the stack has shape {a.shape}")
        frames, *coordinates = np.nonzero(valid & ~_interior(valid, lead=1))
        values = a[(frames, *coordinates)]
        keep = values != background
        return frames[keep].astype(np.int64), values[keep]
    if mask is None:
        # the faces of the frame, by plain slicing (corners twice, which does no harm)
        faces = []
        for axis in range(1, a.ndim):
            for end in (0, -1):
                index = [slice(None)] * a.ndim
                index[axis] = end
                faces.append(a[tuple(index)].reshape(n_frames, -1))
        values = np.concatenate(faces, axis=1)
    else:
        coordinates = _edge_coordinates(frame_shape, mask)
        if a.flags.c_contiguous:
            flat = a.reshape(n_frames, -1)
            values = np.take(flat, np.ravel_multi_index(coordinates, frame_shape), axis=1)
        else:
            values = a[(slice(None), *coordinates)]
    frames, position = np.nonzero(values != background)
    return frames.astype(np.int64), values[frames, position]


class _EdgeRecorder:
    """Hands the frames of A on to the kernel and notes their edge labels as they pass.

    Lets :func:`consistency` read an iterable of frames (and of masks) only once. A frame and its
    mask may reach the kernel in either order; whichever comes second completes the record.
    """

    def __init__(self, background, mask):
        self.background = background
        self.frame_shape = None
        self.frames = []
        self.labels = []
        self._mask = mask  # None, one frame-shaped mask, or a (T, ...) stack
        self._coordinates = {}
        self._waiting_frames = {}
        self._waiting_masks = {}

    def frames_of(self, a, *, masks_follow):
        for t, frame in enumerate(a):
            frame = np.asarray(frame)
            if self.frame_shape is None:
                self.frame_shape = frame.shape
            if masks_follow:
                if t in self._waiting_masks:
                    self._record(t, frame, self._waiting_masks.pop(t))
                else:
                    self._waiting_frames[t] = frame
            elif self._mask is not None and np.ndim(self._mask) == frame.ndim + 1:
                self._record(t, frame, self._mask[t] if t < len(self._mask) else None)
            else:
                self._record(t, frame, self._mask, shared=True)
            yield frame

    def masks_of(self, masks):
        for t, mask in enumerate(masks):
            if t in self._waiting_frames:
                self._record(t, self._waiting_frames.pop(t), mask)
            else:
                self._waiting_masks[t] = mask
            yield mask

    def _record(self, t, frame, mask, shared=False):
        if frame.ndim == 0 or (mask is not None and np.shape(mask) != frame.shape):
            return  # the kernel reports the bad shape
        if shared:
            coordinates = self._coordinates.get(frame.shape)
            if coordinates is None:
                coordinates = self._coordinates[frame.shape] = _edge_coordinates(frame.shape, mask)
        else:
            coordinates = _edge_coordinates(frame.shape, mask)
        values = frame[coordinates]
        values = np.unique(values[values != self.background])
        self.frames.append(np.full(values.shape, t, dtype=np.int64))
        self.labels.append(values)

    def result(self, label_dtype):
        if not self.labels:
            return np.zeros(0, np.int64), np.zeros(0, label_dtype)
        return np.concatenate(self.frames), np.concatenate(self.labels).astype(label_dtype)


def _is_stack(x):
    # the same notion of "a stack" as overlap_frames: array-like and sliceable, not a list
    return (
        not isinstance(x, (list, tuple))
        and hasattr(x, "shape")
        and hasattr(x, "dtype")
        and hasattr(x, "__getitem__")
    )


def _windows(stack, window_bytes=64 << 20):
    """The frames of a stack that is not in memory (zarr, HDF5), read a window at a time."""
    shape = tuple(stack.shape)
    frame_bytes = max(1, int(np.prod(shape[1:], dtype=np.int64)) * np.dtype(stack.dtype).itemsize)
    step = max(1, window_bytes // frame_bytes)
    for t0 in range(0, shape[0], step):
        yield from np.asarray(stack[t0 : t0 + step])


def _touching_rows(labels_a, label_frames_a, frames, labels):
    """Bool per entry of the concatenated ``labels_a``: is (frame, label) among the given pairs?"""
    touching = np.zeros(len(labels_a), dtype=bool)
    if len(labels) == 0 or len(labels_a) == 0:
        return touching
    # rank labels jointly so that (frame, rank) becomes one sortable int64 key for any label dtype
    ranks_of = np.unique(
        np.concatenate([labels_a, np.asarray(labels, dtype=labels_a.dtype)]), return_inverse=True
    )
    n_values = np.int64(len(ranks_of[0]))
    inverse = ranks_of[1].ravel().astype(np.int64)
    keys_a = np.asarray(label_frames_a, dtype=np.int64) * n_values + inverse[: len(labels_a)]
    keys = np.asarray(frames, dtype=np.int64) * n_values + inverse[len(labels_a) :]
    # labels_a is sorted by frame, then label, so keys_a is sorted
    position = np.searchsorted(keys_a, keys)
    found = position < len(keys_a)
    found[found] = keys_a[position[found]] == keys[found]
    touching[position[found]] = True
    return touching


def _border_touch_argument(border_touch, fo, n_frames):
    labels_a = np.asarray(fo.labels_a)
    if border_touch is None:
        return np.zeros(len(labels_a), dtype=bool)
    if isinstance(border_touch, np.ndarray) and border_touch.dtype == bool:
        if border_touch.shape != labels_a.shape:
            raise ValueError(
                f"border_touch as a bool array must align with frame_overlaps.labels_a: "
                f"shape {border_touch.shape}, expected {labels_a.shape}"
            )
        return border_touch.copy()
    try:
        per_frame = list(border_touch)
    except TypeError:
        raise TypeError(
            "border_touch must be None, a bool array aligned with frame_overlaps.labels_a, or a "
            f"sequence of per-frame label arrays; got {type(border_touch).__name__}"
        ) from None
    if len(per_frame) != n_frames:
        raise ValueError(
            f"border_touch has {len(per_frame)} per-frame entries, frame_overlaps has {n_frames} "
            "frames"
        )
    labels = [np.asarray(entry).ravel() for entry in per_frame]
    frames = [np.full(len(entry), t, dtype=np.int64) for t, entry in enumerate(labels)]
    if not labels:
        return np.zeros(len(labels_a), dtype=bool)
    return _touching_rows(
        labels_a, np.asarray(fo.label_frames_a), np.concatenate(frames), np.concatenate(labels)
    )


# --------------------------------------------------------------------------------------------
# The figure of merit from the concatenated contingency tables
# --------------------------------------------------------------------------------------------


def _group_starts(sorted_groups):
    if sorted_groups.size == 0:
        return np.zeros(0, dtype=np.intp)
    change = np.empty(sorted_groups.size, dtype=bool)
    change[0] = True
    np.not_equal(sorted_groups[1:], sorted_groups[:-1], out=change[1:])
    return np.flatnonzero(change)


def _grouped_cumsum(values, starts, counts):
    total = np.cumsum(values)
    return total - np.repeat(total[starts] - values[starts], counts)


def _best_prefix(inter, area_other, area_own, starts, counts):
    """Per group, the best IoU of the group's object with a prefix of its (sorted) pairs.

    Returns the best value, the smallest prefix length that reaches it, and the value of every
    prefix (aligned with the pairs).
    """
    cum_inter = _grouped_cumsum(inter, starts, counts)
    cum_other = _grouped_cumsum(area_other, starts, counts)
    value = cum_inter / (area_own + cum_other - cum_inter)
    best = np.maximum.reduceat(value, starts)
    position = np.arange(value.size)
    # the first prefix reaching the maximum: ties go to the fewest segments
    first = np.minimum.reduceat(
        np.where(value == np.repeat(best, counts), position, value.size), starts
    )
    return best, first - starts + 1, value


def _match_columns(group, n_groups, label, inter, area_own, area_other, *, weak):
    """Best match and weak test per group (an object, or a segment in the symmetric view).

    ``group`` is the row of each pair, ``label`` the label of the other side, ``area_own`` the
    area of the row's own region per pair, ``area_other`` the other region's area per pair.
    """
    iou = inter / (area_own + area_other - inter)
    n_overlapping = np.bincount(group, minlength=n_groups).astype(np.int64)
    out = {
        "n_overlapping": n_overlapping,
        "best_label": np.zeros(n_groups, dtype=label.dtype),
        "has_best": n_overlapping > 0,
        "max_consistency": np.zeros(n_groups),
    }
    # by row, IoU descending, and label ascending: the tie rule is "lowest label wins"
    order = np.lexsort((label, -iou, group))
    group_s = group[order]
    starts = _group_starts(group_s)
    rows = group_s[starts]
    counts = n_overlapping[rows]
    out["best_label"][rows] = label[order][starts]
    out["max_consistency"][rows] = iou[order][starts]
    if not weak:
        return out

    best, k, prefix = _best_prefix(inter[order], area_other[order], area_own[order], starts, counts)
    k2 = np.zeros(n_groups)
    # M_2 = S_1 u S_2; with a single overlapping segment M_2 = M_1
    k2[rows] = prefix[starts + np.minimum(counts, 2) - 1]
    out["consistency_k2"] = k2
    out["best_prefix_k"] = np.zeros(n_groups, dtype=np.int64)
    out["best_prefix_k"][rows] = k
    out["consistency_best_prefix"] = np.zeros(n_groups)
    out["consistency_best_prefix"][rows] = best

    # The exact best union. Maximising sum(n) / (|A| + sum(|B| - n)) over subsets is a ratio of
    # sums: the optimum takes exactly the segments with n / (|B| - n) above the optimal value,
    # i.e. a prefix in the order of n / |B| (monotone in n / (|B| - n)). Equal fractions are
    # either all in or all out of the smallest optimal set, so the tie order does not matter.
    fraction = inter / area_other
    order = np.lexsort((label, -fraction, group))
    best, size, _ = _best_prefix(inter[order], area_other[order], area_own[order], starts, counts)
    out["best_union_size"] = np.zeros(n_groups, dtype=np.int64)
    out["best_union_size"][rows] = size
    out["consistency_best_union"] = np.zeros(n_groups)
    out["consistency_best_union"][rows] = best
    return out


def _nullable(values, has_value):
    """A pandas nullable integer array of ``values``' dtype, missing where not ``has_value``."""
    pd = _pandas()
    if values.dtype == bool:
        values = values.astype(np.uint8)
    return pd.arrays.IntegerArray(np.ascontiguousarray(values), ~has_value)


def _frame_count(fo):
    return len(np.asarray(fo.label_offsets_a)) - 1


def _analyse(fo, background_a, background_b, frame_numbers, touching):
    """Build the per-(frame, object) table and the kept pairs from a FrameOverlaps."""
    pd = _pandas()
    labels_a = np.asarray(fo.labels_a)
    areas_a = np.asarray(fo.areas_a, dtype=np.int64)
    areas_b = np.asarray(fo.areas_b, dtype=np.int64)
    label_frames = np.asarray(fo.label_frames_a, dtype=np.int64)
    pairs_a = np.asarray(fo.pairs_a)
    pairs_b = np.asarray(fo.pairs_b)

    is_object = labels_a != background_a
    row_of_label = np.cumsum(is_object, dtype=np.intp) - 1
    n_rows = int(np.count_nonzero(is_object))

    # Pixels of A_i on B's background are in |A_i| (areas_a) but match no segment; pixels of B_j
    # on A's background are in |B_j|. Only pairs of an object and a segment are kept.
    keep = (pairs_a != background_a) & (pairs_b != background_b)
    index_a = np.asarray(fo.index_a)[keep]
    index_b = np.asarray(fo.index_b)[keep]
    inter = np.asarray(fo.intersections, dtype=np.int64)[keep]
    segment = pairs_b[keep]
    row = row_of_label[index_a]
    area_object = areas_a[index_a]
    area_segment = areas_b[index_b]

    columns = _match_columns(row, n_rows, segment, inter, area_object, area_segment, weak=True)
    frame_index = label_frames[is_object]
    table = pd.DataFrame(
        {
            "frame": frame_numbers[frame_index],
            "object": labels_a[is_object],
            "area": areas_a[is_object],
            "best_segment": _nullable(columns["best_label"], columns["has_best"]),
            "max_consistency": columns["max_consistency"],
            "n_overlapping": columns["n_overlapping"],
            "consistency_k2": columns["consistency_k2"],
            "best_prefix_k": columns["best_prefix_k"],
            "consistency_best_prefix": columns["consistency_best_prefix"],
            "best_union_size": columns["best_union_size"],
            "consistency_best_union": columns["consistency_best_union"],
            "touches_border": touching[is_object],
        },
        columns=list(_TABLE_COLUMNS),
    )
    pairs = {
        "frame_index": label_frames[index_a],
        "object": pairs_a[keep],
        "segment": segment,
        "intersection": inter,
        "area": area_object,
        "segment_area": area_segment,
        "row": row,
    }
    return table, frame_index, pairs


# --------------------------------------------------------------------------------------------
# Public constructors
# --------------------------------------------------------------------------------------------


def _frame_numbers_argument(frame_numbers, n_frames):
    if frame_numbers is None:
        return np.arange(n_frames, dtype=np.int64)
    numbers_ = np.asarray(frame_numbers)
    if numbers_.ndim != 1 or numbers_.shape[0] != n_frames:
        raise ValueError(
            f"frame_numbers must be one number per frame: got shape {numbers_.shape}, "
            f"expected ({n_frames},)"
        )
    if numbers_.size and not np.issubdtype(numbers_.dtype, np.integer):
        raise TypeError(f"frame_numbers must be integers, got dtype {numbers_.dtype}")
    return numbers_.astype(np.int64)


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
    .. [1] The seed paper, eq. (1) and (2) and section 6; see the module docstring.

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
    background_a = _check_label(background_a, "background_a")
    background_b = _check_label(background_b, "background_b")
    n_frames = _frame_count(frame_overlaps)
    frame_numbers = _frame_numbers_argument(frame_numbers, n_frames)
    touching = _border_touch_argument(border_touch, frame_overlaps, n_frames)
    return _result(frame_overlaps, background_a, background_b, frame_numbers, touching, frame_shape)


def _result(fo, background_a, background_b, frame_numbers, touching, frame_shape):
    """The analysis of checked tables, wrapped in a :class:`Consistency`."""
    table, frame_index, pairs = _analyse(fo, background_a, background_b, frame_numbers, touching)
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
        Its :attr:`~Consistency.table` has one row per (frame, object).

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
    .. [1] The seed paper, eq. (1) and (2), section 6; see :mod:`segconsist.consistency`.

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
    # imported here: the analysis of precomputed tables (consistency_from_overlaps) must not need
    # the compiled core, e.g. where only tables are shipped to a worker
    from .overlap import overlap_frames

    background_a = _check_label(background_a, "background_a")
    background_b = _check_label(background_b, "background_b")
    options = dict(ignore_a=ignore_a, ignore_b=ignore_b, threads=threads)
    if isinstance(a, np.ndarray) and _is_stack(b):
        # the kernel validates shapes, dtypes and the mask first; then one gather reads the
        # edge pixels of every frame
        fo = overlap_frames(a, b, mask=mask, **options)
        frames, labels = _stack_edge_labels(
            a, None if mask is None else np.asarray(mask), background_a
        )
        frame_shape = a.shape[1:]
    else:
        # streams, and stacks that are not in memory: the frames pass the recorder on their way
        # to the kernel, so each is read once
        recorder = _EdgeRecorder(background_a, mask if mask is None or _is_stack(mask) else None)
        masks_follow = mask is not None and not _is_stack(mask)
        frames_a = _windows(a) if _is_stack(a) else a
        if _is_stack(a) and _is_stack(b):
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
    touching = _touching_rows(
        np.asarray(fo.labels_a), np.asarray(fo.label_frames_a), frames, labels
    )
    frame_numbers = _frame_numbers_argument(frame_numbers, n_frames)
    return _result(fo, background_a, background_b, frame_numbers, touching, frame_shape)


# --------------------------------------------------------------------------------------------
# Runs of frames
# --------------------------------------------------------------------------------------------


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
        threshold = _check_threshold(threshold)
        min_frames = _check_count(min_frames, "min_frames")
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

    def good_stretches(self, threshold=0.33, min_frames=5, *, column="max_consistency"):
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
        .. [1] The seed paper, section 5 and Table 1.

        Examples
        --------
        >>> c.good_stretches(0.33, min_frames=10)  # doctest: +SKIP
        """
        good = self._in_good_stretch(threshold, min_frames, column)
        return self._stretch_table(good, self._value_column(column))

    def review_list(self, threshold=0.33, min_frames=5, *, column="max_consistency"):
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

    # ---------------------------------------------------------------------------- Table 1

    def _speed_per_row(self, speed):
        """The caller's speeds aligned with the table rows (NaN where unknown)."""
        pd = _pandas()
        n = len(self.table)
        if speed is None:
            return np.full(n, np.nan)
        if isinstance(speed, pd.DataFrame):
            if {"frame", "object", "speed"} <= set(speed.columns):
                long = speed[["frame", "object", "speed"]]
            elif "speed" in speed.columns and speed.index.nlevels == 2:
                long = speed["speed"].rename_axis(["frame", "object"]).reset_index()
            else:
                raise ValueError(
                    "a speed DataFrame needs columns frame, object, speed; "
                    f"got columns {list(speed.columns)}"
                )
        elif isinstance(speed, pd.Series):
            if speed.index.nlevels != 2:
                raise ValueError("a speed Series needs a (frame, object) MultiIndex")
            long = speed.rename("speed").rename_axis(["frame", "object"]).reset_index()
        elif isinstance(speed, Mapping):
            long = self._speed_from_mapping(speed)
        else:
            raise TypeError(
                "speed must be None, a DataFrame (frame, object, speed), a Series indexed by "
                f"(frame, object), or a mapping object -> speeds; got {type(speed).__name__}"
            )
        try:
            values = np.asarray(long["speed"], dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"speeds must be numbers, got dtype {long['speed'].dtype}") from None
        if long.duplicated(["frame", "object"]).any():
            raise ValueError("speed gives more than one value for some (frame, object)")
        keys = pd.DataFrame(
            {
                "frame": self.table["frame"].to_numpy(),
                "object": self.table["object"].to_numpy().astype(np.int64),
            }
        )
        long = pd.DataFrame(
            {
                "frame": np.asarray(long["frame"]).astype(np.int64),
                "object": np.asarray(long["object"]).astype(np.int64),
                "speed": values,
            }
        )
        merged = keys.merge(long, how="left", on=["frame", "object"])
        return merged["speed"].to_numpy(dtype=np.float64, na_value=np.nan)

    def _speed_from_mapping(self, speed):
        pd = _pandas()
        objects = self.table["object"].to_numpy()
        frames = self.table["frame"].to_numpy()
        parts = []
        for obj, values in speed.items():
            if isinstance(values, pd.Series):
                part = pd.DataFrame({"frame": values.index.to_numpy(), "speed": values.to_numpy()})
            elif isinstance(values, Mapping):
                part = pd.DataFrame({"frame": list(values.keys()), "speed": list(values.values())})
            elif np.ndim(values) == 0:
                # one speed for the whole track (e.g. a parked car)
                own = frames[objects == obj]
                part = pd.DataFrame({"frame": own, "speed": np.full(own.size, float(values))})
            else:
                own = frames[objects == obj]
                values = np.asarray(values, dtype=np.float64)
                if values.shape != own.shape:
                    raise ValueError(
                        f"speed for object {obj!r} has {values.size} values, the object is "
                        f"present in {own.size} frames (pass a Series or dict keyed by frame to "
                        "give speeds for some frames only)"
                    )
                part = pd.DataFrame({"frame": own, "speed": values})
            part["object"] = obj
            parts.append(part)
        if not parts:
            return pd.DataFrame({"frame": [], "object": [], "speed": np.zeros(0)})
        return pd.concat(parts, ignore_index=True)

    def classify(
        self,
        speed=None,
        *,
        threshold=0.33,
        min_frames=5,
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
        .. [1] The seed paper, section 5 and Table 1.

        Examples
        --------
        >>> speeds = pd.DataFrame({"frame": f, "object": o, "speed": s})  # doctest: +SKIP
        >>> c.classify(speeds)["category"].value_counts()  # doctest: +SKIP
        """
        pd = _pandas()
        standing_speed = _check_nonnegative(standing_speed, "standing_speed")
        change = _check_nonnegative(change, "change")
        window = _check_count(window, "window")
        area_drop = _check_nonnegative(area_drop, "area_drop")
        if area_drop > 1:
            raise ValueError(f"area_drop is a fraction in [0, 1], got {area_drop}")
        good = self._in_good_stretch(threshold, min_frames, column)
        speeds = self._speed_per_row(speed)

        order = self._by_object()
        objects = self.table["object"].to_numpy()[order]
        frame_index = self._frame_index[order]
        n = order.size
        speed_s = speeds[order]
        area_s = self.table["area"].to_numpy()[order].astype(np.float64)

        # Windows over the rows of one object: rows are sorted by (object, frame) and frames are
        # unique per object, so every frame within h frames lies within h rows.
        half = window // 2
        high = speed_s.copy()
        low = speed_s.copy()
        for offset in range(-half, half + 1):
            if offset == 0:
                continue
            other, same = self._neighbours(objects, frame_index, offset, half)
            high[same] = np.fmax(high[same], speed_s[other])
            low[same] = np.fmin(low[same], speed_s[other])
        speed_change = np.where(np.isnan(speed_s), np.nan, high - low)

        reference = np.full(n, -np.inf)
        for lag in range(1, window + 1):
            other, same = self._neighbours(objects, frame_index, -lag, window)
            reference[same] = np.maximum(reference[same], area_s[other])
        dropped_s = area_s < (1.0 - area_drop) * reference

        slow_s = speed_s < standing_speed
        changing_s = speed_change >= change
        category_s = np.full(n, CATEGORIES.index("segmentation_problem"), dtype=np.int8)
        touches = self.table["touches_border"].to_numpy()[order]
        category_s[touches | dropped_s] = CATEGORIES.index("other")
        category_s[slow_s & changing_s] = CATEGORIES.index("stopping_starting")
        category_s[slow_s & ~changing_s] = CATEGORIES.index("standing")
        category_s[good[order]] = CATEGORIES.index("good")

        category = np.empty(n, dtype=np.int8)
        category[order] = category_s
        dropped = np.empty(n, dtype=bool)
        dropped[order] = dropped_s
        change_rows = np.empty(n)
        change_rows[order] = speed_change
        return pd.DataFrame(
            {
                "frame": self.table["frame"].to_numpy(),
                "object": self.table["object"].to_numpy(),
                column: self.table[column].to_numpy(),
                "speed": speeds,
                "speed_change": change_rows,
                "touches_border": self.table["touches_border"].to_numpy(),
                "area_dropped": dropped,
                "category": pd.Categorical.from_codes(category, categories=list(CATEGORIES)),
            }
        )

    @staticmethod
    def _neighbours(objects, frame_index, offset, reach):
        """Rows ``offset`` positions away that hold the same object within ``reach`` frames."""
        n = objects.size
        rows = np.arange(max(0, -offset), min(n, n - offset))
        other = rows + offset
        same = (objects[other] == objects[rows]) & (
            np.abs(frame_index[other] - frame_index[rows]) <= reach
        )
        return other[same], rows[same]

    def summary(self, speed=None, **options):
        """The paper's Table 1: per object its frames, how its track ended, and its categories.

        Parameters
        ----------
        speed : optional
            Per-object speeds, as for :meth:`classify`.
        **options
            ``threshold``, ``min_frames``, ``standing_speed``, ``change``, ``window``,
            ``area_drop``, ``column``, as for :meth:`classify`.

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
        .. [1] The seed paper, Table 1 (intersection sequence: 21 objects, 9608 steps, 11.7 %
           good, 28.6 % standing).

        Examples
        --------
        >>> c.summary(speeds, min_frames=10)  # doctest: +SKIP
        """
        pd = _pandas()
        classes = self.classify(speed, **options)
        order = self._by_object()
        objects = classes["object"].to_numpy()[order]
        frame_index = self._frame_index[order]
        codes = classes["category"].cat.codes.to_numpy()[order]
        touches = classes["touches_border"].to_numpy()[order]
        starts = _group_starts(objects)
        ends = np.append(starts[1:], objects.size)[: starts.size] - 1
        object_id = np.repeat(np.arange(starts.size), np.diff(np.append(starts, objects.size)))
        counts = np.zeros((starts.size, len(CATEGORIES)), dtype=np.int64)
        np.add.at(counts, (object_id, codes), 1)

        last = frame_index[ends]
        ended = np.where(
            last == self.n_frames - 1,
            END_REASONS[0],
            np.where(touches[ends], END_REASONS[1], END_REASONS[2]),
        )
        rows = {
            "first_frame": self.frame_numbers[frame_index[starts]].tolist(),
            "last_frame": self.frame_numbers[last].tolist(),
            "ended": ended.tolist(),
            "n_frames": (ends - starts + 1).tolist(),
        }
        for k, name in enumerate(CATEGORIES):
            rows[name] = counts[:, k].tolist()
        index = objects[starts].tolist()

        total = counts.sum(axis=0)
        n_steps = int(total.sum())
        standing = int(total[CATEGORIES.index("standing")])
        base = n_steps - standing

        def percent(count, of):
            return round(100.0 * count / of, 1) if of else float("nan")

        extra = {
            "total": [None, None, None, n_steps] + total.tolist(),
            "percent": [None, None, None, percent(n_steps, n_steps)]
            + [percent(c, n_steps) for c in total],
            "percent without standing": [None, None, None, percent(base, base)]
            + [
                float("nan") if name == "standing" else percent(c, base)
                for name, c in zip(CATEGORIES, total)
            ],
        }
        columns = list(rows)
        body = {
            name: rows[name] + [extra[key][k] for key in extra] for k, name in enumerate(columns)
        }
        result = pd.DataFrame(
            {name: pd.Series(values, dtype=object) for name, values in body.items()}
        )
        result.index = pd.Index(index + list(extra), dtype=object, name="object")
        result.attrs["n_steps"] = n_steps
        result.attrs["n_steps_without_standing"] = base
        return result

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
        out = _match_columns(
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
