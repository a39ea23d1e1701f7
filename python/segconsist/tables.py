"""Contingency tables of label images: the one kernel everything else is built on.

For a pair of label images of the same shape, :func:`overlap` counts in a single pass
every pair (label in A, label in B) that shares a pixel, and each label's area.
:func:`overlap_frames` does the same for every frame of two stacks or two streams of
frames, in parallel. IoU, best matches, unions of segments, matching, average precision
and variation of information are all arithmetic on these tables.

This module validates input and chooses the memory layout; the counting itself happens
in Rust (``segconsist._core``) with the GIL released.
"""

from __future__ import annotations

import itertools
import numbers
from collections.abc import Iterable, Sequence

import numpy as np

from . import _core
from ._shared.arrays import is_stack, need_pandas
from ._shared.threads import resolve_threads

__all__ = ["Overlap", "FrameOverlaps", "overlap", "overlap_frames"]

_CODES = {
    np.dtype(np.uint8): "u8",
    np.dtype(np.int8): "i8",
    np.dtype(np.uint16): "u16",
    np.dtype(np.int16): "i16",
    np.dtype(np.uint32): "u32",
    np.dtype(np.int32): "i32",
    np.dtype(np.uint64): "u64",
    np.dtype(np.int64): "i64",
}

#: Frames of an iterable (or a non-contiguous stack) are gathered into windows of about
#: this many bytes per side, so that memory is bounded by the window and not by the
#: number of frames.
WINDOW_BYTES = 64 << 20


# ----------------------------------------------------------------------------- results


def _pandas():
    return need_pandas("to_pandas() needs pandas")


class Overlap:
    """The contingency table of one pair of label images.

    Every array is a numpy array. Labels keep the dtype of the image they come from;
    counts are int64.

    Attributes
    ----------
    labels_a, areas_a : ndarray
        Sorted unique labels of A among the counted pixels, and their pixel counts.
    labels_b, areas_b : ndarray
        The same for B.
    pairs_a, pairs_b : ndarray
        The labels of every pair (label in A, label in B) that shares at least one
        counted pixel, sorted by ``(pairs_a, pairs_b)``.
    intersections : ndarray of int64
        The number of pixels of each pair.
    index_a, index_b : ndarray of intp
        Position of each pair's labels in ``labels_a`` / ``labels_b``, so that
        ``areas_a[index_a]`` is the A-area of every pair.
    n_pixels : int
        The number of counted pixels.
    strategy : str or None
        How the kernel counted this table (one of :data:`STRATEGIES` but "auto"), or None
        where it is not known (a table read back from a job folder, counted by Dask or by
        the file decoders). Every strategy gives the same table.
    """

    __slots__ = (
        "labels_a",
        "areas_a",
        "labels_b",
        "areas_b",
        "pairs_a",
        "pairs_b",
        "intersections",
        "index_a",
        "index_b",
        "strategy",
    )

    def __init__(
        self,
        labels_a,
        areas_a,
        labels_b,
        areas_b,
        pairs_a,
        pairs_b,
        intersections,
        index_a,
        index_b,
        *,
        strategy: str | None = None,
    ):
        self.labels_a = labels_a
        self.areas_a = areas_a
        self.labels_b = labels_b
        self.areas_b = areas_b
        self.pairs_a = pairs_a
        self.pairs_b = pairs_b
        self.intersections = intersections
        self.index_a = index_a
        self.index_b = index_b
        self.strategy = strategy

    @property
    def n_pixels(self) -> int:
        return int(self.areas_a.sum())

    def __len__(self) -> int:
        """The number of overlapping pairs."""
        return len(self.intersections)

    def __repr__(self) -> str:
        return (
            f"Overlap({len(self.labels_a)} labels in A, {len(self.labels_b)} in B, "
            f"{len(self)} overlapping pairs, {self.n_pixels} pixels)"
        )

    def pair_areas_a(self) -> np.ndarray:
        """The area of each pair's A label (int64, one per pair)."""
        return self.areas_a[self.index_a]

    def pair_areas_b(self) -> np.ndarray:
        """The area of each pair's B label (int64, one per pair)."""
        return self.areas_b[self.index_b]

    def unions(self) -> np.ndarray:
        """``|A_i ∪ B_j|`` of each pair: area_a + area_b - intersection (int64)."""
        return self.pair_areas_a() + self.pair_areas_b() - self.intersections

    def iou(self) -> np.ndarray:
        """The Jaccard index ``|A_i ∩ B_j| / |A_i ∪ B_j|`` of each pair (float64)."""
        return self.intersections / self.unions()

    def to_pandas(self):
        """One row per overlapping pair.

        Returns
        -------
        pandas.DataFrame
            Columns label_a, label_b, intersection, area_a, area_b, union, iou.
        """
        pd = _pandas()
        return pd.DataFrame(
            {
                "label_a": self.pairs_a,
                "label_b": self.pairs_b,
                "intersection": self.intersections,
                "area_a": self.pair_areas_a(),
                "area_b": self.pair_areas_b(),
                "union": self.unions(),
                "iou": self.iou(),
            }
        )


