"""The CTC pieces of the tracking room on hand-made cases whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from segconsist._tracking import ctc_biology, ctc_identity
from segconsist._tracking.aogm import graph_edits
from segconsist._tracking.ctc_matching import detections, merge_gap_links


def frames(*images):
    return [np.asarray(image, np.uint16) for image in images]


def found_of(result, reference):
    return detections(frames(*result), frames(*reference), volumes=False, threads=1)


def test_majority_rule_is_strict_and_one_per_reference():
    reference = [[[1, 1, 2, 2]]]
    result = [[[5, 6, 7, 7]]]  # 5 covers half of 1 (not more), 7 covers all of 2
    found = found_of(result, reference)
    assert found.match_ref.tolist() == [2]
    assert found.match_comp.tolist() == [7]
    assert found.match_iou.tolist() == [1.0]
    assert found.ref_label.tolist() == [1, 2]
    assert found.comp_label.tolist() == [5, 6, 7]


def test_a_merge_is_one_split_and_unmatched_objects_are_fn_and_fp():
    reference = [[[1, 1, 2, 2, 0, 3]]]
    result = [[[9, 9, 9, 9, 4, 0]]]
    found = found_of(result, reference)
    tracks_ref = np.array([[1, 0, 0, 0], [2, 0, 0, 0], [3, 0, 0, 0]])
    tracks_comp = np.array([[9, 0, 0, 0], [4, 0, 0, 0]])
    edits = graph_edits(found, tracks_ref, tracks_comp)
    assert (edits.NS, edits.FN, edits.FP) == (1, 1, 1)
    assert edits.num_vertices == 3 and edits.num_edges == 0
    assert edits.aogm == 5 + 10 + 1


def test_a_division_read_as_a_track_link_is_a_semantic_change():
    # Reference: cell 1 in frame 0 divides into 2 (and 3) in frame 1. The result keeps label
    # 5 across the frames (a track link) where the reference has a parent link.
    reference = [[[1, 1, 0, 0]], [[2, 2, 3, 3]]]
    result = [[[5, 5, 0, 0]], [[5, 5, 6, 6]]]
    found = found_of(result, reference)
    ref_tracks = np.array([[1, 0, 0, 0], [2, 1, 1, 1], [3, 1, 1, 1]])
    comp_tracks = np.array([[5, 0, 1, 0], [6, 1, 1, 0]])
    edits = graph_edits(found, ref_tracks, comp_tracks)
    assert (edits.NS, edits.FN, edits.FP) == (0, 0, 0)
    assert (edits.ED, edits.EA, edits.EC) == (0, 1, 1)  # 1 -> 3 missing; 1 -> 2 wrong kind
    assert edits.num_edges == 2
    assert edits.aogm == pytest.approx(1.5 + 1)
    assert ctc_biology.division_counts(found, ref_tracks, comp_tracks, 1) == (0, 0, 1)


def test_gap_links_join_into_the_chain_top_and_renumber_in_order():
    tracks = np.array(
        [[4, 4, 6, 3], [1, 0, 2, 0], [2, 4, 6, 1], [3, 0, 3, 0], [5, 4, 6, 3]], np.int64
    )
    labels, new, merged = merge_gap_links(tracks)
    assert dict(zip(labels.tolist(), new.tolist())) == {1: 1, 2: 1, 3: 2, 4: 3, 5: 4}
    # One row per joined track, in file order of first rows, with the chain's span.
    assert merged.tolist() == [[3, 4, 6, 2], [1, 0, 6, 0], [2, 0, 3, 0], [4, 4, 6, 2]]
    # A chain whose first row in the file is a child keeps that row's parent: itself (as
    # py-ctcmetrics builds it; CHOTA's cliques ignore a track naming itself).
    _, _, merged = merge_gap_links(np.array([[2, 4, 6, 1], [1, 0, 2, 0], [3, 7, 8, 2]]))
    assert merged.tolist() == [[1, 0, 8, 1]]


def test_a_perfect_result_scores_one_everywhere():
    reference = [[[1, 1, 0, 2]], [[1, 1, 0, 2]], [[0, 1, 1, 2]]]
    result = [[[3, 3, 0, 8]], [[3, 3, 0, 8]], [[0, 3, 3, 8]]]
    found = found_of(result, reference)
    tracks_ref = np.array([[1, 0, 2, 0], [2, 0, 2, 0]])
    tracks_comp = np.array([[3, 0, 2, 0], [8, 0, 2, 0]])
    edits = graph_edits(found, tracks_ref, tracks_comp)
    assert edits.tra() == edits.det() == edits.lnk() == 1.0
    matrix = ctc_identity.track_matrix(found)
    assert ctc_identity.hota(matrix)["HOTA"] == pytest.approx(1.0)
    assert ctc_identity.idf1(matrix)["IDF1"] == 1.0
    assert ctc_identity.mota(found)["MOTA"] == 1.0
    assert ctc_identity.chota(matrix, tracks_ref, tracks_comp)["CHOTA"] == pytest.approx(1.0)
    assert ctc_biology.ct(found, tracks_ref, tracks_comp) == 1.0
    assert ctc_biology.tf(found, tracks_ref) == 1.0


def test_an_identity_switch_halves_the_track_fractions():
    reference = [[[1, 0, 2]], [[1, 0, 2]], [[1, 0, 2]], [[1, 0, 2]]]
    result = [[[3, 0, 4]], [[3, 0, 4]], [[4, 0, 3]], [[4, 0, 3]]]
    found = found_of(result, reference)
    tracks_ref = np.array([[1, 0, 3, 0], [2, 0, 3, 0]])
    assert ctc_biology.tf(found, tracks_ref) == 0.5
    assert ctc_identity.mota(found)["IDSW"] == 2
    assert ctc_identity.idf1(ctc_identity.track_matrix(found))["IDTP"] == 4.0


def test_validity_names_the_problem():
    found = found_of([[[3, 3]], [[3, 3]]], [[[1, 1]], [[1, 1]]])
    assert ctc_biology.validity_problems(np.array([[3, 0, 1, 0]]), found, 2) == []
    problems = ctc_biology.validity_problems(np.array([[3, 0, 0, 0]]), found, 2)
    assert problems == ["label 3 in mask 1 but not in res_track.txt"]
    problems = ctc_biology.validity_problems(np.array([[3, 0, 1, 7]]), found, 2)
    assert problems == ["parent 7 of track 3 is not one track"]
    assert ctc_biology.validity_problems(None, found, 2) == ["no res_track.txt"]
