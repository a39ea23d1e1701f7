"""The shared per-frame room of the tracking measures: tables, object pairs, majority, matrices."""

import numpy as np
import pytest
from PIL import Image

from segconsist._tracking import frames as tf


def _random_frames(rng, t, shape, labels, dtype=np.uint16):
    return rng.integers(0, labels, size=(t, *shape)).astype(dtype)


def _pairs_by_numpy(result, reference):
    """Every (frame, r, g) -> (intersection, area_r, area_g) with r, g != 0, by counting."""
    out = {}
    for t, (r, g) in enumerate(zip(result, reference)):
        for rl in np.unique(r):
            for gl in np.unique(g):
                if rl == 0 or gl == 0:
                    continue
                inter = int(np.sum((r == rl) & (g == gl)))
                if inter:
                    out[t, int(rl), int(gl)] = (inter, int(np.sum(r == rl)), int(np.sum(g == gl)))
    return out


def _as_dict(pairs):
    return {
        (int(f), int(r), int(g)): (int(i), int(ar), int(ag))
        for f, r, g, i, ar, ag in zip(
            pairs.frame,
            pairs.result,
            pairs.reference,
            pairs.intersection,
            pairs.result_area,
            pairs.reference_area,
        )
    }


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32, np.uint64])
def test_object_pairs_equal_a_count_by_numpy(dtype):
    rng = np.random.default_rng(5)
    result = _random_frames(rng, 4, (9, 11), 5, dtype)
    reference = _random_frames(rng, 4, (9, 11), 4, dtype)
    pairs = tf.object_pairs(tf.frame_tables(result, reference, threads=2))
    assert _as_dict(pairs) == _pairs_by_numpy(result, reference)
    assert np.all(np.diff(pairs.offsets) >= 0) and pairs.offsets[-1] == len(pairs)
    for t in range(4):
        assert np.all(pairs.frame[pairs.of_frame(t)] == t)


def test_files_volumes_and_arrays_give_the_same_pairs(tmp_path):
    rng = np.random.default_rng(7)
    result = _random_frames(rng, 3, (6, 8), 6)
    reference = _random_frames(rng, 3, (6, 8), 6)
    paths = {"r": [], "g": []}
    for side, stack in (("r", result), ("g", reference)):
        for t, frame in enumerate(stack):
            path = tmp_path / f"{side}{t:03d}.png"
            Image.fromarray(frame).save(path)
            paths[side].append(path)
    from_arrays = _as_dict(tf.object_pairs(tf.frame_tables(result, reference)))
    from_files = _as_dict(tf.object_pairs(tf.frame_tables(paths["r"], paths["g"], threads=2)))
    from_lists = _as_dict(tf.object_pairs(tf.frame_tables(list(result), list(reference))))
    assert from_files == from_arrays == from_lists


def test_tiff_volumes_are_counted_whole(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    rng = np.random.default_rng(11)
    result = _random_frames(rng, 2, (3, 5, 6), 4)
    reference = _random_frames(rng, 2, (3, 5, 6), 4)
    paths = {"r": [], "g": []}
    for side, stack in (("r", result), ("g", reference)):
        for t, volume in enumerate(stack):
            path = tmp_path / f"{side}{t}.tif"
            tifffile.imwrite(path, volume, photometric="minisblack")
            paths[side].append(path)
    tables = tf.frame_tables(paths["r"], paths["g"], volumes=True)
    assert _as_dict(tf.object_pairs(tables)) == _pairs_by_numpy(result, reference)


def test_objects_of_each_side_leave_out_the_background():
    result = np.array([[[0, 1, 1], [2, 2, 0]], [[0, 0, 0], [0, 0, 0]]], np.uint16)
    reference = np.array([[[5, 5, 0], [0, 5, 0]], [[0, 7, 7], [0, 0, 0]]], np.uint16)
    tables = tf.frame_tables(result, reference)
    res = tf.objects_of(tables, "result")
    ref = tf.objects_of(tables, "reference")
    assert res.label.tolist() == [1, 2] and res.area.tolist() == [2, 2]
    assert res.offsets.tolist() == [0, 2, 2]
    assert ref.label.tolist() == [5, 7] and ref.frame.tolist() == [0, 1]
    with pytest.raises(ValueError, match="side"):
        tf.objects_of(tables, "b")


def test_majority_is_strictly_more_than_half_of_the_reference():
    # Reference 1 has 4 pixels: result 1 covers exactly 2 (not a match), result 2 covers 3.
    result = np.array([[[1, 1, 0, 0]], [[2, 2, 2, 0]]], np.uint8)
    reference = np.array([[[1, 1, 1, 1]], [[1, 1, 1, 1]]], np.uint8)
    pairs = tf.object_pairs(tf.frame_tables(result, reference))
    assert tf.majority(pairs).tolist() == [False, True]


def test_dense_matrix_follows_the_order_asked_for():
    result = np.array([[[1, 1, 2, 2]]], np.uint16)
    reference = np.array([[[9, 9, 9, 4]]], np.uint16)
    pairs = tf.object_pairs(tf.frame_tables(result, reference))
    matrix = tf.dense_matrix(pairs, 0, np.array([4, 9, 8]), np.array([2, 1]), pairs.intersection)
    assert matrix.tolist() == [[1, 0], [1, 2], [0, 0]]
    with pytest.raises(KeyError, match="result label 1"):
        tf.dense_matrix(pairs, 0, np.array([4, 9]), np.array([2]), pairs.intersection)


def test_unequal_lengths_are_refused():
    with pytest.raises(ValueError, match="2 result frames but 1 reference"):
        tf.frame_tables([np.zeros((2, 2), np.uint8)] * 2, [np.zeros((2, 2), np.uint8)])
