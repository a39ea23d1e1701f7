"""HOTA (Luiten et al., IJCV 2021) of one class of one sequence, with TrackEval's numbers.

HOTA matches ground-truth and tracker masks frame by frame, preferring pairs whose ids are
aligned over the whole sequence, then scores detection (DetA), association (AssA) and
localisation (LocA) at 19 IoU thresholds α = 0.05, 0.10, ..., 0.95. The global alignment of
two ids sums, over frames, each pair's IoU normalised by the IoUs its two masks have with
all others (TrackEval's ``sim_iou``). Everything is computed from the overlapping pairs;
a frame's assignment is solved (on TrackEval's own dense matrix, for its tie-breaking) only
where the pairs do not form a matching already, and the per-threshold accumulation is one
array operation over all frames.
"""

from __future__ import annotations

import numpy as np

from .frame_sums import forced, frame_matrix, per_frame_sums, running_total, solve_frame
from .mots_classes import EPS, ClassFrames

__all__ = ["ALPHAS", "FIELDS", "combine_sequences", "evaluate"]

#: The thresholds, exactly as TrackEval builds them.
ALPHAS = np.arange(0.05, 0.99, 0.05)
FLOAT_ARRAY_FIELDS = ["HOTA", "DetA", "AssA", "DetRe", "DetPr", "AssRe", "AssPr", "LocA", "OWTA"]
INTEGER_ARRAY_FIELDS = ["HOTA_TP", "HOTA_FN", "HOTA_FP"]
FLOAT_FIELDS = ["HOTA(0)", "LocA(0)", "HOTALocA(0)"]
FIELDS = FLOAT_ARRAY_FIELDS + INTEGER_ARRAY_FIELDS + FLOAT_FIELDS


def _empty(data: ClassFrames) -> dict:
    res = {field: np.zeros(len(ALPHAS)) for field in FLOAT_ARRAY_FIELDS + INTEGER_ARRAY_FIELDS}
    res.update({field: 0 for field in FLOAT_FIELDS})
    missing = "HOTA_FN" if data.num_tracker_dets == 0 else "HOTA_FP"
    count = data.num_gt_dets if data.num_tracker_dets == 0 else data.num_tracker_dets
    res[missing] = count * np.ones(len(ALPHAS))
    res["LocA"] = np.ones(len(ALPHAS))
    res["LocA(0)"] = 1.0
    return res


def _sim_iou(data: ClassFrames) -> np.ndarray:
    """Each pair's IoU over (its row's sum + its column's sum - itself), as TrackEval adds.

    With at most two pairs in every row and column of a frame, the sums are exact whatever
    the order; frames with more are recomputed on the dense matrix, as TrackEval does.
    """
    frame, row, col, sim = data.pair_frame, data.pair_row, data.pair_col, data.pair_sim
    if not len(sim):
        return sim.copy()
    sums = []
    crowded = np.zeros(data.num_timesteps, bool)
    for node in (row, col):
        key = frame * (int(node.max()) + 1) + node
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
        sums.append(np.bincount(inverse, weights=sim)[inverse])
        crowded[frame[counts[inverse] > 2]] = True
    denom = sums[1] + sums[0] - sim
    sim_iou = np.where(denom > EPS, sim / np.where(denom > EPS, denom, 1.0), 0.0)
    for t in np.flatnonzero(crowded).tolist():
        span = slice(*np.searchsorted(frame, [t, t + 1]))
        matrix = _frame_sim(data, t, span)
        denom_t = matrix.sum(0)[np.newaxis, :] + matrix.sum(1)[:, np.newaxis] - matrix
        dense = np.zeros_like(matrix)
        mask = denom_t > EPS
        dense[mask] = matrix[mask] / denom_t[mask]
        sim_iou[span] = dense[row[span], col[span]]
    return sim_iou


def _frame_sim(data: ClassFrames, t: int, span: slice) -> np.ndarray:
    n_rows = int(data.gt_offsets[t + 1] - data.gt_offsets[t])
    n_cols = int(data.tracker_offsets[t + 1] - data.tracker_offsets[t])
    return frame_matrix(
        n_rows, n_cols, data.pair_row[span], data.pair_col[span], data.pair_sim[span]
    )


def _matches(data: ClassFrames, alignment: np.ndarray) -> np.ndarray:
    """Positions (into the pairs) of each frame's matched pairs, sorted by frame and row."""
    frame = data.pair_frame
    is_forced = forced(frame, data.pair_row, data.pair_col, data.num_timesteps)
    chosen = [np.flatnonzero(is_forced[frame])]
    for t in np.unique(frame[~is_forced[frame]]).tolist():
        span = slice(*np.searchsorted(frame, [t, t + 1]))
        gt_ids = data.gt_id[data.gt_offsets[t] : data.gt_offsets[t + 1]]
        tracker_ids = data.tracker_id[data.tracker_offsets[t] : data.tracker_offsets[t + 1]]
        similarity = _frame_sim(data, t, span)
        score = alignment[gt_ids[:, np.newaxis], tracker_ids[np.newaxis, :]] * similarity
        rows, cols = solve_frame(score)
        hit = np.zeros(similarity.shape, np.intp) - 1
        hit[data.pair_row[span], data.pair_col[span]] = np.arange(span.start, span.stop)
        picked = hit[rows, cols]
        chosen.append(picked[picked >= 0])
    matched = np.concatenate(chosen)
    return matched[np.lexsort((data.pair_row[matched], frame[matched]))]


