"""The Cell Tracking Challenge's biological measures: CT, TF, BC(i), CCA, and the checks of Valid.

All read the matched detections (:class:`.ctc_matching.Detections`) and the lineage files
(``L B E P`` rows). The rules are py-ctcmetrics', including the ones that are arguable and
kept so that the numbers agree: a reference object whose result object is matched to several
reference objects counts as unmatched for CT and TF; TF stops looking at a result track's
other reference tracks once it has found one it follows completely; BC compares a division's
daughters by the frame where both daughters exist.
"""

from __future__ import annotations

import numpy as np

from .ctc_matching import Detections

__all__ = ["bc", "cca", "ct", "division_counts", "frame_matches", "tf", "validity_problems"]


def _row_of(tracks: np.ndarray, labels) -> np.ndarray:
    """The first row of ``tracks`` with each label (KeyError-free: labels must be tracks)."""
    order = np.argsort(tracks[:, 0], kind="stable")
    at = np.searchsorted(tracks[order, 0], labels).clip(max=max(len(tracks) - 1, 0))
    rows = order[at]
    missing = tracks[rows, 0] != labels
    if np.any(missing):
        raise ValueError(f"label {np.asarray(labels)[missing][0]} is in the masks but not a track")
    return rows


def _unique_assignment(found: Detections) -> np.ndarray:
    """Per reference object: its result object's label if that one matches only it, else 0."""
    value = np.zeros(len(found.ref_label), np.int64)
    unique = found.comp_match_counts()[found.comp_vertex()] == 1
    value[found.ref_vertex()[unique]] = found.match_comp[unique]
    return value


def ct(found: Detections, ref_tracks, comp_tracks) -> float:
    """CT: the share of reference tracks the result follows whole, with the same begin and end."""
    value = _unique_assignment(found)
    order = np.argsort(found.ref_label, kind="stable")
    labels, start = np.unique(found.ref_label[order], return_index=True)
    lowest = np.minimum.reduceat(value[order], start) if len(order) else value
    highest = np.maximum.reduceat(value[order], start) if len(order) else value
    followed = (lowest == highest) & (lowest > 0)
    ref_rows = _row_of(ref_tracks, labels[followed])
    comp_rows = _row_of(comp_tracks, lowest[followed])
    same = (ref_tracks[ref_rows, 1] == comp_tracks[comp_rows, 1]) & (
        ref_tracks[ref_rows, 2] == comp_tracks[comp_rows, 2]
    )
    return float(2 * int(np.sum(same)) / (len(comp_tracks) + len(ref_tracks)))


def _fractions(found: Detections, ref_tracks) -> dict:
    """For each (result track, reference track): the longest run of frames in which the
    result object is the reference object's only match, over the reference track's length."""
    value = _unique_assignment(found)
    rows = _row_of(ref_tracks, found.ref_label)
    begin, end = ref_tracks[rows, 1], ref_tracks[rows, 2]
    keep = (value > 0) & (found.ref_frame >= begin) & (found.ref_frame <= end)
    ref, comp, frame = found.ref_label[keep], value[keep], found.ref_frame[keep]
    length = (end - begin + 1)[keep]
    order = np.lexsort((frame, ref))
    ref, comp, frame, length = ref[order], comp[order], frame[order], length[order]
    new_run = np.ones(len(ref), bool)
    new_run[1:] = (ref[1:] != ref[:-1]) | (comp[1:] != comp[:-1]) | (frame[1:] != frame[:-1] + 1)
    run = np.cumsum(new_run) - 1
    run_length = np.bincount(run)
    starts = np.flatnonzero(new_run)
    fractions: dict = {}
    for r, c, n, size in zip(
        ref[starts].tolist(), comp[starts].tolist(), run_length.tolist(), length[starts].tolist()
    ):
        per_comp = fractions.setdefault(c, {})
        per_comp[r] = max(per_comp.get(r, 0), n / size)
    return fractions


