"""The trajectory scores py-ctcmetrics reports beside the CTC measures: HOTA, CHOTA, IDF1,
MOTA, MT/ML and FAF.

All are functions of the track matrix: entry (r, c) counts the frames in which reference track
r is matched to result track c; column 0 counts the frames in which r is missed, row 0 the
frames in which a result object matches nothing. It is kept sparse (one entry per pair of
tracks that ever meet), so no measure builds a (max label)² matrix. py-ctcmetrics computes
these scores after joining gap links (:func:`.ctc_matching.merge_gap_links`); so does
:mod:`segconsist.compat.ctc`, and the detections given here are already relabelled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .assignment import SparseAssignment
from .ctc_matching import Detections

__all__ = ["TrackMatrix", "chota", "faf", "hota", "idf1", "mota", "mtml", "track_matrix"]


@dataclass(frozen=True)
class TrackMatrix:
    """The nonzero entries of the track matrix, and its row and column sums.

    ``ref``/``comp``/``count`` are the entries with both tracks real; ``row_sum[r]`` counts
    every frame of reference track r (matched or missed) and ``col_sum[c]`` every match or
    false positive of result track c; ``missed`` and ``spurious`` are column 0 and row 0.
    """

    ref: np.ndarray
    comp: np.ndarray
    count: np.ndarray
    row_sum: np.ndarray
    col_sum: np.ndarray
    missed: np.ndarray
    spurious: np.ndarray

    @property
    def total(self) -> float:
        """True positives + false negatives + false positives, every entry of the matrix."""
        return float(self.count.sum() + self.missed.sum() + self.spurious.sum())


def track_matrix(found: Detections) -> TrackMatrix:
    """The track matrix of matched detections (labels are the track numbers)."""
    size_ref = int(max(found.ref_label.max(initial=0), found.match_ref.max(initial=0))) + 1
    size_comp = int(max(found.comp_label.max(initial=0), found.match_comp.max(initial=0))) + 1
    pair_codes, count = np.unique(
        found.match_ref * size_comp + found.match_comp, return_counts=True
    )
    matched_ref = np.zeros(len(found.ref_label), bool)
    matched_ref[found.ref_vertex()] = True
    missed = np.bincount(found.ref_label[~matched_ref], minlength=size_ref).astype(np.float64)
    spurious_labels = found.comp_label[found.comp_match_counts() == 0]
    spurious = np.bincount(spurious_labels, minlength=size_comp).astype(np.float64)
    ref, comp = pair_codes // size_comp, pair_codes % size_comp
    count = count.astype(np.float64)
    row_sum = missed + np.bincount(ref, count, minlength=size_ref)
    col_sum = spurious + np.bincount(comp, count, minlength=size_comp)
    return TrackMatrix(ref, comp, count, row_sum, col_sum, missed, spurious)


def hota(matrix: TrackMatrix) -> dict:
    """HOTA as py-ctcmetrics computes it from the CTC matching (one threshold, the majority)."""
    a = matrix.count / (matrix.row_sum[matrix.ref] + matrix.col_sum[matrix.comp] - matrix.count)
    return {"HOTA": np.sqrt(np.sum(matrix.count * a) / matrix.total)}


def _ancestry(tracks: np.ndarray, size: int):
    """Sparse (size x size) membership: entry (x, y) if y is x, an ancestor or a descendant."""
    from scipy.sparse import coo_array

    parent = np.zeros(size, np.int64)
    labels = tracks[:, 0]
    parent[labels] = tracks[:, 3]
    parent[parent >= size] = 0
    parent[parent == np.arange(size)] = 0  # a joined chain may name itself as parent
    rows, cols = [labels], [labels]
    above = parent[labels]
    below = labels
    for _ in range(size):
        alive = above > 0
        if not alive.any():
            break
        below, above = below[alive], above[alive]
        rows += [below, above]
        cols += [above, below]
        above = parent[above]
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    member = coo_array((np.ones(len(rows)), (rows, cols)), shape=(size, size)).tocsr()
    member.data[:] = 1.0  # an entry reached twice is still one member
    return member


def chota(matrix: TrackMatrix, ref_tracks: np.ndarray, comp_tracks: np.ndarray) -> dict:
    """CHOTA: HOTA with each track's association judged over its whole lineage (its clique:
    itself, its ancestors and its descendants), on both sides."""
    from scipy.sparse import coo_array

    size_ref = max(len(matrix.row_sum), int(ref_tracks[:, 0].max(initial=0)) + 1)
    size_comp = max(len(matrix.col_sum), int(comp_tracks[:, 0].max(initial=0)) + 1)
    ref_cliques = _ancestry(ref_tracks, size_ref)
    comp_cliques = _ancestry(comp_tracks, size_comp)
    inner = coo_array((matrix.count, (matrix.ref, matrix.comp)), shape=(size_ref, size_comp))
    shared = (ref_cliques @ inner.tocsr() @ comp_cliques.T).tocsr()
    shared.sum_duplicates()
    shared = shared.tocoo()
    codes = shared.row.astype(np.int64) * size_comp + shared.col
    order = np.argsort(codes)
    # Every entry of the track matrix lies in its own cliques, so it is among `codes`.
    at = order[np.searchsorted(codes, matrix.ref * size_comp + matrix.comp, sorter=order)]
    tpa = shared.data[at]
    row_sum = np.zeros(size_ref)
    row_sum[: len(matrix.row_sum)] = matrix.row_sum
    col_sum = np.zeros(size_comp)
    col_sum[: len(matrix.col_sum)] = matrix.col_sum
    ref_total = (ref_cliques @ row_sum)[matrix.ref]
    comp_total = (comp_cliques @ col_sum)[matrix.comp]
    a = tpa / (ref_total + comp_total - tpa)
    return {"CHOTA": np.sqrt(np.sum(matrix.count * a) / matrix.total)}


def idf1(matrix: TrackMatrix) -> dict:
    """IDF1, IDP, IDR and their counts: the one-to-one assignment of reference to result
    tracks that shares the most frames (solved on the pairs that meet)."""
    idtp = 0.0
    if len(matrix.count):
        taken = SparseAssignment(matrix.ref, matrix.comp).solve(-matrix.count)
        idtp = float(matrix.count[taken].sum())
    idfn = float(matrix.row_sum[1:].sum()) - idtp
    idfp = float(matrix.col_sum[1:].sum()) - idtp
    return {
        "IDF1": 2 * idtp / (2 * idtp + idfp + idfn),
        "IDP": idtp / (idtp + idfp),
        "IDR": idtp / (idtp + idfn),
        "IDTP": idtp,
        "IDFP": idfp,
        "IDFN": idfn,
    }


def mota(found: Detections) -> dict:
    """MOTA and its counts (CLEAR MOT on the CTC matching); a result object matched to k
    reference objects is k - 1 false positives and k - 1 multiple assignments."""
    n_frames_pairs = len(found.match_ref)
    tp = n_frames_pairs
    fn = len(found.ref_label) - tp
    distinct = len(np.unique(found.comp_vertex()))
    fp = len(found.comp_label) - distinct
    multi = tp - distinct
    # An identity switch: a reference track's match differs from its previous match.
    order = np.lexsort((found.match_frame, found.match_ref))
    ref, comp = found.match_ref[order], found.match_comp[order]
    idsw = int(np.sum((ref[1:] == ref[:-1]) & (comp[1:] != comp[:-1])))
    return {
        "MOTA": 1 - (fn + fp + idsw + multi) / (tp + fn),
        "TP": tp,
        "FP": fp,
        "FN": fn,
        "IDSW": idsw,
        "MULTI-ASSIGNMENTS": multi,
        "Precision": tp / (tp + fp),
        "Recall": tp / (tp + fn),
    }


def mtml(matrix: TrackMatrix) -> dict:
    """MT and ML: reference tracks whose largest entry of their row (the frames missed
    included, as py-ctcmetrics takes it) is at least 80 % / under 20 % of their frames."""
    largest = matrix.missed.copy()
    np.maximum.at(largest, matrix.ref, matrix.count)
    total, largest = matrix.row_sum[1:], largest[1:]
    present = total > 0
    ratio = largest[present] / total[present]
    return {
        "MT": np.sum(ratio >= 0.8) / np.sum(present),
        "ML": np.sum(ratio < 0.2) / np.sum(present),
    }


def faf(found: Detections) -> dict:
    """FAF: false alarms per frame, a false alarm being a result object not matched to
    exactly one reference object."""
    false_alarms = int(np.sum(found.comp_match_counts() != 1))
    return {"FAF": false_alarms / found.n_frames, "Frames": found.n_frames}