#: FrameOverlaps' columns in the order of its constructor.
_COLUMNS = (
    "pairs_a",
    "pairs_b",
    "intersections",
    "index_a",
    "index_b",
    "pair_offsets",
    "labels_a",
    "areas_a",
    "label_offsets_a",
    "labels_b",
    "areas_b",
    "label_offsets_b",
)


class FrameOverlaps(Sequence):
    """The contingency tables of T frame pairs.

    A sequence of :class:`Overlap` (``len()``, ``[t]``, iteration) that also holds all
    frames' columns at once, frame after frame, for vectorised work over a whole
    sequence.

    Attributes
    ----------
    frames : ndarray of int64
        Frame index (0 to T-1) of every pair.
    pairs_a, pairs_b, intersections : ndarray
        As in :class:`Overlap`, concatenated over frames.
    index_a, index_b : ndarray of intp
        Position of each pair's labels in the concatenated ``labels_a`` / ``labels_b``.
    pair_offsets : ndarray of int64, length T + 1
        The pairs of frame t are ``pair_offsets[t]:pair_offsets[t + 1]``.
    labels_a, areas_a, label_offsets_a : ndarray
        Each frame's sorted labels of A and their areas, concatenated, with offsets.
    labels_b, areas_b, label_offsets_b : ndarray
        The same for B.
    label_frames_a, label_frames_b : ndarray of int64
        Frame index of every entry of ``labels_a`` / ``labels_b``.
    strategies : tuple of (str or None)
        How the kernel counted each frame's table (see :attr:`Overlap.strategy`).
    """

    #: The columns of the flat tables, in the order of the constructor's parameters.
    COLUMNS: tuple[str, ...] = _COLUMNS

    def __init__(
        self,
        pairs_a,
        pairs_b,
        intersections,
        index_a,
        index_b,
        pair_offsets,
        labels_a,
        areas_a,
        label_offsets_a,
        labels_b,
        areas_b,
        label_offsets_b,
        *,
        strategies: Sequence[str | None] | None = None,
    ):
        self.pairs_a = pairs_a
        self.pairs_b = pairs_b
        self.intersections = intersections
        self.index_a = index_a
        self.index_b = index_b
        self.pair_offsets = pair_offsets
        self.labels_a = labels_a
        self.areas_a = areas_a
        self.label_offsets_a = label_offsets_a
        self.labels_b = labels_b
        self.areas_b = areas_b
        self.label_offsets_b = label_offsets_b
        n = len(pair_offsets) - 1
        self.strategies = (None,) * n if strategies is None else tuple(strategies)
        if len(self.strategies) != n:
            raise ValueError(f"{len(self.strategies)} strategies for {n} frames")

    def __len__(self) -> int:
        return len(self.pair_offsets) - 1

    def __repr__(self) -> str:
        return f"FrameOverlaps({len(self)} frames, {len(self.intersections)} overlapping pairs)"

    def __getitem__(self, t):
        if not isinstance(t, numbers.Integral):
            raise TypeError(f"frame index must be an integer, not {type(t).__name__}")
        n = len(self)
        if not -n <= t < n:
            raise IndexError(f"frame {t} out of range for {n} frames")
        t = int(t) % n
        p0, p1 = self.pair_offsets[t], self.pair_offsets[t + 1]
        a0, a1 = self.label_offsets_a[t], self.label_offsets_a[t + 1]
        b0, b1 = self.label_offsets_b[t], self.label_offsets_b[t + 1]
        return Overlap(
            self.labels_a[a0:a1],
            self.areas_a[a0:a1],
            self.labels_b[b0:b1],
            self.areas_b[b0:b1],
            self.pairs_a[p0:p1],
            self.pairs_b[p0:p1],
            self.intersections[p0:p1],
            # no copy for the first frame (a single image's table is one frame)
            self.index_a[p0:p1] - a0 if a0 else self.index_a[p0:p1],
            self.index_b[p0:p1] - b0 if b0 else self.index_b[p0:p1],
            strategy=self.strategies[t],
        )

    @property
    def frames(self) -> np.ndarray:
        return np.repeat(np.arange(len(self), dtype=np.int64), np.diff(self.pair_offsets))

    @property
    def label_frames_a(self) -> np.ndarray:
        return np.repeat(np.arange(len(self), dtype=np.int64), np.diff(self.label_offsets_a))

    @property
    def label_frames_b(self) -> np.ndarray:
        return np.repeat(np.arange(len(self), dtype=np.int64), np.diff(self.label_offsets_b))

    @classmethod
    def concatenate(cls, parts: Sequence[FrameOverlaps]) -> FrameOverlaps:
        """The tables of consecutive runs of frames laid end to end, as one.

        Parameters
        ----------
        parts : sequence of FrameOverlaps
            At least one; their frames follow each other in this order.

        Returns
        -------
        FrameOverlaps
            Indices and offsets shifted to the joined columns; labels take the common dtype
            of the parts' labels (as one stream of all the frames would give). One part is
            returned as it is.
        """
        parts = list(parts)
        if not parts:
            raise ValueError("FrameOverlaps.concatenate needs at least one part")
        if len(parts) == 1:
            return parts[0]
        dtype_a = np.result_type(*[part.pairs_a.dtype for part in parts])
        dtype_b = np.result_type(*[part.pairs_b.dtype for part in parts])
        columns: dict[str, list[np.ndarray]] = {name: [] for name in _COLUMNS}
        base = {"pairs": 0, "a": 0, "b": 0}
        for k, part in enumerate(parts):
            skip = 0 if k == 0 else 1  # each part's offsets start at 0
            columns["pairs_a"].append(part.pairs_a.astype(dtype_a, copy=False))
            columns["pairs_b"].append(part.pairs_b.astype(dtype_b, copy=False))
            columns["labels_a"].append(part.labels_a.astype(dtype_a, copy=False))
            columns["labels_b"].append(part.labels_b.astype(dtype_b, copy=False))
            for name in ("intersections", "areas_a", "areas_b"):
                columns[name].append(getattr(part, name))
            columns["index_a"].append(part.index_a + base["a"])
            columns["index_b"].append(part.index_b + base["b"])
            columns["pair_offsets"].append(part.pair_offsets[skip:] + base["pairs"])
            columns["label_offsets_a"].append(part.label_offsets_a[skip:] + base["a"])
            columns["label_offsets_b"].append(part.label_offsets_b[skip:] + base["b"])
            base["pairs"] += len(part.intersections)
            base["a"] += len(part.labels_a)
            base["b"] += len(part.labels_b)
        strategies = [s for part in parts for s in part.strategies]
        return cls(*(np.concatenate(columns[name]) for name in _COLUMNS), strategies=strategies)

    pair_areas_a = Overlap.pair_areas_a
    pair_areas_b = Overlap.pair_areas_b
    unions = Overlap.unions
    iou = Overlap.iou

    def to_pandas(self):
        """One row per (frame, overlapping pair).

        Returns
        -------
        pandas.DataFrame
            Columns frame, label_a, label_b, intersection, area_a, area_b, union, iou.
        """
        df = Overlap.to_pandas(self)
        df.insert(0, "frame", self.frames)
        return df