def tf(found: Detections, ref_tracks) -> float:
    """TF: the mean, over reference tracks the result finds at all, of the longest share of
    the track one result track follows without a break."""
    best = {int(label): 0 for label in ref_tracks[:, 0]}
    for _, per_ref in sorted(_fractions(found, ref_tracks).items()):
        for ref, fraction in sorted(per_ref.items()):
            if best[ref] == 1:
                continue
            best[ref] = max(best[ref], fraction)
            if fraction == 1:  # the reference's early exit, kept for equal numbers
                break
    found_any = [value for value in best.values() if value > 0]
    return float(np.mean(found_any)) if found_any else 0


def _divisions(tracks: np.ndarray) -> np.ndarray:
    """Labels of the tracks that end in a division (two or more children), sorted."""
    parents, counts = np.unique(tracks[:, 3], return_counts=True)
    return parents[(parents > 0) & (counts > 1)]


def frame_matches(found: Detections) -> _MatchesByFrame:
    """The per-frame match lookups BC needs (build once for several tolerances)."""
    return _MatchesByFrame(found)


class _MatchesByFrame:
    """Frame t's matches as lookups: reference label -> result label, result label -> count."""

    def __init__(self, found: Detections):
        self.ref_to_comp = [dict() for _ in range(found.n_frames)]
        self.comp_count = [dict() for _ in range(found.n_frames)]
        for t, r, c in zip(
            found.match_frame.tolist(), found.match_ref.tolist(), found.match_comp.tolist()
        ):
            self.ref_to_comp[t][r] = c
            self.comp_count[t][c] = self.comp_count[t].get(c, 0) + 1

    def unique_match(self, t: int, ref: int, comp: int) -> bool:
        """Whether at frame t the reference ``ref`` is matched to ``comp``, and ``comp`` to
        nothing else."""
        if not 0 <= t < len(self.ref_to_comp):
            return False
        return self.ref_to_comp[t].get(ref) == comp and self.comp_count[t].get(comp) == 1


def _children(tracks: np.ndarray, parent: int) -> list:
    rows = tracks[tracks[:, 3] == parent]
    return list(zip(rows[:, 0].tolist(), rows[:, 1].tolist()))


def _same_division(matches, ref, comp, i: int) -> bool:
    (ref_label, ref_end, ref_children), (comp_label, comp_end, comp_children) = ref, comp
    if len(ref_children) != len(comp_children) or abs(ref_end - comp_end) > i:
        return False
    if not matches.unique_match(min(ref_end, comp_end), ref_label, comp_label):
        return False
    found = set()
    for ref_child, ref_birth in ref_children:
        for comp_child, comp_birth in comp_children:
            if abs(ref_birth - comp_birth) > i:
                continue
            if matches.unique_match(max(ref_birth, comp_birth), ref_child, comp_child):
                found.add(comp_child)
                break
    return len(found) == len(ref_children)


def division_counts(
    found: Detections, ref_tracks, comp_tracks, i: int, *, matches=None
) -> tuple[int, int, int]:
    """True positive, false positive and false negative divisions with a tolerance of i frames.

    A result division matches a reference division if the parents end at most i frames
    apart and match at the earlier end, and every reference daughter matches a distinct
    result daughter born at most i frames from it, at the later of the two births.
    """
    ref_div, comp_div = _divisions(ref_tracks), _divisions(comp_tracks)
    if len(ref_div) == 0:
        return 0, len(comp_div), 0
    if len(comp_div) == 0:
        return 0, 0, len(ref_div)
    matches = matches or frame_matches(found)
    ref_events = [
        (label, int(ref_tracks[ref_tracks[:, 0] == label][0, 2]), _children(ref_tracks, label))
        for label in ref_div.tolist()
    ]
    ref_ends = np.array([event[1] for event in ref_events])
    tp = 0
    for label in comp_div.tolist():
        comp_event = (
            label,
            int(comp_tracks[comp_tracks[:, 0] == label][0, 2]),
            _children(comp_tracks, label),
        )
        for k in np.flatnonzero(np.abs(ref_ends - comp_event[1]) <= i).tolist():
            tp += _same_division(matches, ref_events[k], comp_event, i)
    return tp, len(comp_div) - tp, len(ref_div) - tp


