"""The contingency table of every frame pair of a tracking result and its reference.

A tracking measure needs, for each frame, which result objects overlap which reference
objects and by how much, and the area of every object. That is one contingency table per
frame pair, counted in one kernel call per pair: from two stacks, from two sequences of frames
or volumes, or from two lists of PNG/TIFF files decoded in Rust on worker threads without
keeping the frames. :class:`ObjectPairs` and :class:`FrameObjects` are the same tables with the
background left out, as flat columns with per-frame offsets, which is the form the matchings
and the measures work on.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .._frames.decoding import count_files
from .._shared.threads import resolve_threads
from ..io import read_frames
from ..tables import FrameOverlaps, overlap_frames

__all__ = [
    "FrameObjects",
    "ObjectPairs",
    "dense_matrix",
    "frame_tables",
    "majority",
    "object_pairs",
    "objects_of",
    "positions",
]

#: Volume pairs read and counted together: enough to keep the threads busy, few enough that
#: the decoded volumes of one batch stay small beside the tables.
VOLUMES_PER_BATCH = 8


def _is_path(item) -> bool:
    return isinstance(item, (str, os.PathLike))


def frame_tables(result, reference, *, volumes: bool = False, threads=None) -> FrameOverlaps:
    """The contingency table of every frame pair: result frame k against reference frame k.

    Parameters
    ----------
    result, reference : ndarray shaped (T, ...) or sequence
        Two stacks of label frames, or two equally long sequences whose items are label
        frames (arrays of any number of dimensions) or paths of PNG or TIFF files.
    volumes : bool, default False
        Whether each file is a volume (a TIFF whose pages are its z planes) rather than one
        2-D frame. Files of 2-D frames are decoded and counted pair by pair in Rust without
        keeping any frame; volumes are read a few pairs at a time.
    threads : int, optional
        Worker threads; default every core this process may use.

    Returns
    -------
    FrameOverlaps
        One table per pair, in order. Side A of the tables is the result, side B the
        reference; the background is a label like any other here.

    Raises
    ------
    ValueError
        If the two sides hold different numbers of frames, or a pair differs in shape.
    FrameReadError
        If a file cannot be read as a label image (the message names the file).

    Examples
    --------
    >>> import numpy as np
    >>> result = np.zeros((2, 4, 4), np.uint16); result[:, :2, :2] = 3
    >>> reference = np.zeros((2, 4, 4), np.uint16); reference[:, :2, :3] = 1
    >>> tables = frame_tables(result, reference)
    >>> tables[0].pairs_a, tables[0].pairs_b, tables[0].intersections
    (array([0, 0, 3], dtype=uint16), array([0, 1, 1], dtype=uint16), array([10,  2,  4]))
    """
    threads = resolve_threads(threads)
    if isinstance(result, np.ndarray) and isinstance(reference, np.ndarray):
        return overlap_frames(result, reference, threads=threads)
    result, reference = list(result), list(reference)
    if len(result) != len(reference):
        raise ValueError(f"{len(result)} result frames but {len(reference)} reference frames")
    if not result:
        return overlap_frames(np.zeros((0, 1, 1), np.uint8), np.zeros((0, 1, 1), np.uint8))
    if not volumes and all(_is_path(item) for item in result + reference):
        return count_files(result, reference, threads=threads)
    parts = []
    for start in range(0, len(result), VOLUMES_PER_BATCH):
        stop = start + VOLUMES_PER_BATCH
        parts.append(
            overlap_frames(
                [_frame(item, volumes, threads) for item in result[start:stop]],
                [_frame(item, volumes, threads) for item in reference[start:stop]],
                threads=threads,
            )
        )
    return FrameOverlaps.concatenate(parts)


def _frame(item, volumes: bool, threads: int) -> np.ndarray:
    if not _is_path(item):
        return np.asarray(item)
    # A file read as a stack has its pages (or its one frame) along the first axis.
    stack = read_frames(item, threads=threads)
    return stack if volumes else stack[0]


@dataclass(frozen=True)
class ObjectPairs:
    """The overlapping (result object, reference object) pairs of every frame.

    Flat columns, frame after frame, each frame's pairs sorted by result label and then by
    reference label; pairs with the background on either side are left out.

    Attributes
    ----------
    frame : ndarray of int64
        Frame index of each pair.
    result, reference : ndarray
        The two labels of each pair (the tables' label dtypes).
    intersection, result_area, reference_area : ndarray of int64
        Pixels the two objects share, and each object's area in its frame.
    offsets : ndarray of int64, length T + 1
        The pairs of frame t are ``offsets[t]:offsets[t + 1]``.
    """

    frame: np.ndarray
    result: np.ndarray
    reference: np.ndarray
    intersection: np.ndarray
    result_area: np.ndarray
    reference_area: np.ndarray
    offsets: np.ndarray

    def __len__(self) -> int:
        return len(self.intersection)

    @property
    def union(self) -> np.ndarray:
        """``|R ∪ G|`` of each pair (int64)."""
        return self.result_area + self.reference_area - self.intersection

    @property
    def iou(self) -> np.ndarray:
        """The Jaccard index of each pair (float64)."""
        return self.intersection / self.union

    def of_frame(self, t: int) -> slice:
        """The positions of frame t's pairs in the columns."""
        return slice(int(self.offsets[t]), int(self.offsets[t + 1]))

    def take(self, keep: np.ndarray) -> ObjectPairs:
        """The pairs where the boolean ``keep`` is True, offsets recounted."""
        frame = self.frame[keep]
        counts = np.bincount(frame, minlength=len(self.offsets) - 1)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return ObjectPairs(
            frame,
            self.result[keep],
            self.reference[keep],
            self.intersection[keep],
            self.result_area[keep],
            self.reference_area[keep],
            offsets,
        )


def object_pairs(tables: FrameOverlaps, *, background: int = 0) -> ObjectPairs:
    """The pairs of ``tables`` between two objects (no ``background`` on either side).

    Parameters
    ----------
    tables : FrameOverlaps
        Side A the result, side B the reference (as :func:`frame_tables` gives them).
    background : int, default 0
        The label that is no object, on both sides.

    Returns
    -------
    ObjectPairs
    """
    everything = ObjectPairs(
        tables.frames,
        tables.pairs_a,
        tables.pairs_b,
        tables.intersections.astype(np.int64, copy=False),
        tables.pair_areas_a().astype(np.int64, copy=False),
        tables.pair_areas_b().astype(np.int64, copy=False),
        tables.pair_offsets.astype(np.int64, copy=False),
    )
    return everything.take((tables.pairs_a != background) & (tables.pairs_b != background))


@dataclass(frozen=True)
class FrameObjects:
    """The objects of one side in every frame: labels sorted within a frame, and areas.

    Attributes
    ----------
    frame : ndarray of int64
    label : ndarray
    area : ndarray of int64
    offsets : ndarray of int64, length T + 1
        The objects of frame t are ``offsets[t]:offsets[t + 1]``.
    """

    frame: np.ndarray
    label: np.ndarray
    area: np.ndarray
    offsets: np.ndarray

    def __len__(self) -> int:
        return len(self.label)

    def of_frame(self, t: int) -> slice:
        """The positions of frame t's objects in the columns."""
        return slice(int(self.offsets[t]), int(self.offsets[t + 1]))


def objects_of(tables: FrameOverlaps, side: str, *, background: int = 0) -> FrameObjects:
    """The objects of the ``"result"`` (side A) or ``"reference"`` (side B) in every frame.

    Labels whose pixels all fell on ignored values are not in the tables and so not here.
    """
    if side == "result":
        frames, labels, areas = tables.label_frames_a, tables.labels_a, tables.areas_a
    elif side == "reference":
        frames, labels, areas = tables.label_frames_b, tables.labels_b, tables.areas_b
    else:
        raise ValueError(f"side must be 'result' or 'reference', not {side!r}")
    keep = labels != background
    frame = frames[keep]
    counts = np.bincount(frame, minlength=len(tables))
    return FrameObjects(
        frame,
        labels[keep],
        areas[keep].astype(np.int64, copy=False),
        np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
    )


def majority(pairs: ObjectPairs) -> np.ndarray:
    """Whether each pair passes the Cell Tracking Challenge's rule ``|R ∩ G| > 0.5 |G|``.

    The result object R covers more than half of the reference object G, so each reference
    object has at most one such result object in a frame (a result object may have several).
    Exact in integers: ``2 |R ∩ G| > |G|``.
    """
    return 2 * pairs.intersection > pairs.reference_area


def positions(ids: np.ndarray, wanted: np.ndarray, *, what: str = "label") -> np.ndarray:
    """The index in ``ids`` (distinct, in any order) of every value of ``wanted``.

    Raises
    ------
    KeyError
        If a wanted value is not among ``ids`` (the message names it).
    """
    ids, wanted = np.asarray(ids), np.asarray(wanted)
    if len(ids) == 0:
        if len(wanted):
            raise KeyError(f"{what} {wanted[0]} is not among the {what}s given")
        return np.zeros(0, np.intp)
    order = np.argsort(ids, kind="stable")
    found = np.searchsorted(ids, wanted, sorter=order).clip(max=len(ids) - 1)
    where = order[found]
    missing = ids[where] != wanted
    if missing.any():
        raise KeyError(f"{what} {wanted[missing][0]} is not among the {what}s given")
    return where


def dense_matrix(
    pairs: ObjectPairs, t: int, rows: np.ndarray, cols: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """Frame t's pair values as a dense (len(rows), len(cols)) matrix, zero where no overlap.

    Parameters
    ----------
    pairs : ObjectPairs
    t : int
        The frame.
    rows, cols : ndarray
        Reference labels (rows) and result labels (cols) of frame t, in the order the
        measure wants them; every pair of the frame must have both labels among them.
    values : ndarray
        One value per pair of ``pairs`` (for example ``pairs.iou``).
    """
    span = pairs.of_frame(t)
    matrix = np.zeros((len(rows), len(cols)), dtype=np.asarray(values).dtype)
    r = positions(rows, pairs.reference[span], what="reference label")
    c = positions(cols, pairs.result[span], what="result label")
    matrix[r, c] = values[span]
    return matrix
