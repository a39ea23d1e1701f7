"""The Cell Tracking Challenge's detection matching, from one contingency table per frame.

A reference object G (a marker of ``TRA`` or a cell of ``SEG``) is matched to the result
object R that covers more than half of it, ``|R ∩ G| > 0.5 |G|``: each reference object has
at most one match in a frame, a result object may match several (a merge). Everything the
measures need is in :class:`Detections`: the objects of both sides frame by frame and the
matched pairs, as flat columns. Labels are counted exactly in any dtype: py-ctcmetrics
shifts the result labels by the largest reference label + 1 in the mask's own dtype, which
wraps uint8 masks and uint16 labels near 65,535; nothing is shifted here.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..io import read_frames
from ..tables import overlap_frames
from .ctc_files import SegEntry
from .frames import frame_tables, majority, object_pairs, objects_of, positions

__all__ = ["Detections", "detections", "merge_gap_links", "seg_score"]


@dataclass(frozen=True)
class Detections:
    """The objects of a result and its reference in every frame, and the matched pairs.

    Attributes
    ----------
    n_frames : int
    ref_frame, ref_label : ndarray of int64
        Every reference object (frame, label), sorted by frame and then label.
    comp_frame, comp_label : ndarray of int64
        Every result object, in the same order.
    match_frame, match_ref, match_comp : ndarray of int64
        The matched pairs, sorted by frame and then reference label.
    match_iou : ndarray of float64
        The Jaccard index of each matched pair.
    """

    n_frames: int
    ref_frame: np.ndarray
    ref_label: np.ndarray
    comp_frame: np.ndarray
    comp_label: np.ndarray
    match_frame: np.ndarray
    match_ref: np.ndarray
    match_comp: np.ndarray
    match_iou: np.ndarray

    def ref_vertex(self) -> np.ndarray:
        """The position among the reference objects of each matched pair's reference."""
        return _vertex(self.ref_frame, self.ref_label, self.match_frame, self.match_ref)

    def comp_vertex(self) -> np.ndarray:
        """The position among the result objects of each matched pair's result object."""
        return _vertex(self.comp_frame, self.comp_label, self.match_frame, self.match_comp)

    def comp_match_counts(self) -> np.ndarray:
        """How many reference objects each result object is matched to."""
        return np.bincount(self.comp_vertex(), minlength=len(self.comp_label))

    def relabel(self, ref_map, comp_map) -> Detections:
        """The same detections with labels passed through two label -> label functions."""
        return replace(
            self,
            ref_label=ref_map(self.ref_label),
            comp_label=comp_map(self.comp_label),
            match_ref=ref_map(self.match_ref),
            match_comp=comp_map(self.match_comp),
        )


def _vertex(frames, labels, want_frames, want_labels) -> np.ndarray:
    """Positions of (frame, label) pairs among the sorted (frames, labels) columns."""
    if len(want_frames) == 0:
        return np.zeros(0, np.intp)
    ids, inverse = np.unique(np.concatenate([labels, want_labels]), return_inverse=True)
    codes = frames * len(ids) + inverse[: len(labels)]
    wanted = want_frames * len(ids) + inverse[len(labels) :]
    return positions(codes, wanted, what="object")


def _int64(labels: np.ndarray) -> np.ndarray:
    if labels.dtype == np.uint64 and len(labels) and labels.max() > np.iinfo(np.int64).max:
        raise ValueError("labels above 2**63 - 1 are not supported")
    return labels.astype(np.int64)


def detections(result_masks, reference_masks, *, volumes: bool, threads) -> Detections:
    """Match the result masks to the reference masks frame by frame (one table per frame).

    Parameters
    ----------
    result_masks, reference_masks : sequence
        Equally many files or label arrays; item k of each is frame k.
    volumes : bool
        Whether the files are 3-D (multi-page TIFF) volumes.
    threads : int
        Decoding and counting threads.
    """
    tables = frame_tables(result_masks, reference_masks, volumes=volumes, threads=threads)
    return _from_tables(tables)


def _from_tables(tables) -> Detections:
    ref = objects_of(tables, "reference")
    comp = objects_of(tables, "result")
    pairs = object_pairs(tables)
    matched = pairs.take(majority(pairs))
    # The pairs are sorted by result label within a frame; the measures want reference order.
    order = np.lexsort((_int64(matched.reference), matched.frame))
    return Detections(
        n_frames=len(tables),
        ref_frame=ref.frame.astype(np.int64),
        ref_label=_int64(ref.label),
        comp_frame=comp.frame.astype(np.int64),
        comp_label=_int64(comp.label),
        match_frame=matched.frame[order].astype(np.int64),
        match_ref=_int64(matched.reference[order]),
        match_comp=_int64(matched.result[order]),
        match_iou=matched.iou[order],
    )


