"""The figure of merit per (frame, object), from the concatenated contingency tables.

For every object A_i of every frame: its best-matching segment of B and their consistency
|A_i & B_j| / |A_i | B_j|, the union of the two best segments, the best union of the segments
taken in order of consistency, and the exact best union of any segments (``docs/method.md``
gives the proof that it is a prefix in the order of |A_i & B_j| / |B_j|). Segments of one frame
are disjoint, so every union is a sum of table entries; all frames are handled at once with
sorts and cumulative sums. :mod:`segconsist.analysis` wraps these columns in
:class:`~segconsist.Consistency`.
"""

from __future__ import annotations

import numpy as np

TABLE_COLUMNS = (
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


def group_starts(sorted_groups):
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


def match_columns(group, n_groups, label, inter, area_own, area_other, *, weak):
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
    starts = group_starts(group_s)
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
    import pandas as pd

    if values.dtype == bool:
        values = values.astype(np.uint8)
    return pd.arrays.IntegerArray(np.ascontiguousarray(values), ~has_value)


def analyse(fo, background_a, background_b, frame_numbers, touching):
    """Build the per-(frame, object) table and the kept pairs from a FrameOverlaps."""
    import pandas as pd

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

    columns = match_columns(row, n_rows, segment, inter, area_object, area_segment, weak=True)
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
        columns=list(TABLE_COLUMNS),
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
