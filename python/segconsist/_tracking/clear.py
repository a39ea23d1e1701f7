"""The CLEAR MOT measures (Bernardin & Stiefelhagen 2008) with TrackEval's numbers.

Masks are matched frame by frame at IoU >= 0.5, keeping the previous frame's matches where
possible; MOTA counts misses, false positives and identity switches, MOTP the IoU of the
matches, MT/PT/ML how much of each ground-truth track was matched, Frag how often a matched
track was interrupted. At IoU >= 0.5 the candidate pairs of a frame almost always form a
matching already (a mask's pairs above 0.5 each cover more than half of it), so the
matching is solved, on TrackEval's own score matrix, only in the rare frames where they do
not; switches, fragments and the track counts are then array operations over all matches.
"""

from __future__ import annotations

import numpy as np

from .frame_sums import forced, frame_matrix, per_frame_sums, running_total, solve_frame
from .mots_classes import EPS, ClassFrames

__all__ = ["FIELDS", "combine_sequences", "evaluate"]

INTEGER_FIELDS = ["CLR_TP", "CLR_FN", "CLR_FP", "IDSW", "MT", "PT", "ML", "Frag", "CLR_Frames"]
FLOAT_FIELDS = [
    "MOTA",
    "MOTP",
    "MODA",
    "CLR_Re",
    "CLR_Pr",
    "MTR",
    "PTR",
    "MLR",
    "sMOTA",
    "CLR_F1",
    "FP_per_frame",
    "MOTAL",
    "MOTP_sum",
]
FIELDS = FLOAT_FIELDS + INTEGER_FIELDS
THRESHOLD = 0.5


def _frame_ids(data: ClassFrames, t: int):
    return (
        data.gt_id[data.gt_offsets[t] : data.gt_offsets[t + 1]],
        data.tracker_id[data.tracker_offsets[t] : data.tracker_offsets[t + 1]],
    )


def _matches(data: ClassFrames, effective: np.ndarray) -> np.ndarray:
    """Positions (into the pairs) of every frame's matches, sorted by frame and row."""
    candidate = np.flatnonzero(data.pair_sim >= THRESHOLD - EPS)
    frame = data.pair_frame[candidate]
    is_forced = forced(
        frame, data.pair_row[candidate], data.pair_col[candidate], data.num_timesteps
    )
    matched = {}  # frame -> positions of its matches, for the frames solved so far
    solved = np.unique(frame[~is_forced[frame]]).tolist()
    # The effective frame before each frame (-1 if none): TrackEval's "previous timestep".
    last = np.maximum.accumulate(np.where(effective, np.arange(len(effective)), -1))
    before = np.r_[-1, last[:-1]]
    for t in solved:
        previous = np.full(data.num_gt_ids, np.nan)  # the tracker id each gt had just before
        p = int(before[t])
        if p >= 0:
            chosen = matched.get(p)
            if chosen is None:
                chosen = candidate[slice(*np.searchsorted(frame, [p, p + 1]))]
            previous[data.pair_gt[chosen]] = data.pair_tracker[chosen]
        span = slice(*np.searchsorted(data.pair_frame, [t, t + 1]))
        gt_ids, tracker_ids = _frame_ids(data, t)
        rows, cols = data.pair_row[span], data.pair_col[span]
        similarity = frame_matrix(len(gt_ids), len(tracker_ids), rows, cols, data.pair_sim[span])
        score = tracker_ids[np.newaxis, :] == previous[gt_ids[:, np.newaxis]]
        score = 1000 * score + similarity
        score[similarity < THRESHOLD - EPS] = 0
        match_rows, match_cols = solve_frame(score)
        keep = score[match_rows, match_cols] > 0 + EPS
        hit = np.full(similarity.shape, -1, np.intp)
        hit[rows, cols] = np.arange(span.start, span.stop)
        matched[t] = hit[match_rows[keep], match_cols[keep]]
    chosen = [candidate[is_forced[frame]], *matched.values()]
    positions = np.concatenate(chosen).astype(np.intp)
    return positions[np.lexsort((data.pair_row[positions], data.pair_frame[positions]))]


