"""One class of a MOTS sequence, made ready for the measures as TrackEval's datasets do.

For each evaluated class, TrackEval keeps the ground-truth and tracker masks of that class,
drops the tracker masks that are not matched to a ground-truth mask (IoU >= 0.5) and lie more
than half inside the frame's ignore region, and renumbers the remaining ids 0, 1, ... in
increasing order of the original ids. :class:`ClassFrames` is that, as flat columns: the
masks of each frame in input order (TrackEval's row and column order) and the overlapping
pairs with their IoU, which are the only non-zero entries of TrackEval's similarity matrices.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .mots_data import SequenceTables

__all__ = ["ClassFrames", "EPS", "class_frames"]

#: TrackEval's ``np.finfo('float').eps``, the slack of all its threshold comparisons.
EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class ClassFrames:
    """The masks and overlaps of one class of one sequence, as TrackEval's measures see them.

    Attributes
    ----------
    num_timesteps : int
    gt_id, tracker_id : ndarray of int64
        The renumbered id of every kept mask, frame after frame, in input order.
    gt_offsets, tracker_offsets : ndarray of int64, length T + 1
        The masks of frame t are ``offsets[t]:offsets[t + 1]``.
    pair_frame, pair_row, pair_col : ndarray of int64
        The overlapping pairs: frame, and the positions of the ground-truth mask (row) and of
        the tracker mask (column) within the frame; sorted by frame, row, column.
    pair_sim : ndarray of float64
        The IoU of each pair.
    num_gt_ids, num_tracker_ids, num_gt_dets, num_tracker_dets : int
    """

    num_timesteps: int
    gt_id: np.ndarray
    tracker_id: np.ndarray
    gt_offsets: np.ndarray
    tracker_offsets: np.ndarray
    pair_frame: np.ndarray
    pair_row: np.ndarray
    pair_col: np.ndarray
    pair_sim: np.ndarray
    num_gt_ids: int
    num_tracker_ids: int
    num_gt_dets: int
    num_tracker_dets: int

    @cached_property
    def pair_gt(self) -> np.ndarray:
        """The renumbered ground-truth id of each pair."""
        return self.gt_id[self.gt_offsets[self.pair_frame] + self.pair_row]

    @cached_property
    def pair_tracker(self) -> np.ndarray:
        """The renumbered tracker id of each pair."""
        return self.tracker_id[self.tracker_offsets[self.pair_frame] + self.pair_col]


def _renumber(ids: np.ndarray) -> tuple[np.ndarray, int]:
    unique = np.unique(ids)
    return np.searchsorted(unique, ids).astype(np.int64), len(unique)


def _within_frame(frame: np.ndarray, num_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Offsets of the (frame-sorted) rows and each row's position within its frame."""
    counts = np.bincount(frame, minlength=num_frames)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    position = np.arange(len(frame), dtype=np.int64) - offsets[frame]
    return offsets, position


def class_frames(tables: SequenceTables, class_id: int) -> ClassFrames:
    """The masks of class ``class_id`` after TrackEval's preprocessing, and their pairs.

    Parameters
    ----------
    tables : SequenceTables
    class_id : int
        1 for car, 2 for pedestrian (the class column, or value // 1000 of a label map).

    Returns
    -------
    ClassFrames
    """
    gt, tracker = tables.gt, tables.tracker
    in_gt = gt.cls == class_id
    in_tracker = tracker.cls == class_id
    same_class = in_gt[tables.pair_gt] & in_tracker[tables.pair_tracker]
    # TrackEval drops an unmatched tracker mask whose intersection with the ignore region is
    # more than half its area. A mask matched at IoU >= 0.5 has at least half its area inside
    # its ground-truth mask, which shares no pixel with the ignore region, so it can never be
    # more than half inside: the rule needs no matching.
    area = np.maximum(tracker.area, 1)
    inside = np.where(tables.tracker_in_ignore > 0, tables.tracker_in_ignore / area, 0.0)
    matchable = np.zeros(len(tracker), bool)
    matchable[tables.pair_tracker[same_class & (tables.pair_iou >= 0.5 - EPS)]] = True
    kept_tracker = in_tracker & ~((inside > 0.5 + EPS) & ~matchable)

    gt_rows = np.flatnonzero(in_gt)
    tracker_cols = np.flatnonzero(kept_tracker)
    gt_offsets, gt_position = _within_frame(gt.frame[gt_rows], tables.num_frames)
    tracker_offsets, tracker_position = _within_frame(
        tracker.frame[tracker_cols], tables.num_frames
    )
    gt_id, num_gt_ids = _renumber(gt.ident[gt_rows])
    tracker_id, num_tracker_ids = _renumber(tracker.ident[tracker_cols])

    row_of = np.full(len(gt), -1, np.int64)
    row_of[gt_rows] = gt_position
    col_of = np.full(len(tracker), -1, np.int64)
    col_of[tracker_cols] = tracker_position
    keep = same_class & kept_tracker[tables.pair_tracker]
    frame = tables.pair_frame[keep]
    row = row_of[tables.pair_gt[keep]]
    col = col_of[tables.pair_tracker[keep]]
    order = np.lexsort((col, row, frame))
    return ClassFrames(
        num_timesteps=tables.num_frames,
        gt_id=gt_id,
        tracker_id=tracker_id,
        gt_offsets=gt_offsets,
        tracker_offsets=tracker_offsets,
        pair_frame=frame[order],
        pair_row=row[order],
        pair_col=col[order],
        pair_sim=tables.pair_iou[keep][order],
        num_gt_ids=num_gt_ids,
        num_tracker_ids=num_tracker_ids,
        num_gt_dets=len(gt_rows),
        num_tracker_dets=len(tracker_cols),
    )