def evaluate(data: ClassFrames) -> dict:
    """HOTA's fields for one class of one sequence, as TrackEval's ``HOTA.eval_sequence``.

    Parameters
    ----------
    data : ClassFrames

    Returns
    -------
    dict
        Arrays over :data:`ALPHAS` for HOTA, DetA, AssA, DetRe, DetPr, AssRe, AssPr, LocA,
        OWTA, HOTA_TP, HOTA_FN, HOTA_FP; numbers for HOTA(0), LocA(0), HOTALocA(0).
    """
    if data.num_tracker_dets == 0 or data.num_gt_dets == 0:
        return _empty(data)
    n_gt, n_tracker = data.num_gt_ids, data.num_tracker_ids
    gt_count = np.bincount(data.gt_id, minlength=n_gt).astype(float)[:, np.newaxis]
    tracker_count = np.bincount(data.tracker_id, minlength=n_tracker).astype(float)[np.newaxis]
    pair_gt, pair_tracker = data.pair_gt, data.pair_tracker
    cell = pair_gt * n_tracker + pair_tracker
    # bincount adds in input order, frame after frame, as TrackEval's per-frame "+=".
    potential = np.bincount(cell, weights=_sim_iou(data), minlength=n_gt * n_tracker)
    potential = potential.reshape(n_gt, n_tracker)
    alignment = potential / (gt_count + tracker_count - potential)

    matched = _matches(data, alignment)
    m_sim = data.pair_sim[matched]
    passing = m_sim[:, np.newaxis] >= ALPHAS[np.newaxis, :] - EPS  # (matches, alphas)
    res = {}
    res["HOTA_TP"] = passing.sum(axis=0).astype(float)
    res["HOTA_FN"] = data.num_gt_dets - res["HOTA_TP"]
    res["HOTA_FP"] = data.num_tracker_dets - res["HOTA_TP"]
    _, frame_sums = per_frame_sums(data.pair_frame[matched], np.where(passing, m_sim[:, None], 0))
    loc_sum = running_total(frame_sums)

    n_cells = n_gt * n_tracker
    alpha_cell = np.arange(len(ALPHAS))[np.newaxis, :] * n_cells + cell[matched][:, np.newaxis]
    matches_counts = (
        np.bincount(alpha_cell[passing], minlength=len(ALPHAS) * n_cells)
        .astype(float)
        .reshape(len(ALPHAS), n_gt, n_tracker)
    )
    # All thresholds at once: each threshold's (gt, tracker) slab is summed as one contiguous
    # block, as TrackEval's np.sum of that threshold's matrix does.
    tp = np.maximum(1, res["HOTA_TP"])
    ass_a = matches_counts / np.maximum(1, gt_count + tracker_count - matches_counts)
    res["AssA"] = np.sum(matches_counts * ass_a, axis=(1, 2)) / tp
    ass_re = matches_counts / np.maximum(1, gt_count)
    res["AssRe"] = np.sum(matches_counts * ass_re, axis=(1, 2)) / tp
    ass_pr = matches_counts / np.maximum(1, tracker_count)
    res["AssPr"] = np.sum(matches_counts * ass_pr, axis=(1, 2)) / tp
    res["LocA"] = np.maximum(1e-10, loc_sum) / np.maximum(1e-10, res["HOTA_TP"])
    return _final_fields(res)


def _final_fields(res: dict) -> dict:
    res["DetRe"] = res["HOTA_TP"] / np.maximum(1, res["HOTA_TP"] + res["HOTA_FN"])
    res["DetPr"] = res["HOTA_TP"] / np.maximum(1, res["HOTA_TP"] + res["HOTA_FP"])
    res["DetA"] = res["HOTA_TP"] / np.maximum(1, res["HOTA_TP"] + res["HOTA_FN"] + res["HOTA_FP"])
    res["HOTA"] = np.sqrt(res["DetA"] * res["AssA"])
    res["OWTA"] = np.sqrt(res["DetRe"] * res["AssA"])
    res["HOTA(0)"] = res["HOTA"][0]
    res["LocA(0)"] = res["LocA"][0]
    res["HOTALocA(0)"] = res["HOTA(0)"] * res["LocA(0)"]
    return {field: res[field] for field in FIELDS}


def combine_sequences(all_res: dict) -> dict:
    """HOTA over several sequences (``{sequence: fields}``, in TrackEval's order)."""
    res = {field: sum(r[field] for r in all_res.values()) for field in INTEGER_ARRAY_FIELDS}
    for field in ("AssRe", "AssPr", "AssA"):
        weighted = sum(r[field] * r["HOTA_TP"] for r in all_res.values())
        res[field] = weighted / np.maximum(1.0, res["HOTA_TP"])
    loc_sum = sum(r["LocA"] * r["HOTA_TP"] for r in all_res.values())
    res["LocA"] = np.maximum(1e-10, loc_sum) / np.maximum(1e-10, res["HOTA_TP"])
    return _final_fields(res)
