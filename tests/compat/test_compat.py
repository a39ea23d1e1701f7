"""segconsist.compat against the originals: same numbers, same edge cases, fewer failures.

Each original is imported with ``pytest.importorskip`` so the suite runs where one is
missing. cellpose (which pulls PyTorch) is not imported: its conventions are checked on
hand-worked cases and against a small dense reference written here from its documented
algorithm; ``benches/parity_cellpose.py`` compares with the real package on demand.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from segconsist.compat import cellpose as cp
from segconsist.compat import coco, davis
from segconsist.compat import skimage as sk
from segconsist.compat import sklearn as skl
from segconsist.compat import stardist as sd

# the CDnet highway ground truth of frames 470-1700, bundled with the demo
GROUNDTRUTH = Path(__file__).resolve().parents[2] / "data" / "highway" / "groundtruth"

LABEL_DTYPES = [np.uint8, np.int16, np.uint16, np.int32, np.uint32, np.int64, np.uint64]


# ----------------------------------------------------------------------------- inputs


def blobs(rng, shape, n, rmax=7, dtype=np.int32, first=1, step=1):
    """A label image of up to n discs (later discs paint over earlier ones)."""
    img = np.zeros(shape, dtype)
    if n == 0:
        return img
    yy, xx = np.ogrid[: shape[0], : shape[1]]
    for k in range(n):
        y, x = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        r = rng.integers(1, rmax)
        img[(yy - y) ** 2 + (xx - x) ** 2 <= r * r] = first + k * step
    return img


def perturbed(rng, labels, p_drop=0.1, p_noise=0.03, shift=2):
    """A second segmentation of the same objects: shifted, some dropped, some noise."""
    out = np.roll(labels, int(rng.integers(-shift, shift + 1)), axis=int(rng.integers(0, 2)))
    ids = np.unique(out[out != 0])
    dropped = ids[rng.random(len(ids)) < p_drop]
    out = np.where(np.isin(out, dropped), 0, out)
    noise = rng.random(labels.shape) < p_noise
    out[noise] = 0
    return out.astype(labels.dtype)


def image_pairs(seed, count, shapes=((17, 23), (40, 40), (64, 31))):
    rng = np.random.default_rng(seed)
    for i in range(count):
        shape = shapes[i % len(shapes)]
        dtype = LABEL_DTYPES[i % len(LABEL_DTYPES)]
        true = blobs(rng, shape, int(rng.integers(0, 25)), dtype=dtype)
        if i % 3 == 0:
            pred = blobs(
                rng, shape, int(rng.integers(0, 25)), dtype=dtype, first=int(rng.integers(1, 50))
            )
        else:
            pred = perturbed(rng, true)
        yield true, pred


def has_score_ties(true, pred):
    """Whether two overlapping pairs sharing an object have exactly equal IoU/IoT/IoP.

    An assignment with such a tie has several optima; which one a solver returns is its
    own affair, so pairs are only compared where there is none.
    """
    from segconsist import overlap

    t = overlap(true, pred)
    keep = (t.pairs_a != 0) & (t.pairs_b != 0)
    if not keep.any():
        return False
    inter = t.intersections[keep]
    at, ap = t.areas_a[t.index_a[keep]], t.areas_b[t.index_b[keep]]
    for ids in (t.pairs_a[keep], t.pairs_b[keep]):
        for score in (inter / (at + ap - inter), inter / at, inter / ap):
            key = np.stack([ids.astype(np.float64), score.astype(np.float32).astype(np.float64)], 1)
            if len(np.unique(key, axis=0)) != len(key):
                return True
    return False


def cdnet_frames(count=12, start=901, stride=7):
    """Vehicle instance labels (connected components of 255) of CDnet highway frames."""
    from PIL import Image
    from scipy import ndimage

    files = [
        GROUNDTRUTH / f"gt{number:06d}.png"
        for number in range(start, start + count * stride, stride)
    ]
    out = []
    for f in files:
        with Image.open(f) as im:
            values = np.array(im)
        labels, _ = ndimage.label(values == 255)
        out.append(labels.astype(np.uint16))
    return out


def cdnet_pairs(count=12):
    frames = cdnet_frames(count + 1)
    return list(zip(frames[:-1], frames[1:]))


# ---------------------------------------------------------------------------- skimage


def assert_same_sparse(x, y):
    assert type(x) is type(y)
    assert x.shape == y.shape and x.nnz == y.nnz
    assert x.indices.dtype == y.indices.dtype and x.indptr.dtype == y.indptr.dtype
    assert np.array_equal(x.indptr, y.indptr) and np.array_equal(x.indices, y.indices)
    assert x.data.dtype == y.data.dtype
    assert np.array_equal(x.data, y.data, equal_nan=True)  # bit for bit, nan where nan


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.slow
def test_skimage_contingency_table_bit_for_bit(seed):
    metrics = pytest.importorskip("skimage.metrics")
    for true, pred in image_pairs(seed, 12):
        present = np.unique(true)
        for ignore in (None, [0], list(present[:2]), list(present), [999]):
            for normalize in (False, True):
                for sparse_type in ("matrix", "array"):
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", RuntimeWarning)
                        want = metrics.contingency_table(
                            true,
                            pred,
                            ignore_labels=ignore,
                            normalize=normalize,
                            sparse_type=sparse_type,
                        )
                        got = sk.contingency_table(
                            true,
                            pred,
                            ignore_labels=ignore,
                            normalize=normalize,
                            sparse_type=sparse_type,
                        )
                    assert_same_sparse(want, got)


def test_skimage_normalized_cells_are_the_float_running_sum():
    """A cell of k pixels holds 1/n added k times, which is not k/n: match the bits."""
    metrics = pytest.importorskip("skimage.metrics")
    rng = np.random.default_rng(7)
    true = np.zeros((700, 900), np.uint16)
    true[:, 450:] = 1  # two cells of 315,000 pixels
    true[rng.random(true.shape) < 0.01] = 2
    pred = (rng.random(true.shape) < 0.5).astype(np.uint8)
    want = metrics.contingency_table(true, pred, normalize=True, ignore_labels=[2])
    got = sk.contingency_table(true, pred, normalize=True, ignore_labels=[2])
    assert_same_sparse(want, got)
    counts = sk.contingency_table(true, pred).data
    assert not np.array_equal(got.data[counts > 0], (counts / counts[:4].sum())[counts > 0])


def test_repeated_sums_are_the_running_sum_binade_by_binade():
    """The closed form per binade gives the bits of adding step one at a time."""
    rng = np.random.default_rng(8)
    steps = [1 / n for n in (1, 2, 3, 7, 10, 1000, 2**20, 2**20 + 1, 409_920, 1_234_567)]
    steps += [0.1, 0.3, 2.0**-30 + 2.0**-60] + rng.random(6).tolist()
    for step in map(np.float64, steps):
        top = 300_000
        running = np.cumsum(np.full(top, step))  # numpy accumulates left to right
        counts = np.unique(np.r_[1, 2, 3, top, rng.integers(1, top + 1, 200)])
        np.testing.assert_array_equal(sk._repeated_sums(step, counts), running[counts - 1])
    # all zero, nan: as the running sum
    assert sk._repeated_sums(np.float64(0.0), np.array([3])).tolist() == [0.0]
    assert np.isnan(sk._repeated_sums(np.float64("nan"), np.array([3]))).all()


def test_skimage_contingency_coo_for_huge_ids():
    true = np.array([[0, 2**40, 2**40], [5, 5, 0]], np.uint64)
    pred = np.array([[3, 3, 2**45], [3, 0, 0]], np.uint64)
    table = sk.contingency_table(true, pred, sparse_type="coo")
    assert table.shape == (2**40 + 1, 2**45 + 1)
    got = {(int(r), int(c)): v for r, c, v in zip(table.row, table.col, table.data)}
    assert got == {
        (0, 0): 1.0,
        (0, 3): 1.0,
        (5, 3): 1.0,
        (2**40, 3): 1.0,
        (2**40, 2**45): 1.0,
        (5, 0): 1.0,
    }


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.slow
def test_skimage_vi_and_are(seed):
    metrics = pytest.importorskip("skimage.metrics")
    for true, pred in image_pairs(100 + seed, 15):
        for ignore in ((), (0,), tuple(np.unique(true)[:3])):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                want = metrics.variation_of_information(true, pred, ignore_labels=ignore)
                got = sk.variation_of_information(true, pred, ignore_labels=ignore)
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
                for alpha in (0.0, 0.3, 0.5, 1.0):
                    want = metrics.adapted_rand_error(true, pred, ignore_labels=ignore, alpha=alpha)
                    got = sk.adapted_rand_error(true, pred, ignore_labels=ignore, alpha=alpha)
                    # integer pair counts below 2**53: exact in both, so equal to the bit
                    assert [np.float64(x).tobytes() for x in got] == [
                        np.float64(x).tobytes() for x in want
                    ]
                    assert all(type(g) is type(w) for g, w in zip(got, want))


def test_skimage_tables_as_input():
    metrics = pytest.importorskip("skimage.metrics")
    for true, pred in image_pairs(5, 6):
        if not true.any() or not pred.any():
            continue
        table = metrics.contingency_table(true, pred, normalize=True, sparse_type="array")
        want = metrics.variation_of_information(true, pred, table=table)
        np.testing.assert_allclose(
            sk.variation_of_information(true, pred, table=table), want, rtol=1e-12, atol=1e-12
        )
        # scikit-image 0.26 cannot do this without the images; we can
        with pytest.raises(AttributeError):
            metrics.variation_of_information(table=table)
        np.testing.assert_allclose(
            sk.variation_of_information(table=table), want, rtol=1e-12, atol=1e-12
        )

        counts = metrics.contingency_table(true, pred, sparse_type="array")
        want = metrics.adapted_rand_error(true, pred, table=counts)
        assert sk.adapted_rand_error(true, pred, table=counts) == want
        # a csr_matrix table (the default type) makes scikit-image 0.26 fail, not us
        matrix = metrics.contingency_table(true, pred)
        with pytest.raises(ValueError):
            metrics.adapted_rand_error(true, pred, table=matrix)
        assert sk.adapted_rand_error(table=matrix) == want


def test_skimage_edge_cases():
    metrics = pytest.importorskip("skimage.metrics")
    a = np.array([[1, 1, 2], [0, 3, 3]])
    b = np.array([[5, 5, 5], [0, 0, 7]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # every pixel ignored: nan, as in the original
        assert np.isnan(sk.variation_of_information(a, b, ignore_labels=[0, 1, 2, 3])).all()
        assert np.isnan(metrics.variation_of_information(a, b, ignore_labels=[0, 1, 2, 3])).all()
        assert all(np.isnan(x) for x in sk.adapted_rand_error(a, b, ignore_labels=[0, 1, 2, 3]))
        # a single pixel: no pixel pairs, 0 / 0
        assert all(np.isnan(x) for x in sk.adapted_rand_error(np.array([1]), np.array([1])))
    for f in (sk.contingency_table, sk.variation_of_information, sk.adapted_rand_error):
        with pytest.raises(ValueError):
            f(np.zeros(0, int), np.zeros(0, int))
    with pytest.raises(ValueError):
        sk.contingency_table(np.array([-1, 2]), np.array([1, 2]))
    with pytest.raises(ValueError):
        sk.contingency_table(a, b, sparse_type="dense")
    # bool images make scikit-image 0.26 raise TypeError; here they are 0/1 labels
    mask = a > 1
    with pytest.raises(TypeError):
        metrics.contingency_table(mask, b)
    assert_same_sparse(
        metrics.contingency_table(mask.astype(np.uint8), b), sk.contingency_table(mask, b)
    )
    with pytest.raises(ValueError):
        sk.adapted_rand_error(a, b, alpha=1.5)
    with pytest.raises(ValueError):
        sk.variation_of_information(a, b[:, :2])


def test_skimage_are_precision_recall_swap():
    metrics = pytest.importorskip("skimage.metrics")
    # scikit-image issue #6485: one test segment holding three true segments
    true = np.array([[1, 2], [3, 2]])
    test = np.array([[1, 1], [1, 1]])
    are, prec, rec = metrics.adapted_rand_error(true, test, ignore_labels=())
    assert sk.adapted_rand_error(true, test, ignore_labels=()) == (are, prec, rec)
    are2, prec2, rec2 = sk.adapted_rand_error(
        true, test, ignore_labels=(), swap_precision_recall=True
    )
    assert (prec2, rec2) == (rec, prec) and are2 == are
    assert rec2 == 1.0  # all true pairs are kept together: full recall, as documented


def test_skimage_huge_sparse_ids():
    true, pred = next(image_pairs(11, 1, shapes=((50, 60),)))
    true, pred = true.astype(np.uint64), pred.astype(np.uint64)
    big_true = np.where(true > 0, true * np.uint64(2**37) + np.uint64(2**60), 0).astype(np.uint64)
    big_pred = np.where(pred > 0, pred * np.uint64(2**35) + np.uint64(7), 0).astype(np.uint64)
    np.testing.assert_array_equal(
        sk.variation_of_information(big_true, big_pred), sk.variation_of_information(true, pred)
    )
    assert sk.adapted_rand_error(big_true, big_pred) == sk.adapted_rand_error(true, pred)


# ---------------------------------------------------------------------------- sklearn


@pytest.mark.parametrize(
    "dtype", [np.int64, np.int32, np.int8, np.uint8, np.float32, np.float64, bool]
)
def test_sklearn_contingency_matrix(dtype):
    cluster = pytest.importorskip("sklearn.metrics.cluster")
    rng = np.random.default_rng(2)
    for size in (1, 10, 1000):
        true = rng.integers(-3, 6, size)
        pred = rng.integers(0, 300, size) * 7
        for sparse in (False, True):
            want = cluster.contingency_matrix(true, pred, sparse=sparse, dtype=dtype)
            got = skl.contingency_matrix(true, pred, sparse=sparse, dtype=dtype)
            if sparse:
                assert_same_sparse(want, got)
                assert want.has_canonical_format and got.has_canonical_format
            else:
                assert want.dtype == got.dtype and np.array_equal(want, got)
        for eps in (0.0, 1e-10, 0.5):
            want = cluster.contingency_matrix(true, pred, eps=eps, dtype=dtype)
            got = skl.contingency_matrix(true, pred, eps=eps, dtype=dtype)
            assert want.dtype == got.dtype and np.array_equal(want, got)


def test_sklearn_accumulation_in_dtype():
    cluster = pytest.importorskip("sklearn.metrics.cluster")
    x = np.zeros(300, int)
    for dtype in (np.int8, np.uint8, bool):  # 300 wraps to 44 in 8 bits
        assert np.array_equal(
            cluster.contingency_matrix(x, x, dtype=dtype), skl.contingency_matrix(x, x, dtype=dtype)
        )
    # float32 stops at 2**24, float64 at 2**53 (checked on the counts, not 2**24 samples)
    counts = np.array([2**24 - 1, 2**24, 2**24 + 1, 2**24 + 5])
    assert skl._accumulate(counts, np.float32).tolist() == [2**24 - 1, 2**24, 2**24, 2**24]
    assert skl._accumulate(np.array([2**53 + 3]), np.float64).tolist() == [2.0**53]
    with pytest.raises(ValueError):
        skl.contingency_matrix(x, x, dtype=np.float16)
    with pytest.raises(ValueError):
        skl.contingency_matrix(x, x, eps=-1.0)
    with pytest.raises(ValueError):
        skl.contingency_matrix(x, x, eps=1.0, sparse=True)


def test_sklearn_non_integer_labels_and_empty():
    cluster = pytest.importorskip("sklearn.metrics.cluster")
    true = ["a", "b", "a", "c", "b"]
    pred = [0.5, 0.5, 1.5, 2.5, 0.5]
    assert np.array_equal(
        cluster.contingency_matrix(true, pred), skl.contingency_matrix(true, pred)
    )
    want = cluster.contingency_matrix([], [])
    got = skl.contingency_matrix([], [])
    assert want.shape == got.shape == (0, 0)
    assert (
        cluster.contingency_matrix([], [], sparse=True).shape
        == skl.contingency_matrix([], [], sparse=True).shape
    )


def test_sklearn_label_images_and_huge_ids():
    true = np.array([[2**62, 2**62], [3, 2**40]], np.int64)
    pred = np.array([[1, 2], [1, 1]], np.uint8)
    got = skl.contingency_matrix(true, pred)  # 2-D and ids far past 2**31
    assert got.tolist() == [[1, 0], [1, 0], [1, 1]]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.tuples(st.integers(0, 6), st.integers(0, 4)), min_size=1, max_size=60),
    st.sampled_from([np.uint8, np.int32, np.uint64]),
)
@pytest.mark.slow
def test_hypothesis_contingency_and_scores(pairs, dtype):
    cluster = pytest.importorskip("sklearn.metrics.cluster")
    metrics = pytest.importorskip("skimage.metrics")
    true = np.array([p[0] for p in pairs], dtype)
    pred = np.array([p[1] for p in pairs], dtype)
    assert np.array_equal(
        cluster.contingency_matrix(true, pred), skl.contingency_matrix(true, pred)
    )
    assert_same_sparse(metrics.contingency_table(true, pred), sk.contingency_table(true, pred))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        np.testing.assert_allclose(
            sk.variation_of_information(true, pred),
            metrics.variation_of_information(true, pred),
            rtol=1e-12,
            atol=1e-12,
        )
        want = metrics.adapted_rand_error(true, pred)
        got = sk.adapted_rand_error(true, pred)
    np.testing.assert_array_equal(np.array(got), np.array(want))


# --------------------------------------------------------------------------- stardist


def same_value(x, y):
    """Equal value and equal type (float32 vs float64 vs int matters for the bits)."""
    return type(x) is type(y) and (x == y or (x != x and y != y))


def assert_same_matching(want, got, compare_pairs=True):
    assert want._fields == got._fields
    for field in want._fields:
        w, g = getattr(want, field), getattr(got, field)
        if field in ("matched_pairs", "matched_scores", "matched_tps"):
            continue
        assert same_value(w, g), (field, w, g)
    if "matched_pairs" in want._fields:
        assert len(want.matched_pairs) == len(got.matched_pairs)
        if compare_pairs:
            positive = lambda m: {p: s for p, s in zip(m.matched_pairs, m.matched_scores) if s > 0}  # noqa: E731
            assert positive(want) == positive(got)
            tps = lambda m: {m.matched_pairs[i] for i in m.matched_tps if m.matched_scores[i] > 0}  # noqa: E731
            assert tps(want) == tps(got)


THRESHOLDS = [0.0, 0.1, 0.5, 0.7, 0.9, 1.0, (0.3, 0.5, 0.75)]


@pytest.mark.parametrize("criterion", ["iou", "iot", "iop"])
@pytest.mark.slow
def test_stardist_matching_random(criterion):
    sdm = pytest.importorskip("stardist.matching")
    compared = 0
    for true, pred in image_pairs({"iou": 1, "iot": 2, "iop": 3}[criterion], 24):
        ties = has_score_ties(true, pred)
        for thresh in THRESHOLDS:
            want = sdm.matching(true, pred, thresh=thresh, criterion=criterion, report_matches=True)
            got = sd.matching(true, pred, thresh=thresh, criterion=criterion, report_matches=True)
            want = want if isinstance(thresh, tuple) else (want,)
            got = got if isinstance(thresh, tuple) else (got,)
            for w, g in zip(want, got):
                if ties:
                    # several optima: counts agree, the float32 score sums may round apart
                    for field in ("tp", "fp", "fn", "n_true", "n_pred"):
                        assert getattr(w, field) == getattr(g, field)
                    np.testing.assert_allclose(g.mean_true_score, w.mean_true_score, rtol=1e-6)
                else:
                    assert_same_matching(w, g)
                    compared += 1
    assert compared > 50


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.integers(0, 5), min_size=12, max_size=12),
    st.lists(st.integers(0, 5), min_size=12, max_size=12),
    st.sampled_from([0.0, 0.25, 0.5, 2 / 3, 1.0]),
    st.sampled_from(["iou", "iot", "iop"]),
)
@pytest.mark.slow
def test_hypothesis_stardist_and_coco(true, pred, thresh, criterion):
    sdm = pytest.importorskip("stardist.matching")
    true = np.array(true, np.int32).reshape(3, 4)
    pred = np.array(pred, np.int32).reshape(3, 4)
    want = sdm.matching(true, pred, thresh=thresh, criterion=criterion, report_matches=True)
    got = sd.matching(true, pred, thresh=thresh, criterion=criterion, report_matches=True)
    if has_score_ties(true, pred):
        assert (want.tp, want.fp, want.fn) == (got.tp, got.fp, got.fn)
    else:
        assert_same_matching(want, got)
    mask = pytest.importorskip("pycocotools.mask")
    dt_ids, gt_ids = np.unique(pred[pred != 0]), np.unique(true[true != 0])
    want = mask.iou(rle(pred, dt_ids), rle(true, gt_ids), [0] * len(gt_ids))
    got = coco.iou(pred, true)
    assert (got == want == []) if isinstance(want, list) else np.array_equal(got, want)


def test_stardist_threshold_ties_and_float32():
    sdm = pytest.importorskip("stardist.matching")
    true = np.zeros((10, 10), np.uint16)
    pred = np.zeros((10, 10), np.uint16)
    true[0, :4] = 1
    pred[0, 2:6] = 1  # IoU 2/6 = 1/3
    true[2, :7] = 2
    pred[2, :10] = 2  # IoU 7/10: float32(0.7) >= float32(0.7)
    true[4, :2] = 3
    pred[4, :1] = 3  # IoU exactly 0.5
    for thresh in (1 / 3, 0.5, 0.7, 0.70000001, np.nextafter(0.5, 1)):
        want = sdm.matching(true, pred, thresh=thresh, report_matches=True)
        got = sd.matching(true, pred, thresh=thresh, report_matches=True)
        assert_same_matching(want, got)
    # the float32 comparison counts 7/10 as reaching 0.70000001; exact=True does not
    assert sd.matching(true, pred, thresh=0.70000001).tp == 1
    assert sd.matching(true, pred, thresh=0.70000001, exact=True).tp == 0
    assert sd.matching(true, pred, thresh=0.5, exact=True).tp == 2


def test_stardist_edge_cases():
    sdm = pytest.importorskip("stardist.matching")
    empty = np.zeros((8, 8), np.int32)
    full = np.ones((8, 8), np.int32)  # no background pixel
    two = np.ones((8, 8), np.int32)
    two[:, 5:] = 2  # 40 and 24 pixels: no tied scores
    cases = [(empty, empty), (empty, two), (two, empty), (full, two), (two, full), (full, full)]
    for true, pred in cases:
        for thresh in (0.0, 0.5, None, [0.2, 0.6]):
            for criterion in ("iou", "iot", "iop"):
                want = sdm.matching(
                    true, pred, thresh=thresh, criterion=criterion, report_matches=True
                )
                got = sd.matching(
                    true, pred, thresh=thresh, criterion=criterion, report_matches=True
                )
                for w, g in zip(*(((x,) if hasattr(x, "_fields") else x) for x in (want, got))):
                    assert_same_matching(w, g)
                    assert w.matched_pairs == g.matched_pairs
    for bad in (empty.astype(float), -full, [[1, 2]]):
        with pytest.raises(ValueError):
            sd.matching(bad, bad if not isinstance(bad, list) else empty)
    with pytest.raises(ValueError):
        sd.matching(two, two[:4])
    with pytest.raises(ValueError):
        sd.matching(two, two, criterion="dice")


@pytest.mark.parametrize("by_image", [False, True])
def test_stardist_matching_dataset(by_image):
    sdm = pytest.importorskip("stardist.matching")
    synthetic = [
        (t, p) for t, p in image_pairs(77, 30, shapes=((40, 40),)) if not has_score_ties(t, p)
    ]
    real = [(t, p) for t, p in cdnet_pairs(6) if not has_score_ties(t, p)]
    for pairs in (synthetic, real):  # each set is equally shaped: one overlap_frames call
        true = [t.astype(np.int32) for t, _ in pairs]
        pred = [p.astype(np.int32) for _, p in pairs]
        for thresh in (0.5, (0.1, 0.5, 0.9)):
            want = sdm.matching_dataset(
                true, pred, thresh=thresh, by_image=by_image, show_progress=False
            )
            got = sd.matching_dataset(
                true, pred, thresh=thresh, by_image=by_image, show_progress=False
            )
            for w, g in zip(*(((x,) if hasattr(x, "_fields") else x) for x in (want, got))):
                assert w._fields == g._fields
                for field in w._fields:
                    assert same_value(getattr(w, field), getattr(g, field)), (
                        field,
                        getattr(w, field),
                        getattr(g, field),
                    )
    # images of different shapes go one by one
    mixed_t = [true[0], true[0][:20]]
    mixed_p = [pred[0], pred[0][:20]]
    want = sdm.matching_dataset(mixed_t, mixed_p, show_progress=False)
    got = sd.matching_dataset(mixed_t, mixed_p, show_progress=False, parallel=True)
    assert tuple(want) == tuple(got)
    with pytest.raises(ValueError):
        sd.matching_dataset(true, pred[:-1], show_progress=False)


def test_stardist_on_cdnet():
    sdm = pytest.importorskip("stardist.matching")
    for true, pred in cdnet_pairs(10):
        for criterion in ("iou", "iot", "iop"):
            want = sdm.matching(
                true, pred, thresh=(0.3, 0.5, 0.7), criterion=criterion, report_matches=True
            )
            got = sd.matching(
                true, pred, thresh=(0.3, 0.5, 0.7), criterion=criterion, report_matches=True
            )
            for w, g in zip(want, got):
                assert_same_matching(w, g, compare_pairs=not has_score_ties(true, pred))


def test_stardist_huge_ids_and_many_objects():
    true, pred = next(image_pairs(9, 1, shapes=((60, 60),)))
    true, pred = true.astype(np.uint64), pred.astype(np.uint64)
    # ids past 2**31 (stardist's relabelling would allocate max_label + 1 entries)
    shift_t, shift_p = np.uint64(2**40), np.uint64(2**33 + 1)
    big_t = np.where(true > 0, true * np.uint64(1000) + shift_t, 0).astype(np.uint64)
    big_p = np.where(pred > 0, pred * np.uint64(999) + shift_p, 0).astype(np.uint64)
    small, big = (
        sd.matching(true, pred, report_matches=True),
        sd.matching(big_t, big_p, report_matches=True),
    )
    for field in small._fields:
        if field != "matched_pairs":
            assert getattr(small, field) == getattr(big, field)
    remap = {(int(t) * 1000 + 2**40, int(p) * 999 + 2**33 + 1) for t, p in small.matched_pairs}
    assert set(big.matched_pairs) == remap
    # 10,000 objects a side: dense matrices would be 10,001^2; ours stays small
    side = 100
    grid = (np.arange(side * side).reshape(side, side) + 1).astype(np.uint32)
    tiles = np.kron(grid, np.ones((4, 4), np.uint32))
    shifted = np.roll(tiles, 1, axis=1)
    res = sd.matching(tiles, shifted, thresh=0.5)
    assert res.n_true == res.n_pred == side * side
    assert res.tp == side * side  # each 4x4 tile overlaps its shifted self by 12 of 20 pixels
    assert res.mean_matched_score == pytest.approx(12 / 20, rel=1e-6)


def test_assignment_large_component_goes_sparse(monkeypatch):
    """Components too big for a dense block are solved by the sparse solver, same optimum."""
    from scipy.optimize import linear_sum_assignment

    from segconsist._tracking import assignment as _matching

    rng = np.random.default_rng(0)
    n_r, n_c = 30, 25
    mask = rng.random((n_r, n_c)) < 0.3
    rows, cols = np.nonzero(mask)
    costs = -rng.random(len(rows)) - 0.01
    dense = np.zeros((n_r, n_c))
    dense[rows, cols] = costs
    r, c = linear_sum_assignment(dense)
    best = dense[r, c].sum()
    monkeypatch.setattr(_matching, "DENSE_BLOCK_CELLS", 4)
    chosen = _matching.assign_sparse(rows, cols, costs, n_r, n_c)
    assert len(set(rows[chosen])) == len(chosen) == len(set(cols[chosen]))
    assert costs[chosen].sum() == pytest.approx(best, rel=1e-12)


# --------------------------------------------------------------------------- cellpose
# cellpose pulls PyTorch, so the real package is compared in benches/parity_cellpose.py.
# Here: hand-worked cases, and a dense reference written from cellpose 4.2.1.1's
# documented algorithm (dense IoU over ids 1..max, LSA with -(iou >= th) - iou / 2n).


def dense_cellpose_reference(masks_true, masks_pred, thresholds):
    from scipy.optimize import linear_sum_assignment

    t, p = masks_true.ravel().astype(np.int64), masks_pred.ravel().astype(np.int64)
    overlap = np.zeros((t.max() + 1, p.max() + 1), np.int64)
    np.add.at(overlap, (t, p), 1)
    union = overlap.sum(0, keepdims=True) + overlap.sum(1, keepdims=True) - overlap
    with np.errstate(invalid="ignore"):
        iou = overlap / union
    iou[np.isnan(iou)] = 0.0
    iou = iou[1:, 1:]
    n_true = len(np.unique(t)) - 1
    n_pred = len(np.unique(p)) - 1
    tps = []
    for th in thresholds:
        if n_pred == 0:
            tps.append(0)
            continue
        n_min = min(iou.shape)
        costs = -(iou >= th).astype(float) - iou / (2 * n_min) if n_min else iou
        r, c = linear_sum_assignment(costs)
        tps.append(int(np.count_nonzero(iou[r, c] >= th)))
    return np.array(tps), n_true, n_pred, iou


def test_cellpose_hand_worked():
    t = np.zeros((6, 6), np.uint16)
    p = np.zeros((6, 6), np.uint16)
    t[0:2, 0:2] = 1  # 4 px
    p[0:2, 0:3] = 1  # IoU 4/6
    t[3:6, 3:6] = 2  # 9 px
    p[3:6, 4:6] = 2  # IoU 6/9
    t[0, 5] = 4  # id 3 absent; id 4 unmatched
    ap, tp, fp, fn = cp.average_precision(t, p, threshold=[0.5, 0.66, 0.67])
    assert tp.tolist() == [2, 2, 0] and fp.tolist() == [0, 0, 2] and fn.tolist() == [1, 1, 3]
    assert ap.dtype == np.float32 and ap.tolist() == pytest.approx([2 / 3, 2 / 3, 0.0])
    # cellpose <= 3 counted max label ids (absent id 3 is a miss); "labels" counts present
    assert cp.average_precision(t, p, threshold=0.5, count="max")[3].tolist() == [2]
    assert cp.average_precision(t, p, threshold=0.5, count="labels")[3].tolist() == [1]
    iout, preds = cp.mask_ious(t, p)
    assert iout.tolist() == pytest.approx([4 / 6, 6 / 9, 0, 0]) and preds[:2].tolist() == [1, 2]
    assert cp.mask_ious(t, p, fill_unmatched=False)[1].tolist() == [1, 2, 0, 0]
    aji = cp.aggregated_jaccard_index([t], [p])
    assert aji.tolist() == [(4 + 6) / np.count_nonzero((t > 0) | (p > 0))]


def test_cellpose_edge_conventions():
    empty = np.zeros((5, 5), np.int32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ap, tp, fp, fn = cp.average_precision(empty, empty)
        assert np.isnan(ap).all() and (tp == 0).all()  # two empty masks: 0 / 0
        assert np.isnan(cp.aggregated_jaccard_index([empty], [empty])).all()
    one = empty.copy()
    one[1:3, 1:3] = 1
    ap, tp, fp, fn = cp.average_precision(empty, one, threshold=0.5)
    assert (tp.tolist(), fp.tolist(), fn.tolist()) == ([0], [1], [0])
    # no background pixel: len(unique) - 1 undercounts (cellpose 4); "labels" does not
    full = np.ones((4, 4), np.int32)
    full[:, 2:] = 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # ap = 2 / 0, as in cellpose
        assert cp.average_precision(full, full, threshold=0.5)[1].tolist() == [2]
        assert cp.average_precision(full, full, threshold=0.5)[2].tolist() == [-1]
    assert cp.average_precision(full, full, threshold=0.5, count="labels")[0].tolist() == [1.0]
    # th = 0: every dense entry passes, absent ids included (min(max_true, max_pred))
    sparse_ids = np.zeros((4, 4), np.int32)
    sparse_ids[0, 0], sparse_ids[3, 3] = 5, 9
    assert cp.average_precision(sparse_ids, sparse_ids, threshold=0.0)[1].tolist() == [9]
    # a list of images and array thresholds
    ap, tp, fp, fn = cp.average_precision([one, empty], [one, one], threshold=np.array([0.5, 0.9]))
    assert ap.shape == (2, 2) and tp.tolist() == [[1, 1], [0, 0]]
    with pytest.raises(ValueError):
        cp.average_precision([one], [one, one])
    with pytest.raises(ValueError):
        cp.average_precision(one, one[:2])
    with pytest.raises(ValueError):
        cp.average_precision(one, one, count="nonsense")


def test_cellpose_against_dense_reference():
    thresholds = [0.1, 0.5, 0.75, 0.9]
    for true, pred in list(image_pairs(31, 24)) + cdnet_pairs(6):
        tps, n_true, n_pred, iou = dense_cellpose_reference(true, pred, thresholds)
        ap, tp, fp, fn = cp.average_precision(true, pred, threshold=thresholds)
        assert tp.tolist() == tps.tolist()
        assert fp.tolist() == (n_pred - tps).tolist() and fn.tolist() == (n_true - tps).tolist()
        iout, preds = cp.mask_ious(true, pred)
        assert len(iout) == int(true.max())
        # each reported pair's IoU is the dense matrix entry
        hit = preds > 0
        assert np.array_equal(iout[hit], iou[np.flatnonzero(hit), preds[hit] - 1])


def test_cellpose_many_objects_and_huge_ids():
    side = 100
    grid = (np.arange(side * side).reshape(side, side) + 1).astype(np.uint32)
    tiles = np.kron(grid, np.ones((4, 4), np.uint32))
    ap, tp, fp, fn = cp.average_precision(tiles, np.roll(tiles, 1, axis=1), threshold=[0.5, 0.75])
    assert tp.tolist() == [side * side, 0]
    t = np.zeros((8, 8), np.int64)
    t[:4] = 2**40
    ap, tp, fp, fn = cp.average_precision(t, t, threshold=0.5)  # no 2**40-wide matrix
    assert tp.tolist() == [1] and ap.tolist() == [1.0]


# ------------------------------------------------------------------------------ DAVIS


def test_davis_db_eval_iou_hand_worked():
    a = np.zeros((4, 5), np.uint8)
    s = np.zeros((4, 5), np.uint8)
    a[:2, :2] = 1
    s[:2, 1:3] = 3
    j = davis.db_eval_iou(a, s)
    assert type(j) is np.float64 and j == 2 / 6
    assert davis.db_eval_iou(np.zeros((3, 3)), np.zeros((3, 3))) == 1  # empty union: 1
    assert type(davis.db_eval_iou(np.zeros((3, 3)), np.zeros((3, 3)))) is int
    void = np.zeros((4, 5), bool)
    void[:, 2] = True
    assert davis.db_eval_iou(a, s, void) == 2 / 4
    stack = np.stack([a, np.zeros_like(a), a])
    seg = np.stack([s, np.zeros_like(s), a])
    np.testing.assert_array_equal(davis.db_eval_iou(stack, seg), [2 / 6, 1.0, 1.0])
    four = np.stack([stack, stack])
    assert davis.db_eval_iou(four, np.stack([seg, seg])).shape == (2, 3)
    with pytest.raises(ValueError):
        davis.db_eval_iou(a, s[:3])
    with pytest.raises(ValueError):
        davis.db_eval_iou(a[0], s[0])


def test_davis_db_statistics_hand_worked():
    v = np.array([1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2])
    m, r, d = davis.db_statistics(v)
    # bins: round(linspace(1, 9, 5)) - 1 = [0, 2, 4, 6, 8]; first [0:3], last [6:9]
    assert m == pytest.approx(0.6) and r == pytest.approx(5 / 9) and d == pytest.approx(0.9 - 0.3)
    v = np.array([np.nan, 1.0, 0.0, 0.6])
    m, r, d = davis.db_statistics(v)
    assert m == pytest.approx(1.6 / 3) and r == pytest.approx(0.5)
    # 300 frames: bounds 0, 75, 150, 224, 299 wrap to 0, 75, 150, 224, 43 as uint8
    ramp = np.linspace(1.0, 0.0, 300)
    _, _, d_davis = davis.db_statistics(ramp)
    _, _, d_exact = davis.db_statistics(ramp, uint8_bins=False)
    assert d_exact == pytest.approx(np.mean(ramp[0:76]) - np.mean(ramp[224:300]))
    assert np.isnan(d_davis)  # the last bin, ramp[224:44], is empty


def write_palette_pngs(folder, frames):
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    palette = [v for i in range(256) for v in (i, (7 * i) % 256, (13 * i) % 256)]
    for k, frame in enumerate(frames):
        im = Image.fromarray(frame.astype(np.uint8), mode="P")
        im.putpalette(palette)
        im.save(folder / f"{k:05d}.png")


def test_davis_sequence_semi_supervised(tmp_path):
    pytest.importorskip("PIL")
    gt = np.zeros((5, 6, 8), np.uint8)
    res = np.zeros((5, 6, 8), np.uint8)
    gt[:, 0:2, 0:2] = 1  # object 1: 4 px every frame
    gt[:, 3:6, 4:8] = 2  # object 2: 12 px
    gt[2, 3:6, 4:8] = 0  # object 2 absent in frame 2
    gt[:, 5, 0] = 255  # void pixel
    res[:, 0:2, 0:1] = 1  # 2 of 4 px: J 0.5
    res[1, 5, 0] = 1  # a result pixel on the void pixel
    res[:, 3:6, 6:8] = 2  # 6 of 12: J 0.5
    write_palette_pngs(tmp_path / "gt" / "seq", gt)
    write_palette_pngs(tmp_path / "res" / "seq", res)
    out = davis.evaluate_sequence(tmp_path / "gt" / "seq", tmp_path / "res" / "seq")
    assert out.frame_ids == ["00001", "00002", "00003"]  # first and last not scored
    # frame 1: void counts as background, so object 1 has J 2/5; frame 2: object 2 has
    # no ground truth but a result, J 0
    np.testing.assert_allclose(out.J, [[2 / 5, 0.5, 0.5], [0.5, 0.0, 0.5]])
    np.testing.assert_allclose(out.M, [(2 / 5 + 1) / 3, 1 / 3])
    assert set(out.M_per_object) == {"seq_1", "seq_2"}
    fixed = davis.evaluate_sequence(
        tmp_path / "gt" / "seq", tmp_path / "res" / "seq", ignore_void=True
    )
    np.testing.assert_allclose(fixed.J[0], [0.5, 0.5, 0.5])
    # a result without object 2 at all: DAVIS exits; here object 2 is an empty mask
    res2 = res.copy()
    res2[res2 == 2] = 0
    write_palette_pngs(tmp_path / "res2" / "seq", res2)
    out2 = davis.evaluate_sequence(tmp_path / "gt" / "seq", tmp_path / "res2" / "seq")
    np.testing.assert_allclose(out2.J[1], [0.0, 1.0, 0.0])
    res3 = res.copy()
    res3[1, 0, 7] = 3
    write_palette_pngs(tmp_path / "res3" / "seq", res3)
    with pytest.raises(ValueError):
        davis.evaluate_sequence(tmp_path / "gt" / "seq", tmp_path / "res3" / "seq")
    with pytest.raises(FileNotFoundError):
        davis.evaluate_sequence(tmp_path / "gt" / "seq", tmp_path / "nothing")


def test_davis_sequence_unsupervised(tmp_path):
    pytest.importorskip("PIL")
    gt = np.zeros((4, 6, 6), np.uint8)
    gt[:, :3, :3] = 1
    gt[:, 3:, 3:] = 2
    res = np.zeros_like(gt)
    res[:, 3:, 3:] = 1  # proposal 1 is object 2
    res[:, :3, :2] = 3  # proposal 3 is object 1 (J 6/9)
    res[:, 0, 5] = 2  # proposal 2 is noise
    write_palette_pngs(tmp_path / "gt", gt)
    write_palette_pngs(tmp_path / "res", res)
    out = davis.evaluate_sequence(
        tmp_path / "gt", tmp_path / "res", task="unsupervised", sequence="s"
    )
    assert len(out.frame_ids) == 4  # every frame scored
    # rows come in proposal order: proposal 1 (object 2) first, then proposal 3 (object 1)
    np.testing.assert_allclose(out.J, [[1.0] * 4, [6 / 9] * 4])
    assert sorted(out.M_per_object) == ["s_1", "s_2"]
    assert out.M_per_object["s_1"] == 1.0 and out.M_per_object["s_2"] == pytest.approx(6 / 9)


def test_davis_on_cdnet_sequence(tmp_path):
    pytest.importorskip("PIL")
    frames = cdnet_frames(count=10, start=901, stride=3)
    gt = [(f > 0).astype(np.uint8) for f in frames]  # one object: all vehicles
    res = [np.roll(g, 2, axis=1) for g in gt]
    write_palette_pngs(tmp_path / "gt", gt)
    write_palette_pngs(tmp_path / "res", res)
    out = davis.evaluate_sequence(tmp_path / "gt", tmp_path / "res")
    want = [davis.db_eval_iou(g, r) for g, r in zip(gt[1:-1], res[1:-1])]
    direct = [
        np.count_nonzero(g & r) / np.count_nonzero(g | r) if (g | r).any() else 1.0
        for g, r in zip(gt[1:-1], res[1:-1])
    ]
    np.testing.assert_allclose(out.J[0], want, rtol=0, atol=0)
    np.testing.assert_allclose(out.J[0], direct, rtol=0, atol=0)


# ------------------------------------------------------------------------------- COCO


def rle(labels, ids):
    mask = pytest.importorskip("pycocotools.mask")
    return [mask.encode(np.asfortranarray((labels == i).astype(np.uint8))) for i in ids]


def test_coco_iou_against_pycocotools():
    mask = pytest.importorskip("pycocotools.mask")
    rng = np.random.default_rng(4)
    pairs = list(image_pairs(44, 18)) + cdnet_pairs(6)
    for dt, gt in pairs:
        dt_ids = np.unique(dt[dt != 0])
        gt_ids = np.unique(gt[gt != 0])
        crowd = (rng.random(len(gt_ids)) < 0.3).astype(np.uint8)
        want = mask.iou(rle(dt, dt_ids), rle(gt, gt_ids), crowd)
        got = coco.iou(dt, gt, crowd)
        if isinstance(want, list):
            assert got == want == []
        else:
            assert got.dtype == want.dtype == np.float64 and np.array_equal(got, want)
    # chosen label order, with an id absent from the image (an empty mask: IoU 0)
    dt, gt = pairs[1]
    dt_ids = [int(x) for x in np.unique(dt[dt != 0])[::-1]] + [10**6]
    gt_ids = [int(x) for x in np.unique(gt[gt != 0])]
    want = mask.iou(rle(dt, dt_ids), rle(gt, gt_ids), [0] * len(gt_ids))
    assert np.array_equal(coco.iou(dt, gt, dt_labels=dt_ids, gt_labels=gt_ids), want)


def test_coco_edge_cases():
    empty = np.zeros((4, 4), np.int32)
    one = empty.copy()
    one[1:3, 1:3] = 7
    assert (
        coco.iou(empty, one) == [] and coco.iou(one, empty) == [] and coco.iou(empty, empty) == []
    )
    with pytest.raises(ValueError):
        coco.iou(one, one, [0, 1])
    with pytest.raises(ValueError):
        coco.iou(one, one[:2])
    full = np.full((3, 3), 2**40, np.int64)  # no background, a huge id
    assert coco.iou(full, full).tolist() == [[1.0]]
    assert coco.instance_labels(one).tolist() == [7]


@pytest.mark.parametrize("layout", ["fortran", "strided", "readonly"])
def test_memory_layouts(layout):
    sdm = pytest.importorskip("stardist.matching")
    metrics = pytest.importorskip("skimage.metrics")
    true, pred = next(image_pairs(21, 1, shapes=((40, 48),)))
    true, pred = true.astype(np.int32), pred.astype(np.int32)
    if layout == "fortran":
        t, p = np.asfortranarray(true), np.asfortranarray(pred)
    elif layout == "strided":
        t, p = np.repeat(true, 2, axis=1)[:, ::2], np.repeat(pred, 2, axis=1)[:, ::2]
    else:
        t, p = true.copy(), pred.copy()
        t.flags.writeable = p.flags.writeable = False
    assert_same_matching(
        sdm.matching(true, pred, report_matches=True), sd.matching(t, p, report_matches=True)
    )
    assert_same_sparse(metrics.contingency_table(true, pred), sk.contingency_table(t, p))
    assert sk.adapted_rand_error(t, p) == metrics.adapted_rand_error(true, pred)
    assert np.array_equal(cp.average_precision(t, p)[1], cp.average_precision(true, pred)[1])


def test_no_original_is_imported():
    import sys

    import segconsist.compat as compat

    for name in compat.__all__:
        getattr(compat, name)
    code = Path(sd.__file__).parent
    for f in code.glob("*.py"):
        text = f.read_text()
        for origin in (
            "import stardist",
            "import cellpose",
            "import skimage",
            "from skimage",
            "import sklearn",
            "from sklearn",
        ):
            assert origin not in text, (f.name, origin)
    assert "segconsist.compat.stardist" in sys.modules
    assert os.path.basename(code) == "compat"


# ------------------------------------------------- issue 10 and 13: huge ids, no assignment


def huge_id_pair(rng, shape=(40, 50)):
    true, pred = blobs(rng, shape, 12, dtype=np.int64), None
    pred = perturbed(rng, true)
    big_t = np.where(true > 0, true * 2**40 + 7, 0).astype(np.uint64)
    big_p = np.where(pred > 0, pred * 2**39 + 3, 0).astype(np.uint64)
    return true, pred, big_t, big_p


def test_cellpose_aggregated_jaccard_index_with_40_bit_ids():
    # raised MemoryError: Unable to allocate 40.0 TiB (an array indexed by true id)
    rng = np.random.default_rng(50)
    true, pred, big_t, big_p = huge_id_pair(rng)
    want = cp.aggregated_jaccard_index([true], [pred])
    got = cp.aggregated_jaccard_index([big_t], [big_p])
    assert got.tolist() == want.tolist() and 0 < want[0] < 1
    want_ap = cp.average_precision(true, pred)
    for x, y in zip(cp.average_precision(big_t, big_p), want_ap):
        assert x.tolist() == y.tolist()
    # mask_ious's outputs are indexed by true id by definition: a clear refusal
    with pytest.raises(ValueError, match="one entry per label id.*aggregated_jaccard_index"):
        cp.mask_ious(big_t, big_p)


def test_skimage_contingency_table_with_ids_too_large_for_csr():
    # raised MemoryError (a CSR matrix with 2**40 rows)
    rng = np.random.default_rng(51)
    _, _, big_t, big_p = huge_id_pair(rng)
    for sparse_type in ("matrix", "array"):
        with pytest.raises(ValueError, match=r"indptr.*sparse_type=\"coo\".*segconsist\.overlap"):
            sk.contingency_table(big_t, big_p, sparse_type=sparse_type)
    assert sk.contingency_table(big_t, big_p, sparse_type="coo").shape[0] == int(big_t.max()) + 1


def half_split_pairs(rng, n_images=30, shape=(12, 16)):
    """Images built of 2x2 and 2x4 blocks so that IoU is often exactly 0.5, and objects
    often have two partners at exactly 0.5: the ties the threshold matching must solve."""
    for _ in range(n_images):
        coarse = rng.integers(0, 6, (shape[0] // 2, shape[1] // 4))
        true = np.kron(coarse, np.ones((2, 4), np.int32))
        fine = rng.integers(0, 9, (shape[0] // 2, shape[1] // 2))
        pred = np.kron(fine, np.ones((2, 2), np.int32))
        pred = np.where(rng.random(pred.shape) < 0.5, pred, np.kron(coarse, np.ones((2, 4), int)))
        yield true, pred.astype(np.int32)


MATCH_THRESHOLDS = [0.1, 1 / 3, 0.5, np.nextafter(0.5, 1), 0.50000001, 0.6, 2 / 3, 0.9]


@pytest.mark.slow
def test_threshold_matching_is_the_assignment_restricted_to_passing_pairs():
    from segconsist import overlap
    from segconsist._tracking.assignment import SparseAssignment, ThresholdMatching

    rng = np.random.default_rng(52)
    cases = list(image_pairs(53, 30)) + list(half_split_pairs(rng))
    solved_somewhere = 0
    for true, pred in cases:
        t = overlap(true, pred)
        keep = (t.pairs_a != 0) & (t.pairs_b != 0)
        rows, cols = t.index_a[keep], t.index_b[keep]
        inter = t.intersections[keep]
        area_t, area_p = t.areas_a[t.index_a[keep]], t.areas_b[t.index_b[keep]]
        n = max(1, min(len(np.unique(rows)), len(np.unique(cols))))
        assignment, fast = SparseAssignment(rows, cols), ThresholdMatching(rows, cols)
        for score in (inter / (area_t + area_p - inter), inter / area_t, inter / area_p):
            for thresh in MATCH_THRESHOLDS:
                for passes in (score >= thresh, score.astype(np.float32) >= np.float32(thresh)):
                    costs = -passes.astype(np.float64) - score / (2 * n)
                    want = assignment.solve(costs)
                    want = want[passes[want]]
                    got = fast.passing(passes, costs)
                    np.testing.assert_array_equal(got, want)
                    solved_somewhere += fast._edge_component is not None
    assert solved_somewhere  # the ties at 0.5 were met, not only the forced cases


@pytest.mark.slow
def test_stardist_matching_without_report_is_the_assignment_result(monkeypatch):
    from segconsist._tracking import assignment as _matching

    rng = np.random.default_rng(54)
    cases = list(image_pairs(55, 24)) + list(half_split_pairs(rng, 20))
    for true, pred in cases:
        for criterion in ("iou", "iot", "iop"):
            for exact in (False, True):
                thresh = tuple(float(x) for x in MATCH_THRESHOLDS)
                fast = sd.matching(true, pred, thresh=thresh, criterion=criterion, exact=exact)
                full = sd.matching(
                    true, pred, thresh=thresh, criterion=criterion, exact=exact, report_matches=True
                )
                for f, g in zip(fast, full):
                    for field in f._fields:
                        assert same_value(getattr(f, field), getattr(g, field)), field
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # ap = 0 / 0 for empty pairs
            tps = cp.average_precision(true, pred, threshold=MATCH_THRESHOLDS)[1]
        assert tps.tolist() == dense_cellpose_reference(true, pred, MATCH_THRESHOLDS)[0].tolist()

    # above IoU 0.5 nothing is solved at all
    def no_assignment(*args, **kwargs):
        raise AssertionError("an assignment was solved")

    monkeypatch.setattr(_matching.SparseAssignment, "solve", no_assignment)
    for true, pred in image_pairs(56, 12):
        for thresh in (0.5000001, 0.7, 0.9):
            sd.matching(true, pred, thresh=thresh)
            sd.matching_dataset([true, true], [pred, pred], thresh=thresh, show_progress=False)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                cp.average_precision(true, pred, threshold=[thresh])


def davis_sized_pair(rng, shape, noise=0.05):
    """A few large objects and a second segmentation of them, with scattered noise."""
    yy, xx = np.ogrid[: shape[0], : shape[1]]
    a, b = np.zeros(shape, np.uint8), np.zeros(shape, np.uint8)
    for k in range(1, int(rng.integers(2, 6))):
        cy, cx = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        r = rng.integers(shape[0] // 8, shape[0] // 2)
        a[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = k
        cy, cx, r = (
            cy + rng.integers(-40, 41),
            cx + rng.integers(-40, 41),
            r + rng.integers(-30, 31),
        )
        b[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = k
    b[rng.random(shape) < noise] = 7
    return a, b


@pytest.mark.parametrize("shape", [(480, 854), (1080, 1920)], ids=["480p", "1080p"])
@pytest.mark.slow
def test_skimage_vi_within_1e_12_on_davis_sized_frames(shape):
    # The exact entropies differed from scikit-image's by up to 1.8e-12 on 1080p frames:
    # its normalised cells are float running sums of 1/n. Computed from the same cells,
    # as it does, they agree to a few units in the last place.
    metrics = pytest.importorskip("skimage.metrics")
    for seed in range(3):
        a, b = davis_sized_pair(np.random.default_rng(seed), shape)
        for ignore in ((), (0,)):
            want = metrics.variation_of_information(a, b, ignore_labels=ignore)
            got = sk.variation_of_information(a, b, ignore_labels=ignore)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        table = metrics.contingency_table(a, b, normalize=True)
        np.testing.assert_allclose(
            sk.variation_of_information(table=table),
            metrics.variation_of_information(a, b),
            rtol=0,
            atol=1e-12,
        )
        want = metrics.adapted_rand_error(a, b)
        assert sk.adapted_rand_error(a, b) == want


def test_skimage_scores_of_a_coo_table_with_huge_ids():
    # adapted_rand_error(table=...) summed the table with bincount over the ids themselves
    rng = np.random.default_rng(57)
    true, pred, big_t, big_p = huge_id_pair(rng)
    small = sk.contingency_table(true, pred, sparse_type="coo")
    big = sk.contingency_table(big_t, big_p, sparse_type="coo")
    assert sk.adapted_rand_error(table=big) == sk.adapted_rand_error(table=small)
    np.testing.assert_array_equal(
        sk.variation_of_information(
            table=sk.contingency_table(big_t, big_p, normalize=True, sparse_type="coo")
        ),
        sk.variation_of_information(true, pred),
    )


def test_cellpose_mask_ious_with_huge_predicted_ids():
    # filling in leftovers ranged over every predicted id up to the largest
    rng = np.random.default_rng(58)
    true, pred, _, big_p = huge_id_pair(rng)
    with pytest.raises(ValueError, match="one entry per label id"):
        cp.mask_ious(true, big_p)
    iout, preds = cp.mask_ious(true, big_p, fill_unmatched=False)
    want_iou, want_preds = cp.mask_ious(true, pred, fill_unmatched=False)
    assert iout.tolist() == want_iou.tolist()
    assert (preds > 0).tolist() == (want_preds > 0).tolist()