# -------------------------------------------------------------------------- validation


def _refuse_masked(x, name: str) -> None:
    """A ``numpy.ma`` array whose mask hides values: ``np.asarray`` would drop the mask."""
    if np.ma.isMaskedArray(x) and np.ma.getmaskarray(x).any():
        way_out = (
            "pass x.filled(False)"
            if name.startswith("mask")
            else "pass x.data and leave the masked pixels out with mask=~x.mask"
        )
        raise TypeError(
            f"{name} is a numpy.ma masked array with masked values, and its mask would be "
            f"ignored: {way_out}"
        )


def _normal_bool(arr: np.ndarray) -> np.ndarray:
    """A bool array whose bytes are all 0 or 1. A uint8 array viewed as bool may hold
    other bytes, which would count as distinct labels (and the kernel reads masks as 0/1)."""
    if arr.size and arr.view(np.uint8).max() > 1:
        return arr.view(np.uint8) != 0
    return arr


def _labels(x, name: str) -> np.ndarray:
    """An integer label array, bool as uint8 0/1, native byte order, aligned."""
    _refuse_masked(x, name)
    arr = np.asarray(x)
    if arr.dtype == np.bool_:
        arr = _normal_bool(arr).view(np.uint8)
    if arr.dtype.kind not in "iu":
        raise TypeError(f"{name} has dtype {arr.dtype}; label images must hold integers or bools")
    if not arr.dtype.isnative:
        arr = arr.astype(arr.dtype.newbyteorder("="))
    if not arr.flags.aligned:
        # Arrays cut from a byte buffer (a network message, a file) may start at
        # any address; the kernel reads whole labels, so give it aligned memory.
        arr = arr.copy()
    return arr


def _mask(x, name: str = "mask") -> np.ndarray:
    _refuse_masked(x, name)
    arr = np.asarray(x)
    if arr.dtype != np.bool_:
        raise TypeError(f"{name} must be a bool array, got dtype {arr.dtype}")
    return _normal_bool(arr)


