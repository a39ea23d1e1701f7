"""AOGM: the cost of editing a result's lineage graph into the reference's (Matula et al. 2015).

The vertices of each graph are its objects, frame by frame; its edges link an object to the
same label in the next frame (semantic 0) and a parent track's last object to a child track's
first (semantic 1, from the lineage file; a gap between the two frames is allowed). With the
majority matching of :mod:`.ctc_matching`:

- NS (splits): a result vertex matched to k > 1 reference vertices needs k - 1 splits;
- FN: a reference vertex no result vertex matches; FP: a result vertex matching none;
- on the edges between result vertices matched exactly once, mapped onto the reference:
  ED a result edge the reference lacks, EA a reference edge the result lacks (including the
  edges at unmatched vertices), EC an edge both have with different semantics.

Weights 5, 10, 1 (NS, FN, FP) and 1, 1.5, 1 (ED, EA, EC), as the reference: AOGM is a float.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ctc_matching import Detections, _vertex

__all__ = ["GraphEdits", "graph_edits", "lineage_edges"]

VERTEX_WEIGHTS = {"NS": 5, "FN": 10, "FP": 1}
EDGE_WEIGHTS = {"ED": 1, "EA": 1.5, "EC": 1}


@dataclass(frozen=True)
class GraphEdits:
    """The counts of each graph edit, and the size of the reference graph."""

    NS: int
    FN: int
    FP: int
    ED: int
    EA: int
    EC: int
    num_vertices: int
    num_edges: int

    @property
    def aogm_detection(self) -> float:
        return sum(w * getattr(self, key) for key, w in VERTEX_WEIGHTS.items())

    @property
    def aogm_links(self) -> float:
        return sum(w * getattr(self, key) for key, w in EDGE_WEIGHTS.items())

    @property
    def aogm(self) -> float:
        return self.aogm_detection + self.aogm_links

    @property
    def aogm_empty(self) -> float:
        """The cost of building the reference from nothing."""
        return VERTEX_WEIGHTS["FN"] * self.num_vertices + EDGE_WEIGHTS["EA"] * self.num_edges

    def det(self) -> float:
        empty = VERTEX_WEIGHTS["FN"] * self.num_vertices
        return 1 - min(self.aogm_detection, empty) / empty

    def tra(self) -> float:
        return 1 - min(self.aogm, self.aogm_empty) / self.aogm_empty

    def lnk(self) -> float:
        empty = EDGE_WEIGHTS["EA"] * self.num_edges
        return 1 - min(self.aogm_links, empty) / empty


def lineage_edges(
    frames, labels, tracks, *, what: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The edges of one lineage graph over its vertices (sorted by frame, then label).

    Returns
    -------
    source, target : ndarray of intp
        Vertex positions of each edge's ends.
    semantic : ndarray of int8
        0 for a link within a track (same label, next frame), 1 for a parent link.

    Raises
    ------
    ValueError
        If a parent link's end is not in the masks (names the track and frame).
    """
    by_label = np.lexsort((frames, labels))
    same = (labels[by_label][1:] == labels[by_label][:-1]) & (
        frames[by_label][1:] == frames[by_label][:-1] + 1
    )
    source = [by_label[:-1][same]]
    target = [by_label[1:][same]]
    if tracks is not None and len(tracks):
        children = tracks[tracks[:, 3] != 0]
        order = np.argsort(tracks[:, 0], kind="stable")
        at = np.searchsorted(tracks[order, 0], children[:, 3]).clip(max=len(tracks) - 1)
        parent_rows = order[at]
        missing = tracks[parent_rows, 0] != children[:, 3]
        if missing.any():
            raise ValueError(
                f"{what}: parent {children[missing][0, 3]} of track "
                f"{children[missing][0, 0]} is not a track"
            )
        parent_end = tracks[parent_rows, 2]
        try:
            source.append(_vertex(frames, labels, parent_end, children[:, 3]))
            target.append(_vertex(frames, labels, children[:, 1], children[:, 0]))
        except KeyError as error:
            raise ValueError(f"{what}: a parent link's end is not in the masks ({error})") from None
    semantic = np.concatenate(
        [np.zeros(len(source[0]), np.int8), np.ones(sum(len(s) for s in source[1:]), np.int8)]
    )
    return np.concatenate(source), np.concatenate(target), semantic


def graph_edits(found: Detections, ref_tracks, comp_tracks) -> GraphEdits:
    """Count the AOGM graph edits of a matched result (see the module docstring)."""
    n_ref = len(found.ref_label)
    ref_vertex = found.ref_vertex()
    comp_counts = found.comp_match_counts()
    true_ref = len(ref_vertex)
    ns = true_ref - int(np.sum(comp_counts == 1)) - int(np.sum(comp_counts > 1))
    # Result vertices matched exactly once stand for their reference vertex.
    comp_to_ref = np.full(len(found.comp_label), -1, np.int64)
    unique = comp_counts[found.comp_vertex()] == 1
    comp_to_ref[found.comp_vertex()[unique]] = ref_vertex[unique]

    r_src, r_dst, r_sem = lineage_edges(
        found.ref_frame, found.ref_label, ref_tracks, what="the reference lineage"
    )
    c_src, c_dst, c_sem = lineage_edges(
        found.comp_frame, found.comp_label, comp_tracks, what="the result lineage"
    )
    kept = (comp_to_ref[c_src] >= 0) & (comp_to_ref[c_dst] >= 0)
    c_keys = comp_to_ref[c_src[kept]] * n_ref + comp_to_ref[c_dst[kept]]
    c_sem = c_sem[kept]
    r_keys = r_src.astype(np.int64) * n_ref + r_dst
    in_ref = np.isin(c_keys, r_keys)
    in_comp = np.isin(r_keys, c_keys)
    # Edges both graphs have, matched up by their key, compared by semantics.
    r_order = np.argsort(r_keys[in_comp])
    c_order = np.argsort(c_keys[in_ref])
    changed = r_sem[in_comp][r_order] != c_sem[in_ref][c_order]
    return GraphEdits(
        NS=ns,
        FN=n_ref - true_ref,
        FP=int(np.sum(comp_counts == 0)),
        ED=int(np.sum(~in_ref)),
        EA=int(np.sum(~in_comp)),
        EC=int(np.sum(changed)),
        num_vertices=n_ref,
        num_edges=len(r_keys),
    )