def seg_score(result_masks: list, entries: list[SegEntry], *, volumes: bool, threads) -> float:
    """SEG: the mean Jaccard index of every reference cell with its majority match (0 if none).

    A frame annotated on k slices compares those slices of the result volume with the k
    slice files, and counts k times (as py-ctcmetrics counts it).
    """
    full = [entry for entry in entries if entry.path is not None]
    sliced = [entry for entry in entries if entry.path is None]
    total_iou, n_cells = 0.0, 0
    if full:
        found = detections(
            [_result_mask(result_masks, entry) for entry in full],
            [entry.path for entry in full],
            volumes=volumes,
            threads=threads,
        )
        total_iou += float(np.sum(found.match_iou))
        n_cells += len(found.ref_label)
    for entry in sliced:
        found = _from_tables(
            overlap_frames(
                [_result_slices(result_masks, entry, threads)],
                [_reference_slices(entry, threads)],
                threads=threads,
            )
        )
        total_iou += entry.weight * float(np.sum(found.match_iou))
        n_cells += entry.weight * len(found.ref_label)
    return total_iou / max(n_cells, 1)


def _result_mask(result_masks: list, entry: SegEntry):
    if not 0 <= entry.frame < len(result_masks):
        raise ValueError(
            f"SEG frame {entry.frame} has no result mask ({len(result_masks)} result masks)"
        )
    return result_masks[entry.frame]


def _result_slices(result_masks: list, entry: SegEntry, threads) -> np.ndarray:
    volume = read_frames(_result_mask(result_masks, entry), threads=threads)
    z = [z for z, _ in entry.slices]
    if max(z) >= len(volume):
        raise ValueError(
            f"{entry.slices[z.index(max(z))][1]}: slice {max(z)} of a result volume with "
            f"{len(volume)} slices"
        )
    return volume[z]


def _reference_slices(entry: SegEntry, threads) -> np.ndarray:
    return np.concatenate([read_frames(path, threads=threads) for _, path in entry.slices])


def merge_gap_links(tracks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Join every track that is its parent's only child to its parent, and renumber 1, 2, ...

    A tracker that loses a cell for a few frames starts a new track whose parent is the old
    one; py-ctcmetrics joins such chains before HOTA, MOTA, IDF1, CHOTA, MT/ML and FAF (and
    only there). Each track takes the number of the top of its chain, in the sorted order of
    those tops.

    Returns
    -------
    labels, new_labels : ndarray of int64
        The old track labels (sorted) and the number each becomes.
    merged : ndarray of int64, shape (M, 4)
        The joined tracks: for each new number, the first row of its chain in file order,
        with the chain's first begin and last end, labels and parents renumbered (as the
        reference builds them).
    """
    labels = np.unique(tracks[:, 0])
    parents = tracks[:, 3]
    parent_ids, child_counts = np.unique(parents[parents > 0], return_counts=True)
    only = np.isin(parents, parent_ids[child_counts == 1])
    # up[i]: the track an only child i joins, else itself; follow it to the chain's top.
    up = np.arange(len(labels))
    up[positions(labels, tracks[only, 0], what="track")] = positions(
        labels, parents[only], what="parent track"
    )
    top = up.copy()
    for _ in range(len(labels)):  # a chain is at most every track long; a cycle stops here
        higher = up[top]
        if np.array_equal(higher, top):
            break
        top = higher
    tops, new_index = np.unique(top, return_inverse=True)
    new_labels = new_index.astype(np.int64) + 1

    def renumber(values):
        out = np.zeros(len(values), np.int64)
        known = values > 0
        out[known] = new_labels[positions(labels, values[known], what="track")]
        return out

    new_id = renumber(tracks[:, 0])
    _, first = np.unique(new_id, return_index=True)
    first = np.sort(first)
    begin = np.full(len(tops), np.iinfo(np.int64).max)
    end = np.full(len(tops), np.iinfo(np.int64).min)
    np.minimum.at(begin, new_id - 1, tracks[:, 1])
    np.maximum.at(end, new_id - 1, tracks[:, 2])
    kept = new_id[first]
    merged = np.stack(
        [kept, begin[kept - 1], end[kept - 1], renumber(tracks[first, 3])], axis=1
    ).astype(np.int64)
    return labels, new_labels, merged