def _whole(stack):
    """All of an array-like (zarr, h5py), read as a numpy array."""
    return stack if isinstance(stack, np.ndarray) else np.asarray(stack[...])


def _kernel_dtype(da: np.dtype, db: np.dtype, a: np.ndarray, b: np.ndarray) -> np.dtype:
    """One label dtype that holds every value of both images exactly."""
    if da == db:
        return da
    common = np.promote_types(da, db)
    if common.kind in "iu":
        return common
    # uint64 against a signed type: numpy would go to float64, which loses ids.
    unsigned, signed = (a, b) if da.kind == "u" else (b, a)
    if signed.size == 0 or signed.min() >= 0:
        return np.dtype(np.uint64)
    if unsigned.size == 0 or unsigned.max() <= np.iinfo(np.int64).max:
        return np.dtype(np.int64)
    raise ValueError(
        f"cannot compare labels of dtypes {da} and {db}: A or B has negative labels and the other "
        "has labels above 2**63 - 1, so no integer type holds both"
    )


def _ignore_list(values, name: str) -> list[int]:
    """The ignore values as Python ints, read once: an iterator would be used up by the
    first of several kernel calls."""
    if isinstance(values, (numbers.Integral, np.integer, np.bool_)):
        values = [values]
    elif isinstance(values, np.ndarray):
        if values.dtype.kind not in "iub":
            raise TypeError(
                f"{name} must hold integer labels, got an array of dtype {values.dtype}"
            )
        values = values.reshape(-1).tolist()  # a 0-d array is one value
    elif not isinstance(values, Iterable):
        raise TypeError(f"{name} must be an integer label or an iterable of them, got {values!r}")
    out = []
    for v in values:
        if not isinstance(v, (numbers.Integral, np.integer, np.bool_)):
            raise TypeError(f"{name} must hold integer labels, got {v!r}")
        out.append(int(v))
    return out


def _ignore_values(values: list[int], dtype: np.dtype) -> list[int]:
    """The ignore values that can occur in an image cast to the kernel `dtype` (others
    cannot match, and the kernel could not even hold them)."""
    info = np.iinfo(dtype)
    return [v for v in values if info.min <= v <= info.max]


def _contiguous(arrays: list[np.ndarray]) -> list[np.ndarray]:
    """The same pixels in C order without a copy where possible.

    The table does not depend on the order in which pixels are visited, only on
    which A pixel is paired with which B pixel. So arrays that are all Fortran-ordered
    are passed transposed (a C-ordered view of the same memory); anything else that
    is not C-contiguous is copied.
    """
    if all(x.flags.c_contiguous for x in arrays):
        return arrays
    if all(x.flags.f_contiguous for x in arrays):
        return [x.T for x in arrays]
    return [np.ascontiguousarray(x) for x in arrays]


# ------------------------------------------------------------------------------ kernel


#: The ways the kernel can count a table: "auto" chooses one per frame from a look at it
#: (ranges of the labels, run lengths in a sample); "runs" hashes runs of equal pairs (few
#: pairs, long runs); "dense" counts into an array of every possible pair (small label
#: ranges); "sort" appends runs and sorts them (nearly every pixel a new pair).
STRATEGIES = ("auto", "runs", "dense", "sort")


def _strategy(strategy) -> str:
    if not isinstance(strategy, str):
        raise TypeError(f"strategy={strategy!r}: strategy must be a str, one of {STRATEGIES}")
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy={strategy!r}: strategy must be one of {STRATEGIES}")
    return strategy


def _count(
    dtype,
    a_items,
    b_items,
    frames_per_item,
    frame_len,
    masks,
    ignore_a,
    ignore_b,
    threads,
    strategy,
):
    return _core.contingency_frames(
        _CODES[np.dtype(dtype)],
        a_items,
        b_items,
        frames_per_item,
        frame_len,
        masks,
        ignore_a,
        ignore_b,
        threads,
        strategy,
    )


#: The columns of a FrameOverlaps, which the kernel's ``FrameTables`` names alike.
class _Assembler:
    """Concatenates the flat tables of successive kernel calls into one FrameOverlaps."""

    def __init__(self):
        self.parts = []

    def add(self, tables, dtype_a, dtype_b):
        columns = {name: getattr(tables, name) for name in _COLUMNS}
        # Labels come back in the kernel's dtype: give each side its own again.
        for name in ("pairs_a", "labels_a"):
            columns[name] = columns[name].astype(dtype_a, copy=False)
        for name in ("pairs_b", "labels_b"):
            columns[name] = columns[name].astype(dtype_b, copy=False)
        columns["strategies"] = tables.strategies
        self.parts.append(columns)

    def result(self, dtype_a, dtype_b) -> FrameOverlaps:
        if not self.parts:
            empty = {"a": np.zeros(0, dtype_a), "b": np.zeros(0, dtype_b)}
            columns = {name: np.zeros(0, np.int64) for name in _COLUMNS}
            columns.update(pairs_a=empty["a"], labels_a=empty["a"])
            columns.update(pairs_b=empty["b"], labels_b=empty["b"])
            for name in ("pair_offsets", "label_offsets_a", "label_offsets_b"):
                columns[name] = np.zeros(1, np.int64)
            return FrameOverlaps(**columns)
        return FrameOverlaps.concatenate([FrameOverlaps(**part) for part in self.parts])


