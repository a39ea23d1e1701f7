"""The identity measures IDF1, IDP, IDR (Ristani et al. 2016) with TrackEval's numbers.

Each ground-truth track is paired with at most one tracker track for the whole sequence, the
pairing that maximises the frames where the two are matched (IoU >= 0.5); IDTP counts those
frames, IDFN and IDFP the rest of each side's masks. The matched-frame counts come from the
overlapping pairs in one pass; the pairing is TrackEval's own assignment problem, solved on
the same matrix so that ties fall the same way.
"""

from __future__ import annotations

import numpy as np

from .mots_classes import ClassFrames

__all__ = ["FIELDS", "combine_sequences", "evaluate"]

INTEGER_FIELDS = ["IDTP", "IDFN", "IDFP"]
FLOAT_FIELDS = ["IDF1", "IDR", "IDP"]
FIELDS = FLOAT_FIELDS + INTEGER_FIELDS
THRESHOLD = 0.5


def evaluate(data: ClassFrames) -> dict:
    """Identity's fields for one class of one sequence, as TrackEval's ``Identity``.

    Parameters
    ----------
    data : ClassFrames

    Returns
    -------
    dict
        IDF1, IDR, IDP, IDTP, IDFN, IDFP.
    """
    from scipy.optimize import linear_sum_assignment

    res = {field: 0 for field in FIELDS}
    if data.num_tracker_dets == 0:
        res["IDFN"] = data.num_gt_dets
        return res
    if data.num_gt_dets == 0:
        res["IDFP"] = data.num_tracker_dets
        return res
    n_gt, n_tracker = data.num_gt_ids, data.num_tracker_ids
    hit = np.greater_equal(data.pair_sim, THRESHOLD)
    cell = data.pair_gt[hit] * n_tracker + data.pair_tracker[hit]
    potential = np.bincount(cell, minlength=n_gt * n_tracker).astype(float)
    potential = potential.reshape(n_gt, n_tracker)
    gt_count = np.bincount(data.gt_id, minlength=n_gt).astype(float)
    tracker_count = np.bincount(data.tracker_id, minlength=n_tracker).astype(float)

    # A ground-truth track left unpaired costs its masks as misses (its own dummy column),
    # a tracker track left unpaired its masks as false positives (its own dummy row).
    size = n_gt + n_tracker
    fp_mat = np.zeros((size, size))
    fn_mat = np.zeros((size, size))
    fp_mat[n_gt:, :n_tracker] = 1e10
    fn_mat[:n_gt, n_tracker:] = 1e10
    fn_mat[:n_gt, :n_tracker] = gt_count[:, np.newaxis]
    fn_mat[np.arange(n_gt), n_tracker + np.arange(n_gt)] = gt_count
    fp_mat[:n_gt, :n_tracker] = tracker_count[np.newaxis, :]
    fp_mat[n_gt + np.arange(n_tracker), np.arange(n_tracker)] = tracker_count
    fn_mat[:n_gt, :n_tracker] -= potential
    fp_mat[:n_gt, :n_tracker] -= potential

    rows, cols = linear_sum_assignment(fn_mat + fp_mat)
    res["IDFN"] = fn_mat[rows, cols].sum().astype(int)
    res["IDFP"] = fp_mat[rows, cols].sum().astype(int)
    res["IDTP"] = (gt_count.sum() - res["IDFN"]).astype(int)
    return _final_fields(res)


def _final_fields(res: dict) -> dict:
    res["IDR"] = res["IDTP"] / np.maximum(1.0, res["IDTP"] + res["IDFN"])
    res["IDP"] = res["IDTP"] / np.maximum(1.0, res["IDTP"] + res["IDFP"])
    res["IDF1"] = res["IDTP"] / np.maximum(1.0, res["IDTP"] + 0.5 * res["IDFP"] + 0.5 * res["IDFN"])
    return {field: res[field] for field in FIELDS}


def combine_sequences(all_res: dict) -> dict:
    """Identity over several sequences (``{sequence: fields}``, in TrackEval's order)."""
    return _final_fields({f: sum(r[f] for r in all_res.values()) for f in INTEGER_FIELDS})
