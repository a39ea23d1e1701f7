"""TrackEval's ``Count`` metric: how many masks and ids each side has, after preprocessing."""

from __future__ import annotations

from .mots_classes import ClassFrames

__all__ = ["FIELDS", "combine_sequences", "evaluate"]

FIELDS = ["Dets", "GT_Dets", "IDs", "GT_IDs"]


def evaluate(data: ClassFrames) -> dict:
    """Dets, GT_Dets, IDs, GT_IDs and Frames of one class of one sequence."""
    return {
        "Dets": data.num_tracker_dets,
        "GT_Dets": data.num_gt_dets,
        "IDs": data.num_tracker_ids,
        "GT_IDs": data.num_gt_ids,
        "Frames": data.num_timesteps,
    }


def combine_sequences(all_res: dict) -> dict:
    """The counts summed over sequences (TrackEval leaves Frames out here)."""
    return {field: sum(r[field] for r in all_res.values()) for field in FIELDS}