def overlap(a, b, *, ignore_a=(), ignore_b=(), mask=None, threads=1, strategy="auto") -> Overlap:
    """Count every pair of labels that shares a pixel in two label images.

    Parameters
    ----------
    a, b : array_like of int or bool
        Label images of the same shape, any number of dimensions (at least one). Any
        integer dtype; negative values are labels like any other. The two dtypes may
        differ. Memory use grows with the number of distinct overlapping pairs, never
        with the size of the label ids.
    ignore_a, ignore_b : int or iterable of int, optional
        Label values whose pixels are left out of every count: a pixel whose A label
        is in ``ignore_a`` counts neither for A nor for B, and likewise for ``ignore_b``.
    mask : array_like of bool, optional
        Same shape as ``a``; pixels where it is False are left out of every count.
    threads : int, optional
        Worker threads for this one image (it is cut into blocks). Default 1. At most
        1024 (a ValueError above); a call starts no more threads than its pixels can use.
    strategy : {"auto", "runs", "dense", "sort"}, optional
        How the kernel counts (:data:`STRATEGIES`): "auto" (default) chooses from a look at
        the image; the others force one way, for tests and benchmarks. Every strategy gives
        the same table; ``Overlap.strategy`` says which one ran.

    Returns
    -------
    Overlap
        The table: sorted labels and areas of both sides and every overlapping pair
        with its pixel count.

    Raises
    ------
    TypeError
        If an image is not of an integer or bool dtype, the mask is not bool, an image
        or the mask is a ``numpy.ma`` array with masked values (its mask would be
        lost), or an ignore value is not an integer.
    ValueError
        If the shapes differ, an image is 0-d, ``threads`` < 1, or ``strategy`` is not one
        of :data:`STRATEGIES` (a TypeError if it is not a str).

    Examples
    --------
    >>> import numpy as np, segconsist
    >>> a = np.array([[0, 1, 1], [0, 1, 1]])
    >>> b = np.array([[0, 0, 2], [0, 2, 2]])
    >>> ov = segconsist.overlap(a, b)
    >>> ov.pairs_a, ov.pairs_b, ov.intersections
    (array([0, 1, 1]), array([0, 0, 2]), array([2, 1, 3]))
    >>> ov.iou()
    array([0.66666667, 0.16666667, 0.75      ])
    """
    frames = _overlap_streams(
        [a],
        [b],
        _ignore_list(ignore_a, "ignore_a"),
        _ignore_list(ignore_b, "ignore_b"),
        None if mask is None else [mask],
        resolve_threads(threads),
        single=True,
        strategy=_strategy(strategy),
    )
    return frames[0]


def _check_pair(a: np.ndarray, b: np.ndarray, where: str) -> None:
    """Both images have one shape of at least one dimension; `where` prefixes the message."""
    if a.ndim == 0 or b.ndim == 0:
        raise ValueError(f"{where}label images must have at least one dimension, got 0-d input")
    if a.shape != b.shape:
        raise ValueError(f"{where}shapes differ: a has shape {a.shape}, b has shape {b.shape}")


