"""Per-frame work shared by the MOT measures: dense frame matrices, matchings and exact sums.

TrackEval computes each frame's matching with ``linear_sum_assignment`` on a dense matrix and
adds floats frame by frame. To give its numbers to the last bit (its CSV files print every
digit), the helpers here solve the same dense problems only where the answer is not forced,
and add in the same order: within a frame in row order from 0, then frame after frame.
"""

from __future__ import annotations

import numpy as np

__all__ = ["forced", "frame_matrix", "per_frame_sums", "running_total", "solve_frame"]


def forced(frame: np.ndarray, row: np.ndarray, col: np.ndarray, num_frames: int) -> np.ndarray:
    """Whether each frame's edges share no row and no column (they are then the matching).

    Where the positive entries of a frame's score matrix form a matching, every optimal
    assignment takes all of them (leaving one out loses its positive score), so the
    assignment's answer on positive entries is known without solving.
    """
    clash = np.zeros(num_frames, bool)
    for node in (row, col):
        if len(frame):
            key = frame * (int(node.max()) + 1) + node
            _, first, counts = np.unique(key, return_index=True, return_counts=True)
            clash[frame[first[counts > 1]]] = True
    return ~clash


def frame_matrix(n_rows: int, n_cols: int, row, col, values) -> np.ndarray:
    """A frame's dense (n_rows, n_cols) matrix with ``values`` at (row, col), 0 elsewhere."""
    matrix = np.zeros((n_rows, n_cols))
    matrix[row, col] = values
    return matrix


def solve_frame(score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TrackEval's matching of one frame: ``linear_sum_assignment(-score)``."""
    from scipy.optimize import linear_sum_assignment

    return linear_sum_assignment(-score)


def per_frame_sums(frame: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's sum of ``values`` (rows of a (M, k) array, frame-sorted), added in order.

    The sum of a frame starts at 0 and adds its rows one by one, as Python's ``sum`` over the
    frame's matches does; numpy's own reductions group the terms differently.

    Returns
    -------
    frames, sums : ndarray
        The frames that have rows, and their sums ((F, k)).
    """
    values = np.asarray(values, dtype=np.float64)
    frames, starts, lengths = np.unique(frame, return_index=True, return_counts=True)
    sums = np.zeros((len(frames), *values.shape[1:]))
    for j in range(int(lengths.max(initial=0))):
        longer = lengths > j
        sums[longer] = sums[longer] + values[starts[longer] + j]
    return frames, sums


def running_total(sums: np.ndarray) -> np.ndarray:
    """``0 + sums[0] + sums[1] + ...`` in that order (over the first axis)."""
    if not len(sums):
        return np.zeros(sums.shape[1:])
    return np.cumsum(sums, axis=0)[-1]