def bc(tp: int, fp: int, fn: int) -> float | None:
    """BC(i): the F1 score of the division counts; None without reference divisions."""
    if tp + fn == 0:
        return None
    precision = tp / max(tp + fp, 1)
    recall = tp / max(tp + fn, 1)
    return 2 * (precision * recall) / max(precision + recall, 0.0001)


def _cycle_lengths(tracks: np.ndarray) -> np.ndarray:
    """``end - begin`` of the tracks that start at a division and end in one."""
    divides = _divisions(tracks)
    whole = np.isin(tracks[:, 0], divides) & np.isin(tracks[:, 3], divides)
    return tracks[whole, 2] - tracks[whole, 1]


def cca(ref_tracks, comp_tracks) -> float | None:
    """CCA: 1 - the largest gap between the distributions of whole cell-cycle lengths.

    None if the reference has no whole cycle, 0 if the result has none.
    """
    ref_lengths = _cycle_lengths(ref_tracks)
    if len(ref_lengths) == 0:
        return None
    comp_lengths = _cycle_lengths(comp_tracks)
    if len(comp_lengths) == 0:
        return 0
    size = int(max(ref_lengths.max(), comp_lengths.max())) + 1
    ref_hist = np.bincount(ref_lengths, minlength=size).astype(np.float64)
    comp_hist = np.bincount(comp_lengths, minlength=size).astype(np.float64)
    ref_cdf = np.cumsum(ref_hist / ref_hist.sum())
    comp_cdf = np.cumsum(comp_hist / comp_hist.sum())
    return float(1 - np.max(np.abs(ref_cdf - comp_cdf)))


def validity_problems(tracks, masks_labels: Detections, n_masks: int) -> list[str]:
    """Why a result is not a valid CTC result (an empty list if it is).

    Checks as py-ctcmetrics: a track file with tracks, parents >= 0 that exist and end
    before their children begin, unique labels, no track ending before it begins, and the
    labels of each mask exactly the tracks alive in its frame.
    """
    if tracks is None:
        return ["no res_track.txt"]
    if len(tracks) == 0:
        return ["no tracks in res_track.txt"]
    problems = []
    label, begin, end, parent = tracks.T
    if np.any(parent < 0):
        problems.append(f"negative parent in track {tracks[parent < 0][0].tolist()}")
    if len(np.unique(label)) != len(label):
        problems.append("track labels are not unique")
    if np.any(end < begin):
        problems.append(f"track {tracks[end < begin][0].tolist()} ends before it begins")
    for row in tracks[parent > 0]:
        rows = tracks[label == row[3]]
        if len(rows) != 1:
            problems.append(f"parent {row[3]} of track {row[0]} is not one track")
        elif rows[0, 2] >= row[1]:
            problems.append(f"parent {rows[0].tolist()} ends after child {row.tolist()} begins")
    problems += _mask_problems(tracks, masks_labels, n_masks)
    return problems


def _mask_problems(tracks, found: Detections, n_masks: int) -> list[str]:
    span = np.maximum(tracks[:, 2] - tracks[:, 1] + 1, 0)
    frame = np.repeat(tracks[:, 1], span) + (
        np.arange(span.sum()) - np.repeat(np.cumsum(span) - span, span)
    )
    label = np.repeat(tracks[:, 0], span)
    inside = (frame >= 0) & (frame < n_masks)
    expected = {(f, v) for f, v in zip(frame[inside].tolist(), label[inside].tolist())}
    present = set(zip(found.comp_frame.tolist(), found.comp_label.tolist()))
    problems = [
        f"label {v} in mask {f} but not in res_track.txt" for f, v in sorted(present - expected)[:3]
    ]
    problems += [
        f"label {v} in res_track.txt but not in mask {f}" for f, v in sorted(expected - present)[:3]
    ]
    return problems