def overlap_frames(
    a, b, *, ignore_a=(), ignore_b=(), mask=None, threads=None, strategy="auto"
) -> FrameOverlaps:
    """Contingency tables of every frame pair of two stacks or two streams of frames.

    Parameters
    ----------
    a, b : array_like shaped (T, ...) or iterable of array_like
        Two stacks of label frames of the same shape (numpy arrays, or array-likes
        that can be sliced along the first axis, such as zarr or memory-mapped
        arrays, which are read a window of frames at a time), or two equally long
        iterables of frames (lists, generators), consumed as they come so that memory
        is bounded by a window of frames and not by T. A generator may refill one
        buffer for every frame: what is kept of it is copied (small frames) or counted
        before the next frame is read. Frames of one pair must have the same shape;
        successive pairs may differ in shape.
    ignore_a, ignore_b : int or iterable of int, optional
        Label values left out of every count, as in :func:`overlap`.
    mask : array_like of bool, optional
        One frame-shaped mask for all frames, or one mask per frame (a stack shaped
        like ``a``, or an iterable as long as ``a``).
    threads : int, optional
        Worker threads; default all the cores this process may use. Frames are spread
        over threads, and a frame is cut into blocks when there are fewer frames than
        threads. At most 1024 (a ValueError above); a call starts no more threads than
        its pixels can use.
    strategy : {"auto", "runs", "dense", "sort"}, optional
        How the kernel counts, as in :func:`overlap`: "auto" chooses per frame;
        ``FrameOverlaps.strategies`` says which ran for each frame.

    Returns
    -------
    FrameOverlaps
        One :class:`Overlap` per frame, and all frames' columns at once.

    Raises
    ------
    TypeError
        If a frame is not of an integer or bool dtype, a mask is not bool, a frame or
        mask is a ``numpy.ma`` array with masked values, or the frames of one side have
        dtypes that no integer dtype holds together (uint64 and signed).
    ValueError
        If a pair of frames differ in shape (the message names the frame), the two
        iterables differ in length (naming the frame index where one ran out), a mask
        has the wrong shape, there are fewer or more masks than frames, ``threads`` < 1, or
        ``strategy`` is not one of :data:`STRATEGIES`.

    Examples
    --------
    >>> import numpy as np, segconsist
    >>> a = np.zeros((3, 4, 4), np.uint16); a[:, 1:3, 1:3] = 7
    >>> b = np.zeros((3, 4, 4), np.uint16); b[1:, 1:, 1:] = 2
    >>> fo = segconsist.overlap_frames(a, b)
    >>> len(fo), fo[1].pairs_a, fo[1].pairs_b
    (3, array([0, 0, 7], dtype=uint16), array([0, 2, 2], dtype=uint16))
    """
    threads = resolve_threads(threads)
    strategy = _strategy(strategy)
    ignore_a, ignore_b = _ignore_list(ignore_a, "ignore_a"), _ignore_list(ignore_b, "ignore_b")
    # Per-frame masks from an iterator cannot be sliced like a stack: stream the stacks.
    mask_streams = mask is not None and not is_stack(mask) and not isinstance(mask, (list, tuple))
    if is_stack(a) and is_stack(b) and not mask_streams:
        return _overlap_stacks(a, b, ignore_a, ignore_b, mask, threads, strategy)
    if is_stack(a) or is_stack(b):
        # A stack next to an iterable (or a mask iterator): iterate the stack's frames too.
        a = _StackFrames(a) if is_stack(a) else a
        b = _StackFrames(b) if is_stack(b) else b
    return _overlap_streams(a, b, ignore_a, ignore_b, mask, threads, strategy=strategy)


class _StackFrames:
    """The frames of a stack, one after the other. Unlike a reader's frames they stay
    valid after the next one is read, so they are kept without a copy."""

    def __init__(self, stack):
        self.stack = stack

    def __iter__(self):
        return iter(self.stack)


