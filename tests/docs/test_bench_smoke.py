"""The core benchmark's inputs are what it says they are (no timings here, ever).

benches/bench_core.py generates its inputs itself; these tests check, on scaled-down variants of
the same density, that they have the promised shapes, dtypes, label counts and id ranges, and that
segconsist's table of such inputs equals a plain np.unique over the stacked pairs.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

BENCHES = Path(__file__).resolve().parents[2] / "benches"
sys.path.insert(0, str(BENCHES))

import bench_core
import segconsist
from synthetic import traffic_frames


def n_instances(image):
    labels = np.unique(image)
    return len(labels) - int(labels[0] == 0)


def reference_table(a, b):
    pairs, counts = np.unique(np.stack([a.ravel(), b.ravel()]), axis=1, return_counts=True)
    return pairs[0], pairs[1], counts


def assert_same_table(result, a, b):
    pairs_a, pairs_b, counts = reference_table(a, b)
    np.testing.assert_array_equal(result.pairs_a, pairs_a)
    np.testing.assert_array_equal(result.pairs_b, pairs_b)
    np.testing.assert_array_equal(result.intersections, counts)


@pytest.fixture(scope="module")
def many():
    # one full-size frame: the ~3,000 instances of the benchmark itself, in a fraction of a second
    return bench_core.many_labels_frames(n_frames=2, size=1024, n_instances=3000)


@pytest.fixture(scope="module")
def huge():
    # 1/32 of the volume at the benchmark's density: 50,000 / 32 = 1,562 supervoxels
    return bench_core.huge_ids_volume(shape=(32, 128, 256), n_supervoxels=1562)


def test_many_labels_shape_dtype_and_counts(many):
    a, b = many
    assert a.shape == b.shape == (2, 1024, 1024)
    assert a.dtype == b.dtype == np.uint32
    for image in (*a, *b):
        assert 2_500 <= n_instances(image) <= 3_500
        assert 0.02 < np.mean(image == 0) < 0.4  # cells on some background
    # A and B differ, in ids and in outlines, and ids are spread over the whole uint32 range
    assert len(np.intersect1d(a[0], b[0])) <= 2
    assert a.max() > 2**31
    # cells are blobs, not salt: far fewer label changes along rows than pixels
    changes = np.count_nonzero(np.diff(a[0].astype(np.int64), axis=1))
    assert changes < a[0].size / 5


def test_many_labels_is_deterministic():
    first = bench_core.many_labels_frames(n_frames=1, size=128, n_instances=50, seed=3)
    again = bench_core.many_labels_frames(n_frames=1, size=128, n_instances=50, seed=3)
    other = bench_core.many_labels_frames(n_frames=1, size=128, n_instances=50, seed=4)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    assert not np.array_equal(first[0], other[0])


def test_huge_ids_shape_dtype_and_counts(huge):
    a, b = huge
    assert a.shape == b.shape == (32, 128, 256)
    assert a.dtype == b.dtype == np.uint64
    for image in (a, b):
        assert 1_250 <= n_instances(image) <= 1_900
        assert int(image.max()) < 2**40
        assert int(image.max()) > 2**38  # really 40-bit ids, not small ones
        assert image.min() > 0  # supervoxels fill the volume
    assert len(np.intersect1d(a, b)) == 0


def test_default_huge_grid_gives_about_50000_supervoxels():
    spacing, grid = bench_core._grid((128, 512, 512), 50_000)
    assert 45_000 <= np.prod(grid) <= 55_000
    assert all(g * spacing >= s for g, s in zip(grid, (128, 512, 512)))


def test_nearest_seed_labels_is_voronoi():
    rng = np.random.default_rng(0)
    for shape in [(40, 57), (12, 21, 17)]:
        spacing, grid = bench_core._grid(shape, 25)
        seeds = bench_core._jittered_seeds(rng, grid, spacing, jitter=0.6)
        ids = np.arange(1, int(np.prod(grid)) + 1, dtype=np.uint32)
        labels = bench_core.nearest_seed_labels(shape, spacing, seeds, ids, block_pixels=300)
        centres = np.stack(np.meshgrid(*[np.arange(s) + 0.5 for s in shape], indexing="ij"), -1)
        distance = (
            (centres.reshape(-1, 1, len(shape)) - seeds.reshape(1, -1, len(shape))) ** 2
        ).sum(-1)
        brute = ids[distance.argmin(axis=1)].reshape(shape)
        # near-ties may go either way (the search keeps a few low bits for the candidate's number)
        assert np.mean(labels == brute) > 0.999


def test_segconsist_equals_numpy_on_generated_inputs(many, huge):
    a, b = many
    small_a, small_b = (
        np.ascontiguousarray(a[0, :256, :256]),
        np.ascontiguousarray(b[0, :256, :256]),
    )
    assert_same_table(segconsist.overlap(small_a, small_b), small_a, small_b)
    a, b = huge
    assert_same_table(segconsist.overlap(a[:4], b[:4]), a[:4], b[:4])
    a, b = traffic_frames(n_frames=3, height=96, width=128)
    frames = segconsist.overlap_frames(a, b, threads=2)
    for t in range(len(a)):
        assert_same_table(frames[t], a[t], b[t])


def test_peers_agree_with_segconsist_on_a_small_input():
    a, b = traffic_frames(n_frames=1, height=64, width=96)
    expected = bench_core.canonical("segconsist", segconsist.overlap(a[0], b[0]), a.dtype, b.dtype)
    for label in (
        "np.bincount(a*nb+b)",
        "np.unique packed 64-bit key",
        "np.unique packed key, ids relabelled first",
    ):
        table = bench_core.PER_IMAGE[label](a[0], b[0])
        got = bench_core.canonical(label, table, a.dtype, b.dtype)
        for x, y in zip(got, expected):
            np.testing.assert_array_equal(x, y)


def test_peer_skips_are_decided_from_the_id_range(huge):
    a, b = huge
    assert bench_core.dense_skip(a, b) is not None
    assert "GiB" in bench_core.skimage_skip(a, b)
    small = np.zeros((4, 4), np.uint16)
    assert bench_core.dense_skip(small, small) is None
    assert bench_core.skimage_skip(small, small) is None


def test_result_alone_writes_arrays_of_the_result_and_nothing_else():
    rng = np.random.default_rng(4)
    a, b = (rng.integers(0, 300, (1, 64, 64), dtype=np.uint32) for _ in range(2))
    result = segconsist.overlap(a[0], b[0])
    written = bench_core.result_alone(result)(a, b, True)
    arrays = [getattr(result, name) for name in type(result).__slots__]
    arrays = [x for x in arrays if isinstance(x, np.ndarray)]
    assert [(x.shape, x.dtype) for x in written] == [(x.shape, x.dtype) for x in arrays]
    assert all((x == 1).all() for x in written)
    assert sum(x.nbytes for x in written) == bench_core.result_bytes(result) > 0


def test_sort_alone_sorts_keys_that_order_pixels_as_their_pairs():
    rng = np.random.default_rng(5)
    for high, dtype in ((300, np.uint32), (2**32 - 1, np.uint64)):
        a, b = (rng.integers(5, high, (1, 64, 64), dtype=np.uint32) for _ in range(2))
        key = bench_core.packed_key(a, b)
        assert key.dtype == dtype
        # the keys order the pixels as (a, b) does, and equal keys are equal pairs
        order = np.lexsort((b.reshape(-1), a.reshape(-1)))
        assert (np.diff(key[order].astype(np.int64)) >= 0).all()
        pairs = np.unique(np.stack([a.ravel(), b.ravel()]), axis=1).shape[1]
        assert len(np.unique(key)) == pairs
        assert np.array_equal(bench_core.sort_alone(a, b)(a, b, True), np.sort(key))
    wide = np.array([[[0, 2**40]]], np.uint64)
    with pytest.raises(ValueError, match="82 bits"):
        bench_core.packed_key(wide, wide)