def evaluate(data: ClassFrames) -> dict:
    """CLEAR's fields for one class of one sequence, as TrackEval's ``CLEAR.eval_sequence``.

    Parameters
    ----------
    data : ClassFrames

    Returns
    -------
    dict
        MOTA, MOTP, MODA, CLR_Re, CLR_Pr, MTR, PTR, MLR, sMOTA, CLR_F1, FP_per_frame,
        MOTAL, MOTP_sum, CLR_TP, CLR_FN, CLR_FP, IDSW, MT, PT, ML, Frag, CLR_Frames.
    """
    res = {field: 0 for field in FIELDS}
    if data.num_tracker_dets == 0:
        res.update(CLR_FN=data.num_gt_dets, ML=data.num_gt_ids, MLR=1.0)
        return res
    if data.num_gt_dets == 0:
        res.update(CLR_FP=data.num_tracker_dets, MLR=1.0)
        return res
    # A frame without ground truth or without tracker masks leaves TrackEval's "previous
    # frame" state alone: tracks continue across it.
    effective = (np.diff(data.gt_offsets) > 0) & (np.diff(data.tracker_offsets) > 0)
    step = np.cumsum(effective) - 1
    matches = _matches(data, effective)
    m_frame = data.pair_frame[matches]
    m_gt, m_tracker = data.pair_gt[matches], data.pair_tracker[matches]

    by_track = np.lexsort((m_frame, m_gt))
    gt_s, tracker_s, step_s = m_gt[by_track], m_tracker[by_track], step[m_frame[by_track]]
    same_track = gt_s[1:] == gt_s[:-1]
    res["IDSW"] = int(np.sum(same_track & (tracker_s[1:] != tracker_s[:-1])))
    run_starts = np.r_[True, ~same_track | (step_s[1:] != step_s[:-1] + 1)]
    frag_count = np.bincount(gt_s[run_starts], minlength=data.num_gt_ids).astype(float)

    gt_count = np.bincount(data.gt_id, minlength=data.num_gt_ids).astype(float)
    matched_count = np.bincount(m_gt, minlength=data.num_gt_ids).astype(float)
    tracked_ratio = matched_count[gt_count > 0] / gt_count[gt_count > 0]
    res["MT"] = int(np.sum(np.greater(tracked_ratio, 0.8)))
    res["PT"] = int(np.sum(np.greater_equal(tracked_ratio, 0.2))) - res["MT"]
    res["ML"] = data.num_gt_ids - res["MT"] - res["PT"]
    res["Frag"] = np.sum(np.subtract(frag_count[frag_count > 0], 1))

    num_matches = len(matches)
    res["CLR_TP"] = num_matches
    res["CLR_FN"] = data.num_gt_dets - num_matches
    res["CLR_FP"] = data.num_tracker_dets - num_matches
    if num_matches:
        _, sums = per_frame_sums(m_frame, data.pair_sim[matches])
        res["MOTP_sum"] = running_total(sums)[()]
    res["CLR_Frames"] = data.num_timesteps
    return _final_fields(res)


def _final_fields(res: dict) -> dict:
    tp, fn, fp, idsw = res["CLR_TP"], res["CLR_FN"], res["CLR_FP"], res["IDSW"]
    num_gt_ids = res["MT"] + res["ML"] + res["PT"]
    res["MTR"] = res["MT"] / np.maximum(1.0, num_gt_ids)
    res["MLR"] = res["ML"] / np.maximum(1.0, num_gt_ids)
    res["PTR"] = res["PT"] / np.maximum(1.0, num_gt_ids)
    res["CLR_Re"] = tp / np.maximum(1.0, tp + fn)
    res["CLR_Pr"] = tp / np.maximum(1.0, tp + fp)
    res["MODA"] = (tp - fp) / np.maximum(1.0, tp + fn)
    res["MOTA"] = (tp - fp - idsw) / np.maximum(1.0, tp + fn)
    res["MOTP"] = res["MOTP_sum"] / np.maximum(1.0, tp)
    res["sMOTA"] = (res["MOTP_sum"] - fp - idsw) / np.maximum(1.0, tp + fn)
    res["CLR_F1"] = tp / np.maximum(1.0, tp + 0.5 * fn + 0.5 * fp)
    res["FP_per_frame"] = fp / np.maximum(1.0, res["CLR_Frames"])
    safe_log_idsw = np.log10(idsw) if idsw > 0 else idsw
    res["MOTAL"] = (tp - fp - safe_log_idsw) / np.maximum(1.0, tp + fn)
    return {field: res[field] for field in FIELDS}


def combine_sequences(all_res: dict) -> dict:
    """CLEAR over several sequences (``{sequence: fields}``, in TrackEval's order)."""
    res = {field: sum(r[field] for r in all_res.values()) for field in INTEGER_FIELDS}
    res["MOTP_sum"] = sum(r["MOTP_sum"] for r in all_res.values())
    return _final_fields(res)