def _overlap_stacks(a, b, ignore_a, ignore_b, mask, threads, strategy) -> FrameOverlaps:
    a_shape, b_shape = tuple(a.shape), tuple(b.shape)
    if len(a_shape) < 2 or len(b_shape) < 2:
        raise ValueError(
            f"frame stacks must be shaped (T, ...) with frames of at least one dimension; "
            f"got a of shape {a_shape} and b of shape {b_shape}"
        )
    if a_shape != b_shape:
        raise ValueError(f"shapes differ: a has shape {a_shape}, b has shape {b_shape}")
    for name, x in (("a", a), ("b", b)):
        kind = np.dtype(x.dtype).kind
        if kind not in "iub":
            raise TypeError(f"{name} has dtype {x.dtype}; label images must hold integers or bools")
    shared_mask = None
    if isinstance(mask, (list, tuple)):
        for t, m in enumerate(mask):
            _refuse_masked(m, f"mask[{t}]")
        # a list of per-frame masks (an empty one for no frames) or one nested-list mask
        mask = np.asarray(mask) if len(mask) else np.zeros((0,) + a_shape[1:], bool)
    if mask is not None:
        mask_shape = tuple(np.shape(mask))
        if mask_shape == a_shape[1:]:
            shared_mask = _mask(_whole(mask))
        elif mask_shape == a_shape:
            pass
        else:
            raise ValueError(
                f"mask has shape {mask_shape}; expected one frame {a_shape[1:]} or one per frame "
                f"{a_shape}"
            )
        if shared_mask is None and np.dtype(mask.dtype) != np.bool_:
            raise TypeError(f"mask must be a bool array, got dtype {mask.dtype}")
    n_frames = a_shape[0]
    frame_shape = a_shape[1:]
    frame_len = int(np.prod(frame_shape, dtype=np.int64))
    in_memory = isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
    out_a, out_b = np.dtype(a.dtype), np.dtype(b.dtype)
    assembler = _Assembler()
    itemsize = max(out_a.itemsize, out_b.itemsize, 1)
    step = n_frames if in_memory else max(1, WINDOW_BYTES // max(1, frame_len * itemsize))
    for t0 in range(0, n_frames, step) if n_frames else ():
        t1 = min(n_frames, t0 + step)
        wa = _labels(a[t0:t1], "a")
        wb = _labels(b[t0:t1], "b")
        wm = None
        if mask is not None and shared_mask is None:
            wm = _mask(mask[t0:t1])
        dtype = _kernel_dtype(wa.dtype, wb.dtype, wa, wb)
        wa, wb = wa.astype(dtype, copy=False), wb.astype(dtype, copy=False)
        # Frames must be contiguous blocks of memory: only C order will do for a stack.
        wa, wb = np.ascontiguousarray(wa), np.ascontiguousarray(wb)
        if wm is not None:
            masks = [np.ascontiguousarray(wm)]
        elif shared_mask is not None:
            masks = [np.ascontiguousarray(shared_mask)]
        else:
            masks = None
        tables = _count(
            dtype,
            [wa],
            [wb],
            [t1 - t0],
            frame_len,
            masks,
            _ignore_values(ignore_a, dtype),
            _ignore_values(ignore_b, dtype),
            threads,
            strategy,
        )
        assembler.add(tables, out_a, out_b)
    return assembler.result(out_a, out_b)


_END = object()


def _column_dtype(so_far, dtype: np.dtype, name: str, t: int) -> np.dtype:
    """The dtype of a label column that holds frames of dtypes `so_far` and `dtype` exactly."""
    if so_far is None:
        return dtype
    common = np.result_type(so_far, dtype)
    if common.kind not in "iub":
        raise TypeError(
            f"frame {t} of {name} has dtype {dtype} but earlier frames {so_far}: no integer dtype "
            "holds the labels of both; give all frames of one side one dtype"
        )
    return common


#: Frames of a stream (a generator, a reader) may be refilled in place once the next one
#: is read, so a frame kept for a later kernel call is copied; frames at least this large
#: are counted at once instead (from about this size one call per frame costs less than
#: the copy).
COUNT_AT_ONCE_BYTES = 32 << 10

#: Frames this small are gathered into one array per kernel call: the kernel's
#: per-array bookkeeping would otherwise dominate, and grow quadratically for many
#: views of one array.
GATHER_BELOW_BYTES = 64 << 10


def _held_safely(x) -> bool:
    """Frames of `x` stay valid after the next frame is read (all of them exist at once)."""
    return isinstance(x, (list, tuple, _StackFrames)) or is_stack(x)


def _own(arr: np.ndarray, source: np.ndarray) -> np.ndarray:
    """`arr`, copied if it shares memory with the caller's `source`."""
    return arr.copy() if np.may_share_memory(arr, source) else arr


def _gather(arrays: list[np.ndarray]) -> np.ndarray:
    """Equal-sized frames as one flat array, frame after frame."""
    if len(arrays) == 1:
        return arrays[0]
    return np.concatenate([x.reshape(-1) for x in arrays])


def _overlap_streams(
    a, b, ignore_a, ignore_b, mask, threads, single=False, strategy="auto"
) -> FrameOverlaps:
    """The tables of two iterables of frames; `single` words errors for one image pair."""
    if not isinstance(a, Iterable) or not isinstance(b, Iterable):
        raise TypeError("a and b must both be arrays shaped (T, ...) or iterables of frames")
    # A bool ndarray mask is shared by every frame when it has the frames' number of
    # dimensions and is a stack of masks when it has one more; decided at frame 0.
    shared_mask = None
    masks_iter = None
    mask_is_array = mask is not None and is_stack(mask)
    if mask is not None and not mask_is_array:
        if not isinstance(mask, Iterable):
            raise TypeError(
                "mask must be a bool array or an iterable of bool arrays, got "
                f"{type(mask).__name__}"
            )
        masks_iter = iter(mask)
    keep_a, keep_b = _held_safely(a), _held_safely(b)
    keep_masks = mask is None or _held_safely(mask)
    may_be_refilled = not (keep_a and keep_b and keep_masks)
    pairs = itertools.zip_longest(a, b, fillvalue=_END)
    assembler = _Assembler()
    out_a = out_b = None
    window = []
    window_bytes = 0

    def flush():
        nonlocal window, window_bytes
        # One kernel call per run of frames with the same size, kernel dtype and own
        # dtypes (the table is cast back to the latter, which must hold it exactly).
        for _, group in itertools.groupby(
            window, key=lambda w: (w[0].size, w[0].dtype, w[3], w[4])
        ):
            group = list(group)
            dtype = group[0][0].dtype
            frame_len = int(group[0][0].size)
            # Masks go frame by frame: each frame's layout was chosen with its mask.
            masks = [w[2] for w in group] if group[0][2] is not None else None
            if group[0][0].nbytes < GATHER_BELOW_BYTES:
                items_a, items_b = (
                    [_gather([w[0] for w in group])],
                    [_gather([w[1] for w in group])],
                )
                if masks is not None and any(m is not masks[0] for m in masks):
                    masks = [_gather(masks)]
                elif masks is not None:
                    masks = masks[:1]  # one frame-sized mask is shared by every frame
                frames_per_item = [len(group)]
            else:
                items_a, items_b = [w[0] for w in group], [w[1] for w in group]
                frames_per_item = [1] * len(group)
            tables = _count(
                dtype,
                items_a,
                items_b,
                frames_per_item,
                frame_len,
                masks,
                _ignore_values(ignore_a, dtype),
                _ignore_values(ignore_b, dtype),
                threads,
                strategy,
            )
            assembler.add(tables, group[0][3], group[0][4])
        window = []
        window_bytes = 0

    name_a, name_b = ("a", "b") if single else ("a[{}]", "b[{}]")
    for t, (fa, fb) in enumerate(pairs):
        if fa is _END or fb is _END:
            short = "a" if fa is _END else "b"
            raise ValueError(
                f"a and b differ in length: {short} ran out at frame {t} while the other went on"
            )
        fa_arr = _labels(fa, name_a.format(t))
        fb_arr = _labels(fb, name_b.format(t))
        _check_pair(fa_arr, fb_arr, "" if single else f"frame {t}: ")
        source_a, source_b = np.asarray(fa), np.asarray(fb)
        da = np.dtype(np.uint8) if source_a.dtype == np.bool_ else fa_arr.dtype
        db = np.dtype(np.uint8) if source_b.dtype == np.bool_ else fb_arr.dtype
        out_a = _column_dtype(out_a, source_a.dtype, "a", t)
        out_b = _column_dtype(out_b, source_b.dtype, "b", t)
        dtype = _kernel_dtype(fa_arr.dtype, fb_arr.dtype, fa_arr, fb_arr)
        arrays = [fa_arr.astype(dtype, copy=False), fb_arr.astype(dtype, copy=False)]
        if t == 0 and mask_is_array:
            # a stack's own shape: np.shape() would read an array-like (zarr) whole
            mask_shape = tuple(mask.shape)
            if len(mask_shape) == fa_arr.ndim:
                shared_mask = _mask(_whole(mask))
            elif len(mask_shape) == fa_arr.ndim + 1:
                masks_iter = iter(mask)
            else:
                raise ValueError(
                    f"mask has shape {mask_shape}; expected one frame {fa_arr.shape} or a "
                    "stack of frames"
                )
        m = None
        if shared_mask is not None:
            m = shared_mask
        elif masks_iter is not None:
            m = next(masks_iter, _END)
            if m is _END:
                raise ValueError(
                    f"mask ran out at frame {t}: give one mask per frame or a single frame-shaped "
                    "mask"
                )
            m_source = m
            m = _mask(m, "mask" if single else f"mask[{t}]")
        if m is not None:
            if m.shape != fa_arr.shape:
                where = "" if single else f"frame {t}: "
                raise ValueError(
                    f"{where}mask has shape {m.shape}, images have shape {fa_arr.shape}"
                )
            arrays.append(m)
        arrays = _contiguous(arrays)
        count_now = may_be_refilled and arrays[0].nbytes >= COUNT_AT_ONCE_BYTES
        if count_now:
            flush()  # what was gathered first, then this frame on its own
        elif may_be_refilled:
            # A reader may refill its buffers for the next frame: keep a copy.
            if not keep_a:
                arrays[0] = _own(arrays[0], source_a)
            if not keep_b:
                arrays[1] = _own(arrays[1], source_b)
            if not keep_masks and masks_iter is not None:
                arrays[2] = _own(arrays[2], np.asarray(m_source))
        window.append((arrays[0], arrays[1], arrays[2] if m is not None else None, da, db))
        window_bytes += arrays[0].nbytes
        if window_bytes >= WINDOW_BYTES or count_now:
            flush()
    if masks_iter is not None and next(masks_iter, _END) is not _END:
        n_frames = t + 1 if out_a is not None else 0
        raise ValueError(f"mask has more frames than a and b, which have {n_frames}")
    flush()
    out_a = np.dtype(np.int64) if out_a is None else out_a
    out_b = np.dtype(np.int64) if out_b is None else out_b
    result = assembler.result(out_a, out_b)
    for name in ("pairs_a", "labels_a"):
        setattr(result, name, getattr(result, name).astype(out_a, copy=False))
    for name in ("pairs_b", "labels_b"):
        setattr(result, name, getattr(result, name).astype(out_b, copy=False))
    return result
