"""segconsist.overlap and segconsist.overlap_frames against the plain numpy reference.

Every path the kernel can take (dense / hashed table, one thread / many, a frame cut into
blocks), every label dtype and mixture of dtypes, every memory layout, ignore values and
masks, stacks / lists / generators / array-likes, the FrameOverlaps accessors, fixed edge
cases, bad input, and two real frames of the CDnet highway sequence.
"""

from __future__ import annotations

import functools
import importlib
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from reference import reference_iou, reference_overlap
from segconsist import FrameOverlaps, Overlap, overlap, overlap_frames

# `segconsist.overlap` is the function; the module is needed for WINDOW_BYTES.
overlap_module = importlib.import_module("segconsist.tables")

INT_DTYPES = [np.uint8, np.uint16, np.uint32, np.uint64, np.int8, np.int16, np.int32, np.int64]
ALL_DTYPES = [np.dtype(d) for d in INT_DTYPES] + [np.dtype(np.bool_)]
DTYPE_IDS = [d.name for d in ALL_DTYPES]
INT64_MAX = 2**63 - 1

# Small by default; the "kernel" profile of tests/conftest.py runs 10,000 examples a test.
FAST = (
    settings()
    if settings.default.max_examples >= 10_000
    else settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
)

#: Every way the kernel can count: tests marked with it run each one forced.
STRATEGIES = overlap_module.STRATEGIES


def forced(strategy):
    """overlap and overlap_frames with `strategy` forced (a test shadows the imported names)."""
    return (
        functools.partial(overlap_module.overlap, strategy=strategy),
        functools.partial(overlap_module.overlap_frames, strategy=strategy),
    )


FRAME_COLUMNS = [
    "pairs_a",
    "pairs_b",
    "intersections",
    "index_a",
    "index_b",
    "pair_offsets",
    "labels_a",
    "areas_a",
    "label_offsets_a",
    "labels_b",
    "areas_b",
    "label_offsets_b",
]
OVERLAP_COLUMNS = [
    "labels_a",
    "areas_a",
    "labels_b",
    "areas_b",
    "pairs_a",
    "pairs_b",
    "intersections",
]


# ------------------------------------------------------------------------------ helpers


def native(dtype) -> np.dtype:
    return np.dtype(dtype).newbyteorder("=")


def assert_matches_reference(ov, a, b, ignore_a=(), ignore_b=(), mask=None, same_dtypes=True):
    """``ov`` is exactly the reference table of (a, b): values, dtypes and the derived arrays."""
    assert isinstance(ov, Overlap)
    ref = reference_overlap(a, b, ignore_a, ignore_b, mask)
    for key in OVERLAP_COLUMNS:
        got, want = getattr(ov, key), ref[key]
        np.testing.assert_array_equal(got, want, err_msg=key)
        assert len(got) == len(want), key
    for key in ("labels_a", "pairs_a", "labels_b", "pairs_b") if same_dtypes else ():
        image = a if key.endswith("_a") else b
        assert native(getattr(ov, key).dtype) == native(np.asarray(image).dtype), key
    for key in ("areas_a", "areas_b", "intersections"):
        assert getattr(ov, key).dtype == np.int64, key
    np.testing.assert_array_equal(ov.labels_a[ov.index_a], ov.pairs_a)
    np.testing.assert_array_equal(ov.labels_b[ov.index_b], ov.pairs_b)
    assert ov.index_a.dtype == np.intp and ov.index_b.dtype == np.intp
    assert ov.n_pixels == int(ref["areas_a"].sum()) == int(ref["areas_b"].sum())
    assert len(ov) == len(ref["intersections"])
    np.testing.assert_array_equal(
        ov.pair_areas_a(), ref["areas_a"][np.searchsorted(ref["labels_a"], ref["pairs_a"])]
    )
    if len(ov) <= 2000:  # the reference IoU loops in Python
        np.testing.assert_array_equal(ov.iou(), reference_iou(ref))
    else:
        area_a = ref["areas_a"][np.searchsorted(ref["labels_a"], ref["pairs_a"])]
        area_b = ref["areas_b"][np.searchsorted(ref["labels_b"], ref["pairs_b"])]
        np.testing.assert_array_equal(
            ov.iou(), ref["intersections"] / (area_a + area_b - ref["intersections"])
        )
    assert ov.iou().dtype == np.float64 and ov.unions().dtype == np.int64


def assert_frames_match_reference(
    fo, frames_a, frames_b, ignore_a=(), ignore_b=(), masks=None, same_dtypes=True
):
    """Every frame of ``fo`` is the reference table, and the flat columns agree with the frames."""
    assert isinstance(fo, FrameOverlaps)
    frames_a, frames_b = list(frames_a), list(frames_b)
    assert len(fo) == len(frames_a) == len(frames_b)
    for t, (fa, fb) in enumerate(zip(frames_a, frames_b)):
        mask = None if masks is None else masks[t]
        assert_matches_reference(fo[t], fa, fb, ignore_a, ignore_b, mask, same_dtypes)
    assert_flat_columns_consistent(fo)


def assert_flat_columns_consistent(fo):
    n = len(fo)
    for key in ("pair_offsets", "label_offsets_a", "label_offsets_b"):
        offsets = getattr(fo, key)
        assert offsets.dtype == np.int64 and len(offsets) == n + 1 and offsets[0] == 0, key
        assert np.all(np.diff(offsets) >= 0), key
    assert fo.pair_offsets[-1] == len(fo.intersections) == len(fo.pairs_a) == len(fo.pairs_b)
    assert fo.label_offsets_a[-1] == len(fo.labels_a) == len(fo.areas_a)
    assert fo.label_offsets_b[-1] == len(fo.labels_b) == len(fo.areas_b)
    np.testing.assert_array_equal(fo.frames, np.repeat(np.arange(n), np.diff(fo.pair_offsets)))
    np.testing.assert_array_equal(
        fo.label_frames_a, np.repeat(np.arange(n), np.diff(fo.label_offsets_a))
    )
    np.testing.assert_array_equal(
        fo.label_frames_b, np.repeat(np.arange(n), np.diff(fo.label_offsets_b))
    )
    for arr in (fo.frames, fo.label_frames_a, fo.label_frames_b):
        assert arr.dtype == np.int64
    # Global indices point at the same frame's labels.
    np.testing.assert_array_equal(fo.labels_a[fo.index_a], fo.pairs_a)
    np.testing.assert_array_equal(fo.labels_b[fo.index_b], fo.pairs_b)
    np.testing.assert_array_equal(fo.label_frames_a[fo.index_a], fo.frames)
    np.testing.assert_array_equal(fo.label_frames_b[fo.index_b], fo.frames)
    # The flat columns are the frames' columns, concatenated.
    parts = list(fo)
    assert len(parts) == n
    for key in (
        "pairs_a",
        "pairs_b",
        "intersections",
        "labels_a",
        "areas_a",
        "labels_b",
        "areas_b",
    ):
        whole = getattr(fo, key)
        cat = np.concatenate([getattr(p, key) for p in parts]) if parts else whole[:0]
        np.testing.assert_array_equal(cat, whole, err_msg=key)
    np.testing.assert_array_equal(
        fo.unions(), fo.pair_areas_a() + fo.pair_areas_b() - fo.intersections
    )
    np.testing.assert_array_equal(fo.iou(), fo.intersections / fo.unions())


def assert_same_frames(x, y):
    """Two FrameOverlaps are identical, column by column and dtype by dtype."""
    assert len(x) == len(y)
    for key in FRAME_COLUMNS:
        gx, gy = getattr(x, key), getattr(y, key)
        assert native(gx.dtype) == native(gy.dtype), key
        np.testing.assert_array_equal(gx, gy, err_msg=key)


def assert_same_overlap(x, y):
    for key in OVERLAP_COLUMNS + ["index_a", "index_b"]:
        gx, gy = getattr(x, key), getattr(y, key)
        assert native(gx.dtype) == native(gy.dtype), key
        np.testing.assert_array_equal(gx, gy, err_msg=key)


def piecewise(rng, shape, labels, run=7, dtype=None):
    """A label image made of runs (mean length `run`) along memory order, as real ones are."""
    n = int(np.prod(shape, dtype=np.int64))
    labels = np.asarray(labels, dtype=dtype)
    n_runs = 2 * n // run + 2
    picks = labels[rng.integers(0, len(labels), size=n_runs)]
    lengths = rng.integers(1, 2 * run, size=n_runs)
    return np.resize(np.repeat(picks, lengths), shape)


def extremes(dtype) -> list:
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return [False, True]
    info = np.iinfo(dtype)
    return sorted({int(info.min), int(info.min) + 1, 0, 1, int(info.max) - 1, int(info.max)})


class ArrayLike:
    """The least a stack needs to be: shape, dtype and slicing along the first axis."""

    def __init__(self, arr):
        self._arr = np.asarray(arr)
        self.shape = self._arr.shape
        self.dtype = self._arr.dtype

    def __getitem__(self, key):
        return self._arr[key]


# --------------------------------------------------------------------- hypothesis inputs


@st.composite
def label_pool(draw, dtype):
    """A handful of label values of `dtype`, often at the extremes of its range."""
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return draw(st.sampled_from([[False], [True], [False, True]]))
    info = np.iinfo(dtype)
    value = st.one_of(st.sampled_from(extremes(dtype)), st.integers(int(info.min), int(info.max)))
    return draw(st.lists(value, min_size=1, max_size=6, unique=True))


# Images are drawn coarse (at most 5**4 cells, cheap for hypothesis), then every cell is
# repeated `stretch` times along the last axis and the whole is rolled along memory order,
# so that runs are long enough for the kernel's wide compares and end at different places
# in A, B and the mask.
coarse_shapes = hnp.array_shapes(min_dims=1, max_dims=4, min_side=0, max_side=5)
stretches = st.sampled_from([1, 1, 3, 40])


def _stretch(coarse, stretch, roll):
    fine = np.repeat(coarse, stretch, axis=-1)
    return np.roll(fine.ravel(), roll).reshape(fine.shape)


@st.composite
def label_image(draw, dtype, coarse_shape, stretch):
    pool = np.array(draw(label_pool(dtype)), dtype=np.dtype(dtype))
    idx = draw(hnp.arrays(np.intp, coarse_shape, elements=st.integers(0, len(pool) - 1)))
    return _stretch(pool[idx], stretch, draw(st.integers(0, 50)))


@st.composite
def bool_image(draw, coarse_shape, stretch):
    return _stretch(draw(hnp.arrays(np.bool_, coarse_shape)), stretch, draw(st.integers(0, 50)))


OUT_OF_RANGE = [-1, 256, 65536, 2**32, 2**63, 2**64, 2**70, -(2**63) - 1, -(2**70)]


@st.composite
def ignore_values(draw, image):
    """Nothing, one scalar, or a list: values of the image and values beyond any dtype."""
    present = np.unique(image).tolist() if image.size else [0]
    value = st.one_of(st.sampled_from(present), st.sampled_from(OUT_OF_RANGE))
    return draw(st.one_of(st.just(()), value, st.lists(value, max_size=3)))


@st.composite
def image_pair(draw, same_dtype=True):
    da = draw(st.sampled_from(ALL_DTYPES))
    db = da if same_dtype else draw(st.sampled_from(ALL_DTYPES))
    coarse, stretch = draw(coarse_shapes), draw(stretches)
    a = draw(label_image(da, coarse, stretch))
    b = draw(label_image(db, coarse, stretch))
    mask = draw(st.one_of(st.none(), bool_image(coarse, stretch)))
    return a, b, mask


def no_common_type(a, b) -> bool:
    """True when one image has negative labels and the other labels above 2**63 - 1."""
    values = [int(v) for x in (a, b) if x.size for v in (x.min(), x.max())]
    return bool(values) and min(values) < 0 and max(values) > INT64_MAX


# ---------------------------------------------------------- hypothesis: against the reference


@pytest.mark.parametrize("strategy", STRATEGIES)
@FAST
@given(data=st.data(), pair=image_pair(same_dtype=True), threads=st.sampled_from([1, 2, 3]))
@pytest.mark.slow
def test_overlap_matches_reference_same_dtype(data, pair, threads, strategy):
    overlap, overlap_frames = forced(strategy)
    a, b, mask = pair
    ignore_a = data.draw(ignore_values(a), label="ignore_a")
    ignore_b = data.draw(ignore_values(b), label="ignore_b")
    ov = overlap(a, b, ignore_a=ignore_a, ignore_b=ignore_b, mask=mask, threads=threads)
    assert_matches_reference(ov, a, b, ignore_a, ignore_b, mask)
    # the same pair as a one-frame stack (the stack path validates on its own)
    fo = overlap_frames(
        a[None],
        b[None],
        ignore_a=ignore_a,
        ignore_b=ignore_b,
        mask=None if mask is None else mask[None],
        threads=threads,
    )
    assert len(fo) == 1
    assert_same_overlap(fo[0], ov)


@pytest.mark.parametrize("strategy", STRATEGIES)
@FAST
@given(data=st.data(), pair=image_pair(same_dtype=False), threads=st.sampled_from([1, 2]))
@pytest.mark.slow
def test_overlap_matches_reference_mixed_dtypes(data, pair, threads, strategy):
    overlap, overlap_frames = forced(strategy)
    a, b, mask = pair
    ignore_a = data.draw(ignore_values(a), label="ignore_a")
    ignore_b = data.draw(ignore_values(b), label="ignore_b")
    kwargs = {"ignore_a": ignore_a, "ignore_b": ignore_b, "threads": threads}
    if no_common_type(a, b):
        with pytest.raises(ValueError, match="no integer type holds both"):
            overlap(a, b, mask=mask, **kwargs)
        with pytest.raises(ValueError, match="no integer type holds both"):
            overlap_frames(a[None], b[None], mask=None if mask is None else mask[None], **kwargs)
        return
    ov = overlap(a, b, mask=mask, **kwargs)
    assert_matches_reference(ov, a, b, ignore_a, ignore_b, mask)
    fo = overlap_frames(a[None], b[None], mask=None if mask is None else mask[None], **kwargs)
    assert_same_overlap(fo[0], ov)


def given_frame_stacks(**more):
    """@given with what every stack test draws (dtype, frame shape, stretch, threads) and `more`."""
    return given(
        data=st.data(),
        dtype=st.sampled_from(ALL_DTYPES),
        frame_shape=hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=5),
        stretch=stretches,
        threads=st.sampled_from([1, 2, 3]),
        **more,
    )


def draw_stacks(data, dtype, coarse, stretch):
    """Two label stacks of `dtype` and ignore values for each."""
    a = data.draw(label_image(dtype, coarse, stretch), label="a")
    b = data.draw(label_image(dtype, coarse, stretch), label="b")
    ignore_a = data.draw(ignore_values(a), label="ignore_a")
    ignore_b = data.draw(ignore_values(b), label="ignore_b")
    return a, b, ignore_a, ignore_b


@pytest.mark.parametrize("strategy", STRATEGIES)
@FAST
@given_frame_stacks(
    n_frames=st.integers(0, 5),
    mask_kind=st.sampled_from([None, "shared", "stack", "list", "generator"]),
)
@pytest.mark.slow
def test_overlap_frames_matches_reference(
    data, dtype, n_frames, frame_shape, stretch, mask_kind, threads, strategy
):
    overlap, overlap_frames = forced(strategy)
    coarse = (n_frames,) + frame_shape
    a, b, ignore_a, ignore_b = draw_stacks(data, dtype, coarse, stretch)
    masks = None
    mask_arg = None
    if mask_kind == "shared":
        shared = data.draw(bool_image(frame_shape, stretch), label="mask")
        mask_arg, masks = shared, [shared] * n_frames
    elif mask_kind is not None:
        stack = data.draw(bool_image(coarse, stretch), label="masks")
        masks = list(stack)
        mask_arg = {"stack": stack, "list": list(stack), "generator": (m for m in stack)}[mask_kind]
    fo = overlap_frames(a, b, ignore_a=ignore_a, ignore_b=ignore_b, mask=mask_arg, threads=threads)
    assert_frames_match_reference(fo, a, b, ignore_a, ignore_b, masks)


# -------------------------------------------------------------------- dtypes and label ids


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("dtype", ALL_DTYPES, ids=DTYPE_IDS)
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_every_dtype_at_its_extremes(dtype, threads, strategy):
    overlap, overlap_frames = forced(strategy)
    rng = np.random.default_rng(1)
    values = extremes(dtype)
    a = piecewise(rng, (5, 7, 11), values, run=5, dtype=dtype)
    b = piecewise(rng, (5, 7, 11), values, run=3, dtype=dtype)
    ov = overlap(a, b, threads=threads)
    assert_matches_reference(ov, a, b)
    assert ov.labels_a.dtype == dtype and ov.pairs_b.dtype == dtype
    # both extremes are kept apart from their neighbours
    assert set(ov.labels_a.tolist()) == set(np.unique(a).tolist())
    mask = rng.random(a.shape) < 0.7
    ignore = [values[0], values[-1]]
    assert_matches_reference(
        overlap(a, b, ignore_a=ignore, mask=mask, threads=threads), a, b, ignore, (), mask
    )
    fo = overlap_frames(a, b, ignore_b=values[-1], threads=threads)
    assert_frames_match_reference(fo, a, b, (), values[-1])
    assert fo.labels_a.dtype == dtype


@pytest.mark.parametrize("dtype_a", ALL_DTYPES, ids=DTYPE_IDS)
@pytest.mark.parametrize("dtype_b", ALL_DTYPES, ids=DTYPE_IDS)
def test_every_mixture_of_dtypes(dtype_a, dtype_b):
    rng = np.random.default_rng(2)
    a = piecewise(rng, (6, 40), extremes(dtype_a), dtype=dtype_a)
    b = piecewise(rng, (6, 40), extremes(dtype_b), dtype=dtype_b)
    if no_common_type(a, b):
        with pytest.raises(ValueError, match=f"{np.dtype(dtype_a)}.*{np.dtype(dtype_b)}"):
            overlap(a, b)
        # the same dtypes with uint64 ids that fit int64 are fine
        a, b = (x // 2 if x.dtype == np.uint64 else x for x in (a, b))
        assert not no_common_type(a, b)
    for threads in (1, 2):
        ov = overlap(a, b, threads=threads)
        assert_matches_reference(ov, a, b)
        assert ov.labels_a.dtype == dtype_a and ov.labels_b.dtype == dtype_b


def test_uint64_against_signed_types():
    big = np.array([[0, 2**63, 2**64 - 1, 5]], np.uint64)
    small = np.array([[0, 1, 2, 3]], np.uint64)
    signed = np.array([[-1, 7, -(2**63), 7]], np.int64)
    nonneg = np.array([[4, 7, 2**63 - 1, 0]], np.int64)
    # uint64 ids above 2**63 against non-negative signed labels: exact, in uint64
    assert_matches_reference(overlap(big, nonneg), big, nonneg)
    nonneg8 = (nonneg % 100).astype(np.int8)
    assert_matches_reference(overlap(nonneg8, big), nonneg8, big)
    # small uint64 ids against negative signed labels: exact, in int64
    assert_matches_reference(overlap(small, signed), small, signed)
    assert_matches_reference(
        overlap(signed.astype(np.int16) % 100 - 50, small),
        signed.astype(np.int16) % 100 - 50,
        small,
    )
    # both at once: no integer type holds them
    for a, b in [(big, signed), (signed, big), (big, signed.astype(np.int8))]:
        with pytest.raises(ValueError, match="no integer type holds both") as info:
            overlap(a, b)
        assert str(a.dtype) in str(info.value) and str(b.dtype) in str(info.value)
        with pytest.raises(ValueError, match="no integer type holds both"):
            overlap_frames(a[None], b[None])
        with pytest.raises(ValueError, match="no integer type holds both"):
            overlap_frames([a], [b])


def test_ignore_values_of_the_other_side_range_with_uint64_and_signed():
    """Ignore values are within the *image's* dtype but outside the common kernel dtype."""
    a = np.array([1, 2, 3, 3], np.uint64)
    b_nonneg = np.array([0, 1, 2, 2], np.int32)
    b_neg = np.array([0, -1, 2, 2], np.int32)
    cases = [
        (a, b_nonneg, (), -1),  # common type uint64; -1 is a valid int32 label
        (a, b_nonneg, (), [-1, 2]),
        (a, b_neg, 2**64 - 1, ()),  # common type int64; 2**64 - 1 is a valid uint64 label
        (a, b_neg, [2**63, 3], [-1]),
        (b_neg, a, [-1], 2**64 - 1),
    ]
    for x, y, ignore_x, ignore_y in cases:
        ov = overlap(x, y, ignore_a=ignore_x, ignore_b=ignore_y)
        assert_matches_reference(ov, x, y, ignore_x, ignore_y)
        fo = overlap_frames(x[None], y[None], ignore_a=ignore_x, ignore_b=ignore_y)
        assert_same_overlap(fo[0], ov)


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("bits", [40, 63])
@pytest.mark.parametrize("signed", [False, True])
def test_random_wide_ids(bits, signed, strategy):
    overlap, overlap_frames = forced(strategy)
    rng = np.random.default_rng(bits + signed)
    dtype = np.int64 if signed else np.uint64
    lo = -(2**bits) if signed else 0
    ids_a = rng.integers(lo, 2**bits, size=300, dtype=dtype)
    ids_b = rng.integers(lo, 2**bits, size=200, dtype=dtype)
    a = piecewise(rng, (64, 96), ids_a, run=9)
    b = piecewise(rng, (64, 96), ids_b, run=13)
    mask = piecewise(rng, (64, 96), [True, True, False], run=50)
    ignore = ids_a[:5].tolist()
    for threads in (1, 3):
        ov = overlap(a, b, ignore_a=ignore, mask=mask, threads=threads)
        assert_matches_reference(ov, a, b, ignore, (), mask)
    stack = np.stack([a, np.roll(a, 5)])
    fo = overlap_frames(stack, np.stack([b, b]), threads=2)
    assert_frames_match_reference(fo, stack, [b, b])


def test_bool_labels_against_integers():
    rng = np.random.default_rng(3)
    a = rng.random((9, 13)) < 0.4
    b = piecewise(rng, (9, 13), [-3, 0, 200], dtype=np.int16)
    ov = overlap(a, b, ignore_a=True)
    assert_matches_reference(ov, a, b, True, ())
    assert ov.labels_a.dtype == np.bool_ and ov.labels_a.tolist() == [False]
    fo = overlap_frames([a, ~a], [b, b], ignore_b=[0, 5000])
    assert_frames_match_reference(fo, [a, ~a], [b, b], (), [0, 5000])
    assert fo.labels_a.dtype == np.bool_


def test_ignore_accepts_numpy_scalars_and_any_iterable():
    a = np.array([[1, 2, 3], [3, 2, 1]], np.uint16)
    b = np.array([[5, 5, 6], [6, 6, 5]], np.int32)
    want = overlap(a, b, ignore_a=[1, 3], ignore_b=[6])
    for ignore_a, ignore_b in [
        ((1, 3), 6),
        (np.array([1, 3]), np.int8(6)),
        ({1, 3, 70000}, [np.uint64(6)]),
        ((x for x in (1, 3)), range(6, 7)),
        ([np.int64(1), np.uint8(3)], np.array([6], np.uint64)),
    ]:
        assert_same_overlap(overlap(a, b, ignore_a=ignore_a, ignore_b=ignore_b), want)


# ---------------------------------------------------------------------------- memory layout


def _strided(x, tmp_path):
    big = np.zeros((2 * x.shape[0], 3 * x.shape[1]) + x.shape[2:], x.dtype)
    big[::2, ::3] = x
    return big[::2, ::3]


def _readonly(x, tmp_path):
    y = x.copy()
    y.flags.writeable = False
    return y


def _memmap(x, tmp_path):
    path = tmp_path / f"labels{len(list(tmp_path.iterdir()))}.npy"
    np.save(path, x)
    return np.load(path, mmap_mode="r")


def _big_endian(x, tmp_path):
    if x.dtype.itemsize == 1:
        return x
    return x.astype(x.dtype.newbyteorder(">"))


def _little_endian_from_big(x, tmp_path):
    # a non-native array that is also Fortran-ordered and read-only
    y = np.asfortranarray(_big_endian(x, tmp_path))
    y.flags.writeable = False
    return y


LAYOUTS = {
    "C": lambda x, tmp_path: np.ascontiguousarray(x),
    "F": lambda x, tmp_path: np.asfortranarray(x),
    "strided": _strided,
    "transposed": lambda x, tmp_path: x.T,
    "swapped-axes": lambda x, tmp_path: np.swapaxes(x, 0, -1),
    "reversed": lambda x, tmp_path: x[::-1, ..., ::-1],
    "broadcast": lambda x, tmp_path: np.broadcast_to(x[:1], x.shape),
    "read-only": _readonly,
    "memory-mapped": _memmap,
    "big-endian": _big_endian,
    "big-endian-F-read-only": _little_endian_from_big,
}


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("layout", list(LAYOUTS))
@pytest.mark.parametrize("dtype", [np.uint8, np.int16, np.uint32, np.int64, np.bool_])
def test_memory_layouts_give_the_reference_answer(layout, dtype, tmp_path, strategy):
    overlap, overlap_frames = forced(strategy)
    rng = np.random.default_rng(4)
    values = extremes(dtype) + ([] if dtype == np.bool_ else [3, 4, 5])
    x_a = piecewise(rng, (6, 9, 8), values, run=4, dtype=dtype)
    x_b = piecewise(rng, (6, 9, 8), values, run=6, dtype=dtype)
    x_m = rng.random((6, 9, 8)) < 0.8
    to = LAYOUTS[layout]
    a, b, mask = to(x_a, tmp_path), to(x_b, tmp_path), to(x_m, tmp_path)
    c_copy = [np.ascontiguousarray(v) for v in (a, b, mask)]
    for threads in (1, 2):
        ov = overlap(a, b, mask=mask, threads=threads)
        assert_matches_reference(ov, a, b, (), (), mask)
        assert_same_overlap(ov, overlap(*c_copy[:2], mask=c_copy[2]))
    # the same arrays as stacks of frames (first axis) and as lists of frames
    fo = overlap_frames(a, b, mask=mask, ignore_a=values[0])
    assert_frames_match_reference(fo, a, b, values[0], (), list(mask))
    assert_same_frames(fo, overlap_frames(list(a), list(b), mask=list(mask), ignore_a=values[0]))
    assert_same_frames(fo, overlap_frames(*c_copy[:2], mask=c_copy[2], ignore_a=values[0]))
    # the shared frame mask in the same layout
    fo = overlap_frames(a, b, mask=mask[0])
    assert_frames_match_reference(fo, a, b, masks=[mask[0]] * len(a))
    # inputs are never written to
    for v, orig in zip((a, b, mask), c_copy):
        np.testing.assert_array_equal(v, orig)


def test_big_endian_uint16():
    rng = np.random.default_rng(16)
    native_a = piecewise(rng, (3, 20, 30), [0, 1, 258, 513, 65535], run=9, dtype=np.uint16)
    native_b = piecewise(rng, (3, 20, 30), [0, 7, 256, 65534], run=4, dtype=np.uint16)
    a, b = native_a.astype(">u2"), native_b.astype(">u2")
    # byte-swapped 258 reads as 513: a scrambled pass would confuse them
    assert a.tobytes() != native_a.tobytes()
    ov = overlap(a[0], b[0], ignore_a=65535)
    assert_matches_reference(ov, a[0], b[0], 65535)
    assert_same_overlap(ov, overlap(native_a[0], native_b[0], ignore_a=65535))
    assert ov.labels_a.tolist() == np.unique(native_a[0][native_a[0] != 65535]).tolist()
    for a_, b_ in [
        (a, b),
        (a, native_b),
        (list(a), list(b)),
        (np.asfortranarray(a), b[:, ::-1][:, ::-1]),
    ]:
        fo = overlap_frames(a_, b_, threads=2)
        assert_frames_match_reference(fo, native_a, native_b)


@pytest.mark.parametrize("layout_a", ["C", "F", "strided", "big-endian"])
@pytest.mark.parametrize("layout_b", ["C", "F", "reversed", "memory-mapped"])
def test_mixed_layouts(layout_a, layout_b, tmp_path):
    rng = np.random.default_rng(5)
    x_a = piecewise(rng, (8, 10), [0, 1, 2, 300, 70000], run=3, dtype=np.uint32)
    x_b = piecewise(rng, (8, 10), [-5, 0, 9], run=5, dtype=np.int16)
    x_m = rng.random((8, 10)) < 0.7
    a, b = LAYOUTS[layout_a](x_a, tmp_path), LAYOUTS[layout_b](x_b, tmp_path)
    for mask in (None, np.asfortranarray(x_m), x_m[::-1][::-1]):
        assert_matches_reference(overlap(a, b, mask=mask), a, b, (), (), mask)
    fo = overlap_frames([a, a], [b, b], mask=[x_m, np.asfortranarray(x_m)])
    assert_frames_match_reference(fo, [a, a], [b, b], masks=[x_m, x_m])


# -------------------------------------------------------------------- dimensions and threads


@pytest.mark.parametrize(
    "shape", [(1000,), (30, 41), (5, 6, 7), (3, 4, 5, 6)], ids=lambda s: f"{len(s)}d"
)
@pytest.mark.parametrize("dtype", [np.uint8, np.int32])
def test_one_to_four_dimensions(shape, dtype):
    rng = np.random.default_rng(6)
    a = piecewise(rng, shape, [0, 1, 2, 3, 100], dtype=dtype)
    b = piecewise(rng, shape, [0, 7, 8, 9], run=11, dtype=dtype)
    mask = rng.random(shape) < 0.9
    assert_matches_reference(overlap(a, b, mask=mask, ignore_b=7), a, b, (), 7, mask)
    stack_a, stack_b = np.stack([a, b]), np.stack([b, a])
    fo = overlap_frames(stack_a, stack_b, mask=mask)
    assert_frames_match_reference(fo, stack_a, stack_b, masks=[mask, mask])


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize(
    "dtype, ids",
    [
        (np.uint8, np.arange(0, 256, 3)),  # dense table
        (np.int8, np.arange(-128, 128, 5)),  # dense table, signed
        (np.uint16, np.arange(0, 60000, 997)),  # hashed
        (
            np.uint64,
            np.random.default_rng(7).integers(0, 2**40, 400, dtype=np.uint64),
        ),  # hashed, 40-bit
    ],
    ids=["u8-dense", "i8-dense", "u16-hash", "u64-hash-40bit"],
)
def test_large_frames_are_cut_into_blocks_with_identical_results(dtype, ids, strategy):
    """One frame of 2**18 + ... pixels is split into blocks across threads; runs cross block
    boundaries. Every thread count gives the very same table, which is the reference."""
    overlap, overlap_frames = forced(strategy)
    rng = np.random.default_rng(8)
    shape = (481, 601)  # 289,081 px > 2**18
    assert np.prod(shape) > 2**18
    ids = np.asarray(ids, dtype=dtype)
    a = piecewise(rng, shape, ids, run=300)
    b = piecewise(rng, shape, ids[::-1][:40], run=700)
    mask = piecewise(rng, shape, [True] * 5 + [False], run=5000)
    ignore = ids[:3].tolist()
    results = [overlap(a, b, mask=mask, ignore_a=ignore, threads=t) for t in (1, 2, 3)]
    assert_matches_reference(results[0], a, b, ignore, (), mask)
    for r in results[1:]:
        assert_same_overlap(r, results[0])
    no_mask = [overlap(a, b, threads=t) for t in (1, 2, 3)]
    assert_matches_reference(no_mask[0], a, b)
    for r in no_mask[1:]:
        assert_same_overlap(r, no_mask[0])
    # a few big frames (fewer than 2 per thread: each is cut) and more frames than threads
    stack_a = np.stack([a, np.roll(a, 1000), b.astype(dtype)])
    stack_b = np.stack([b, b, a])
    by_threads = [overlap_frames(stack_a, stack_b, mask=mask, threads=t) for t in (1, 2, 3)]
    assert_frames_match_reference(by_threads[0], stack_a, stack_b, masks=[mask] * 3)
    for fo in by_threads[1:]:
        assert_same_frames(fo, by_threads[0])


def test_many_small_frames_over_threads_are_identical():
    rng = np.random.default_rng(9)
    a = piecewise(rng, (13, 20, 30), np.arange(50), run=5, dtype=np.uint32)
    b = piecewise(rng, (13, 20, 30), np.arange(10, 40), run=8, dtype=np.uint32)
    by_threads = [overlap_frames(a, b, ignore_a=0, threads=t) for t in (1, 2, 3)]
    assert_frames_match_reference(by_threads[0], a, b, 0)
    for fo in by_threads[1:]:
        assert_same_frames(fo, by_threads[0])
    assert_same_frames(overlap_frames(a, b, ignore_a=0), by_threads[0])  # threads=None


# ------------------------------------------------------- stacks, lists, generators, array-likes


def _stack_inputs(rng, n_frames=4, shape=(7, 9), dtype=np.uint16):
    a = piecewise(rng, (n_frames,) + shape, [0, 1, 2, 3, 999], run=4, dtype=dtype)
    b = piecewise(rng, (n_frames,) + shape, [0, 5, 6, 65535], run=6, dtype=dtype)
    masks = rng.random((n_frames,) + shape) < 0.75
    return a, b, masks


SOURCES = {
    "stack": lambda x: x,
    "list": list,
    "tuple": tuple,
    "generator": lambda x: (f for f in x),
    "array-like": ArrayLike,
}


@pytest.mark.parametrize("source_a", list(SOURCES))
@pytest.mark.parametrize("source_b", ["stack", "list", "generator", "array-like"])
@pytest.mark.parametrize("mask_kind", [None, "shared", "stack", "list", "generator"])
def test_every_kind_of_source_gives_the_same_frames(source_a, source_b, mask_kind):
    rng = np.random.default_rng(10)
    a, b, masks = _stack_inputs(rng)
    mask_args = {
        None: lambda: None,
        "shared": lambda: masks[0],
        "stack": lambda: masks,
        "list": lambda: list(masks),
        "generator": lambda: (m for m in masks),
    }
    per_frame = (
        None
        if mask_kind is None
        else ([masks[0]] * len(a) if mask_kind == "shared" else list(masks))
    )
    want = overlap_frames(
        a, b, mask=None if per_frame is None else np.stack(per_frame), ignore_b=[5]
    )
    assert_frames_match_reference(want, a, b, (), [5], per_frame)
    got = overlap_frames(
        SOURCES[source_a](a), SOURCES[source_b](b), mask=mask_args[mask_kind](), ignore_b=[5]
    )
    assert_same_frames(got, want)


@pytest.mark.parametrize("window_bytes", [1, 100, 1000])
@pytest.mark.parametrize("source", ["list", "generator", "array-like"])
def test_small_windows_give_the_same_frames(monkeypatch, window_bytes, source):
    """Streams and array-likes are read a window at a time; many windows, same answer."""
    rng = np.random.default_rng(11)
    a, b, masks = _stack_inputs(rng, n_frames=9)
    want = overlap_frames(a, b, mask=masks)
    monkeypatch.setattr(overlap_module, "WINDOW_BYTES", window_bytes)
    for mask in (masks, list(masks), None):
        got = overlap_frames(SOURCES[source](a), SOURCES[source](b), mask=mask, threads=2)
        assert_same_frames(got, want if mask is not None else overlap_frames(a, b))
    empty = overlap_frames(SOURCES[source](a[:0]), SOURCES[source](b[:0]))
    assert len(empty) == 0


def test_generators_are_consumed_a_window_at_a_time(monkeypatch):
    """Streaming: frames are counted as they come, a window at a time, not all read first."""
    rng = np.random.default_rng(12)
    a, b, _ = _stack_inputs(rng, n_frames=5)
    seen = []

    def frames(x, tag):
        for t, f in enumerate(x):
            seen.append((tag, t))
            yield f

    count = overlap_module._count

    def spy(*args):
        seen.append(("count", sum(args[3])))  # frames in this call
        return count(*args)

    monkeypatch.setattr(overlap_module, "_count", spy)
    monkeypatch.setattr(overlap_module, "WINDOW_BYTES", 2 * a[0].nbytes)
    fo = overlap_frames(frames(a, "a"), frames(b, "b"))
    assert_frames_match_reference(fo, a, b)
    assert seen == [
        ("a", 0),
        ("b", 0),
        ("a", 1),
        ("b", 1),
        ("count", 2),
        ("a", 2),
        ("b", 2),
        ("a", 3),
        ("b", 3),
        ("count", 2),
        ("a", 4),
        ("b", 4),
        ("count", 1),
    ]


def test_ignore_iterators_hold_for_every_kernel_call(monkeypatch):
    """An iterator of ignore values is read once and applied to every window and shape."""
    fa = [
        np.array([1, 2, 3], np.uint16),
        np.array([[1, 2]], np.uint16),
        np.array([1] * 5, np.uint16),
    ]
    fb = [np.ones_like(f) for f in fa]
    fo = overlap_frames(fa, fb, ignore_a=iter([1, 2]))
    assert_frames_match_reference(fo, fa, fb, [1, 2])
    assert fo.labels_a.tolist() == [3]
    monkeypatch.setattr(overlap_module, "WINDOW_BYTES", 1)
    stack = ArrayLike(np.stack([fa[0]] * 4))
    fo = overlap_frames(stack, stack, ignore_b=(v for v in [3, 1]))
    assert_frames_match_reference(fo, [fa[0]] * 4, [fa[0]] * 4, (), [3, 1])
    assert fo.labels_a.tolist() == [2] * 4


def test_frames_of_different_shapes_in_one_stream(monkeypatch):
    rng = np.random.default_rng(13)
    shapes_ = [(4, 5), (20,), (2, 3, 4), (0, 3), (1,), (4, 5), (5, 4), (2, 2, 2, 3), (24,)]
    fa = [piecewise(rng, s, [0, 1, 2, 40000], run=3, dtype=np.uint16) for s in shapes_]
    fb = [piecewise(rng, s, [0, 8, 9], run=2, dtype=np.uint16) for s in shapes_]
    fm = [rng.random(s) < 0.6 for s in shapes_]
    fo = overlap_frames(fa, fb, mask=fm, ignore_a=2)
    assert_frames_match_reference(fo, fa, fb, 2, (), fm)
    assert_same_frames(overlap_frames(iter(fa), iter(fb), mask=iter(fm), ignore_a=2), fo)
    monkeypatch.setattr(overlap_module, "WINDOW_BYTES", 50)
    assert_same_frames(overlap_frames(fa, fb, mask=fm, ignore_a=2, threads=3), fo)
    fo = overlap_frames(fa, fb)
    assert_frames_match_reference(fo, fa, fb)


def test_frames_of_different_dtypes_in_one_stream():
    """Each frame keeps its labels exactly; the columns take a dtype that holds them all."""
    fa = [
        np.array([1, 2, 2], np.uint8),
        np.array([300, -2, 2], np.int16),
        np.array([True, False, True]),
    ]
    fb = [np.array([1, 2, 9], np.int16)] * 3
    fo = overlap_frames(fa, fb)
    assert_frames_match_reference(fo, fa, fb, same_dtypes=False)
    assert fo.labels_a.dtype == np.int16 and fo.labels_b.dtype == np.int16
    assert fo[0].labels_a.tolist() == [1, 2]
    assert fo[1].labels_a.tolist() == [-2, 2, 300]
    assert fo[2].labels_a.tolist() == [0, 1]
    fa = [np.array([2**64 - 1], np.uint64), np.array([-1], np.int8)]
    fb = [np.array([1], np.uint8)] * 2
    with pytest.raises(TypeError, match="frame 1 of a.*int8.*uint64"):
        overlap_frames(fa, fb)


# -------------------------------------------------------------------- FrameOverlaps accessors


def _small_frames():
    a = np.array(
        [
            [[0, 1, 1], [0, 1, 1]],
            [[2, 2, 0], [2, 2, 0]],
            [[0, 0, 0], [0, 0, 0]],
        ],
        np.uint16,
    )
    b = np.array(
        [
            [[0, 0, 2], [0, 2, 2]],
            [[5, 5, 5], [0, 0, 5]],
            [[7, 7, 0], [0, 0, 0]],
        ],
        np.uint16,
    )
    return a, b


def test_frame_overlaps_accessors():
    a, b = _small_frames()
    fo = overlap_frames(a, b)
    assert len(fo) == 3
    assert "3 frames" in repr(fo)
    # frame 0 by hand: (0,0)x2, (1,0)x1, (1,2)x3
    f0 = fo[0]
    assert f0.pairs_a.tolist() == [0, 1, 1] and f0.pairs_b.tolist() == [0, 0, 2]
    assert f0.intersections.tolist() == [2, 1, 3]
    assert f0.labels_a.tolist() == [0, 1] and f0.areas_a.tolist() == [2, 4]
    assert f0.labels_b.tolist() == [0, 2] and f0.areas_b.tolist() == [3, 3]
    assert f0.unions().tolist() == [3, 6, 4]
    np.testing.assert_allclose(f0.iou(), [2 / 3, 1 / 6, 3 / 4])
    assert f0.n_pixels == 6 and len(f0) == 3
    # negative indices and numpy integers
    assert_same_overlap(fo[-1], fo[2])
    assert_same_overlap(fo[-3], fo[0])
    assert_same_overlap(fo[np.int64(1)], fo[1])
    for bad in (3, -4, 100):
        with pytest.raises(IndexError):
            fo[bad]
    with pytest.raises(TypeError):
        fo["0"]
    with pytest.raises(TypeError):
        fo[1.0]
    # iteration is the frames in order
    frames = list(fo)
    assert len(frames) == 3 and all(isinstance(f, Overlap) for f in frames)
    for t, f in enumerate(frames):
        assert_same_overlap(f, fo[t])
        assert_matches_reference(f, a[t], b[t])
    # concatenated columns
    assert fo.frames.tolist() == [0, 0, 0, 1, 1, 1, 2, 2]
    assert fo.pair_offsets.tolist() == [0, 3, 6, 8]
    assert fo.label_offsets_a.tolist() == [0, 2, 4, 5]
    assert fo.label_offsets_b.tolist() == [0, 2, 4, 6]
    assert fo.label_frames_a.tolist() == [0, 0, 1, 1, 2]
    assert fo.label_frames_b.tolist() == [0, 0, 1, 1, 2, 2]
    assert fo.labels_a.tolist() == [0, 1, 0, 2, 0]
    assert fo.areas_a.tolist() == [2, 4, 2, 4, 6]
    np.testing.assert_array_equal(fo.labels_a[fo.index_a], fo.pairs_a)
    np.testing.assert_array_equal(fo.labels_b[fo.index_b], fo.pairs_b)
    np.testing.assert_array_equal(fo.label_frames_a[fo.index_a], fo.frames)
    np.testing.assert_array_equal(fo.unions(), np.concatenate([f.unions() for f in frames]))
    np.testing.assert_array_equal(fo.iou(), np.concatenate([f.iou() for f in frames]))
    np.testing.assert_array_equal(
        fo.pair_areas_b(), np.concatenate([f.pair_areas_b() for f in frames])
    )
    assert_flat_columns_consistent(fo)


def test_to_pandas():
    pd = pytest.importorskip("pandas")
    a, b = _small_frames()
    fo = overlap_frames(a, b)
    df = fo.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == [
        "frame",
        "label_a",
        "label_b",
        "intersection",
        "area_a",
        "area_b",
        "union",
        "iou",
    ]
    assert len(df) == len(fo.intersections)
    np.testing.assert_array_equal(df["frame"], fo.frames)
    np.testing.assert_array_equal(df["label_a"], fo.pairs_a)
    np.testing.assert_array_equal(df["label_b"], fo.pairs_b)
    np.testing.assert_array_equal(df["intersection"], fo.intersections)
    np.testing.assert_array_equal(df["area_a"], fo.pair_areas_a())
    np.testing.assert_array_equal(df["area_b"], fo.pair_areas_b())
    np.testing.assert_array_equal(df["union"], fo.unions())
    np.testing.assert_array_equal(df["iou"], fo.iou())
    assert df["label_a"].dtype == np.uint16
    for t in range(len(fo)):
        rows = df[df["frame"] == t].drop(columns="frame").reset_index(drop=True)
        pd.testing.assert_frame_equal(rows, fo[t].to_pandas())
    one = overlap(a[0], b[0]).to_pandas()
    assert list(one.columns) == [
        "label_a",
        "label_b",
        "intersection",
        "area_a",
        "area_b",
        "union",
        "iou",
    ]
    assert one.to_dict("list") == {
        "label_a": [0, 1, 1],
        "label_b": [0, 0, 2],
        "intersection": [2, 1, 3],
        "area_a": [2, 4, 4],
        "area_b": [3, 3, 3],
        "union": [3, 6, 4],
        "iou": [2 / 3, 1 / 6, 3 / 4],
    }
    empty = overlap_frames(a[:0], b[:0]).to_pandas()
    assert len(empty) == 0 and empty.columns[0] == "frame"


# ------------------------------------------------------------------------------ edge cases


@pytest.mark.parametrize("shape", [(0,), (0, 5), (5, 0), (2, 0, 3)])
@pytest.mark.parametrize("dtype", [np.uint8, np.int64])
def test_empty_images(shape, dtype):
    a = np.zeros(shape, dtype)
    ov = overlap(a, a, mask=np.ones(shape, bool))
    assert_matches_reference(ov, a, a)
    assert len(ov) == 0 and ov.n_pixels == 0 and len(ov.labels_a) == 0
    assert ov.labels_a.dtype == dtype and ov.iou().dtype == np.float64
    fo = overlap_frames(np.stack([a, a, a]), np.stack([a, a, a]), threads=2)
    assert len(fo) == 3 and len(fo.intersections) == 0
    assert fo.pair_offsets.tolist() == [0, 0, 0, 0]


@pytest.mark.parametrize("dtype", [np.uint8, np.int32])
def test_no_frames(dtype):
    for a, b in [
        (np.zeros((0, 4, 4), dtype), np.zeros((0, 4, 4), dtype)),
        ([], []),
        (iter([]), iter([])),
        (ArrayLike(np.zeros((0, 3), dtype)), ArrayLike(np.zeros((0, 3), dtype))),
    ]:
        fo = overlap_frames(a, b, mask=None)
        assert len(fo) == 0 and list(fo) == []
        assert fo.pair_offsets.tolist() == [0] and fo.label_offsets_a.tolist() == [0]
        assert len(fo.frames) == 0 and len(fo.iou()) == 0
        with pytest.raises(IndexError):
            fo[0]
        with pytest.raises(IndexError):
            fo[-1]
    stack = overlap_frames(np.zeros((0, 4, 4), dtype), np.zeros((0, 4, 4), dtype))
    assert stack.labels_a.dtype == dtype


@pytest.mark.parametrize("dtype", ALL_DTYPES, ids=DTYPE_IDS)
def test_single_label(dtype):
    value = extremes(dtype)[-1]
    a = np.full((17, 33), value, dtype)
    ov = overlap(a, a)
    assert ov.labels_a.tolist() == [value] and ov.areas_a.tolist() == [17 * 33]
    assert ov.intersections.tolist() == [17 * 33] and ov.iou().tolist() == [1.0]
    assert_matches_reference(ov, a, a)
    big = np.full((300, 1000), value, dtype)
    for threads in (1, 2, 3):
        assert overlap(big, big, threads=threads).intersections.tolist() == [300_000]


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int64, np.bool_])
def test_everything_ignored_or_masked_out(dtype):
    rng = np.random.default_rng(14)
    values = extremes(dtype)
    a = piecewise(rng, (10, 12), values, dtype=dtype)
    b = piecewise(rng, (10, 12), values, dtype=dtype)
    for kwargs in (
        {"ignore_a": values},
        {"ignore_b": np.unique(b).tolist()},
        {"mask": np.zeros(a.shape, bool)},
        {"ignore_a": values[:1], "ignore_b": values[1:], "mask": np.zeros(a.shape, bool)},
    ):
        for threads in (1, 2):
            ov = overlap(a, b, threads=threads, **kwargs)
            assert (
                len(ov) == 0
                and ov.n_pixels == 0
                and len(ov.labels_a) == 0
                and len(ov.labels_b) == 0
            )
            assert ov.labels_a.dtype == dtype
        fo = overlap_frames(
            np.stack([a, b]),
            np.stack([b, a]),
            **{
                k: (np.zeros((2,) + a.shape, bool) if k == "mask" else v) for k, v in kwargs.items()
            },
        )
        assert len(fo) == 2 and len(fo.intersections) == 0 and len(fo.labels_a) == 0


def test_ignore_on_one_side_removes_the_pixels_from_both():
    a = np.array([0, 0, 1, 1, 2, 2], np.uint32)
    b = np.array([7, 8, 7, 8, 7, 9], np.uint32)
    ov = overlap(a, b, ignore_a=0, ignore_b=9)
    assert ov.pairs_a.tolist() == [1, 1, 2] and ov.pairs_b.tolist() == [7, 8, 7]
    assert ov.labels_b.tolist() == [7, 8] and ov.areas_b.tolist() == [2, 1]
    assert ov.labels_a.tolist() == [1, 2] and ov.areas_a.tolist() == [2, 1]


@pytest.mark.parametrize("shape", [(1,), (1, 1), (1, 1, 1), (1, 1, 1, 1)])
@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint64, np.bool_])
def test_one_pixel_images(shape, dtype):
    hi = extremes(dtype)[-1]
    lo = extremes(dtype)[0]
    a, b = np.full(shape, hi, dtype), np.full(shape, lo, dtype)
    ov = overlap(a, b)
    assert (
        ov.pairs_a.tolist() == [hi]
        and ov.pairs_b.tolist() == [lo]
        and ov.intersections.tolist() == [1]
    )
    assert_matches_reference(ov, a, b)
    assert len(overlap(a, b, mask=np.zeros(shape, bool))) == 0
    assert len(overlap(a, b, ignore_b=lo)) == 0
    fo = overlap_frames(np.stack([a, b]), np.stack([b, a]))
    assert_frames_match_reference(fo, [a, b], [b, a])


def test_same_array_on_both_sides():
    rng = np.random.default_rng(15)
    a = piecewise(rng, (20, 20), np.arange(30), dtype=np.int32)
    ov = overlap(a, a)
    np.testing.assert_array_equal(ov.pairs_a, ov.pairs_b)
    np.testing.assert_array_equal(ov.iou(), np.ones(len(ov)))
    assert_matches_reference(ov, a, a)


def test_python_lists_are_label_images():
    ov = overlap([[0, 1], [1, 2]], [[5, 5], [6, 6]], mask=[[True, True], [False, True]])
    assert_matches_reference(
        ov,
        np.array([[0, 1], [1, 2]]),
        np.array([[5, 5], [6, 6]]),
        mask=[[True, True], [False, True]],
    )
    fo = overlap_frames([[[0, 1]], [[1, 1]]], [[[3, 3]], [[3, 4]]])
    assert fo.intersections.tolist() == [1, 1, 1, 1]


# ------------------------------------------------------------------------------ bad input


def test_shape_mismatch_names_both_shapes():
    a, b = np.zeros((2, 3), np.uint8), np.zeros((3, 2), np.uint8)
    with pytest.raises(ValueError, match=r"\(2, 3\).*\(3, 2\)"):
        overlap(a, b)
    with pytest.raises(ValueError, match=r"\(4, 2, 3\).*\(4, 3, 2\)"):
        overlap_frames(np.zeros((4, 2, 3), np.int8), np.zeros((4, 3, 2), np.int8))
    with pytest.raises(ValueError, match=r"\(4, 2, 3\).*\(5, 2, 3\)"):
        overlap_frames(np.zeros((4, 2, 3), int), np.zeros((5, 2, 3), int))
    with pytest.raises(ValueError, match=r"frame 1.*\(2, 3\).*\(2, 4\)"):
        overlap_frames([a, a], [a, np.zeros((2, 4), np.uint8)])
    with pytest.raises(ValueError, match=r"\(6,\).*\(2, 3\)"):
        overlap(a.ravel(), a)


BAD_DTYPES = [np.float32, np.float64, np.complex128, object, str, np.datetime64, np.void]


def _bad_array(dtype, shape=(2, 3)):
    if dtype is np.datetime64:
        return np.zeros(shape, "datetime64[s]")
    if dtype is np.void:
        return np.zeros(shape, "V2")
    if dtype is str:
        return np.full(shape, "x")
    return np.zeros(shape, dtype)


@pytest.mark.parametrize("dtype", BAD_DTYPES, ids=lambda d: getattr(d, "__name__", str(d)))
def test_non_integer_dtypes_are_type_errors(dtype):
    bad, good = _bad_array(dtype), np.zeros((2, 3), np.uint8)
    name = str(bad.dtype)
    for x, y in [(bad, good), (good, bad), (bad, bad)]:
        with pytest.raises(TypeError, match="integers or bools"):
            overlap(x, y)
        with pytest.raises(TypeError, match="integers or bools"):
            overlap_frames(x[None], y[None])
        with pytest.raises(TypeError, match="integers or bools"):
            overlap_frames([x], [y])
    with pytest.raises(TypeError, match=re.escape(name)):
        overlap(bad, good)
    with pytest.raises(TypeError):
        overlap([[1.5, 2.0]], [[1, 2]])


def test_zero_dimensional_input():
    for x, y in [
        (np.int64(3), np.int64(3)),
        (np.array(3), np.array(3)),
        (np.array(3), np.array([3])),
        (5, 5),
    ]:
        with pytest.raises(ValueError, match="0-d|at least one dimension"):
            overlap(x, y)
    with pytest.raises(ValueError, match="at least one dimension"):
        overlap_frames(np.array(3), np.array(3))
    with pytest.raises(ValueError, match="at least one dimension"):
        overlap_frames(np.arange(3), np.arange(3))  # a stack of 0-d frames
    with pytest.raises(ValueError, match="0-d"):
        overlap_frames([np.array(3)], [np.array(3)])
    with pytest.raises(TypeError):
        overlap_frames(5, 5)


def test_bad_masks():
    a = np.zeros((2, 3), np.uint8)
    stack = np.zeros((4, 2, 3), np.uint8)
    with pytest.raises(ValueError, match=r"\(3, 2\)"):
        overlap(a, a, mask=np.ones((3, 2), bool))
    with pytest.raises(ValueError, match="mask"):
        overlap(a, a, mask=np.ones((2, 3, 1), bool))
    for dtype in (np.uint8, np.int64, np.float64, object):
        with pytest.raises(TypeError, match="bool"):
            overlap(a, a, mask=np.ones((2, 3), dtype))
        with pytest.raises(TypeError, match="bool"):
            overlap_frames(stack, stack, mask=np.ones((2, 3), dtype))
        with pytest.raises(TypeError, match="bool"):
            overlap_frames(stack, stack, mask=np.ones((4, 2, 3), dtype))
        with pytest.raises(TypeError, match="bool"):
            overlap_frames(list(stack), list(stack), mask=np.ones((4, 2, 3), dtype))
        with pytest.raises(TypeError, match="bool"):
            overlap_frames(list(stack), list(stack), mask=[np.ones((2, 3), dtype)] * 4)
    with pytest.raises(ValueError, match="mask"):
        overlap_frames(stack, stack, mask=np.ones((4, 3, 2), bool))
    with pytest.raises(ValueError, match="mask"):
        overlap_frames(stack, stack, mask=np.ones((3, 2, 3), bool))
    with pytest.raises(ValueError, match="mask"):
        overlap_frames(stack, stack, mask=np.ones((3,), bool))
    with pytest.raises(ValueError, match=r"frame 2.*mask"):
        overlap_frames(
            list(stack), list(stack), mask=[np.ones((2, 3), bool)] * 2 + [np.ones((3, 2), bool)] * 2
        )
    with pytest.raises(ValueError, match="mask"):
        overlap_frames(list(stack), list(stack), mask=np.ones((2,), bool))
    with pytest.raises(TypeError, match="mask"):
        overlap_frames(list(stack), list(stack), mask=5)


def test_mask_iterables_of_the_wrong_length():
    stack = np.zeros((4, 2, 3), np.uint8)
    masks = [np.ones((2, 3), bool)] * 4
    with pytest.raises(ValueError, match="frame 2"):
        overlap_frames(list(stack), list(stack), mask=masks[:2])
    with pytest.raises(ValueError, match="frame 3"):
        overlap_frames(iter(stack), iter(stack), mask=iter(masks[:3]))
    with pytest.raises(ValueError, match="mask"):
        overlap_frames(stack, stack, mask=(m for m in masks[:3]))
    # one mask too many is as wrong as one too few
    with pytest.raises(ValueError, match="mask"):
        overlap_frames(list(stack), list(stack), mask=masks + masks[:1])
    with pytest.raises(ValueError, match="mask"):
        overlap_frames(stack, stack, mask=masks + masks[:1])
    with pytest.raises(ValueError, match="mask"):
        overlap_frames(iter(stack), iter(stack), mask=iter(masks + masks[:1]))


@pytest.mark.parametrize("kind", ["list", "generator"])
def test_iterables_of_different_length_name_the_frame(kind):
    frame = np.zeros((2, 3), np.int32)
    make = list if kind == "list" else iter
    with pytest.raises(ValueError, match="b ran out at frame 2"):
        overlap_frames(make([frame] * 3), make([frame] * 2))
    with pytest.raises(ValueError, match="a ran out at frame 0"):
        overlap_frames(make([]), make([frame]))
    with pytest.raises(ValueError, match="a ran out at frame 4"):
        overlap_frames(make([frame] * 4), np.stack([frame] * 6))
    with pytest.raises(ValueError, match="b ran out at frame 1"):
        overlap_frames(np.stack([frame] * 2), make([frame]))


@pytest.mark.parametrize("threads", [0, -1, -100, np.int64(0)])
def test_threads_below_one(threads):
    a = np.zeros((2, 3), np.uint8)
    with pytest.raises(ValueError, match="threads"):
        overlap(a, a, threads=threads)
    with pytest.raises(ValueError, match="threads"):
        overlap_frames(a[None], a[None], threads=threads)
    with pytest.raises(ValueError, match="threads"):
        overlap_frames([a], [a], threads=threads)


@pytest.mark.parametrize("threads", [1.0, 2.5, "2", [1], np.float64(2)])
def test_threads_not_an_integer(threads):
    a = np.zeros((2, 3), np.uint8)
    with pytest.raises(TypeError, match="threads"):
        overlap(a, a, threads=threads)
    with pytest.raises(TypeError, match="threads"):
        overlap_frames(a[None], a[None], threads=threads)


def test_threads_accepts_numpy_integers():
    a = np.arange(6, dtype=np.uint8).reshape(2, 3)
    assert_same_overlap(overlap(a, a, threads=np.int32(2)), overlap(a, a))


def test_ignore_values_must_be_integers():
    a = np.zeros((2, 3), np.uint8)
    for bad in ([1.5], 1.5, ["x"], [None], None, [[1, 2]]):
        with pytest.raises(TypeError, match="ignore_a"):
            overlap(a, a, ignore_a=bad)
        with pytest.raises(TypeError, match="ignore_b"):
            overlap_frames(a[None], a[None], ignore_b=bad)


def test_not_arrays_at_all():
    with pytest.raises(TypeError):
        overlap_frames(object(), object())
    with pytest.raises(TypeError):
        overlap(object(), object())


def _core_call(**overrides):
    """Call the compiled kernel by keyword with a valid one-frame call, changed by `overrides`."""
    from segconsist import _core

    a = np.zeros(6, np.uint16)
    kwargs = {
        "dtype": "u16",
        "a": [a],
        "b": [a],
        "frames_per_item": [1],
        "frame_len": 6,
        "masks": None,
        "ignore_a": [],
        "ignore_b": [],
        "threads": 1,
    }
    kwargs.update(overrides)
    return _core.contingency_frames(**kwargs)


def test_core_never_panics_on_inconsistent_arguments():
    """The binding trusts the wrapper, but a wrong call is still an exception, not a panic."""
    a = np.zeros(6, np.uint16)
    assert _core_call().intersections.tolist() == [6]
    cases = [
        (TypeError, {"dtype": "f32"}),
        (ValueError, {"threads": 0}),
        (ValueError, {"b": [a[:5]]}),
        (ValueError, {"frames_per_item": [2]}),
        (ValueError, {"frames_per_item": [1, 1], "frame_len": 3}),
        (ValueError, {"a": [a[::2]], "b": [a[::2]], "frame_len": 3}),
        (ValueError, {"masks": [np.ones(5, bool)]}),
        (ValueError, {"masks": []}),
        (TypeError, {"dtype": "u8"}),
        (OverflowError, {"ignore_a": [-1]}),
        (OverflowError, {"frame_len": -1}),
    ]
    for err, overrides in cases:
        with pytest.raises(err):
            _core_call(**overrides)


def test_core_rejects_frame_counts_whose_product_overflows():
    # frames_per_item * frame_len once wrapped around, passed the length check and panicked
    empty = np.zeros(0, np.uint16)
    with pytest.raises(ValueError):
        _core_call(a=[empty], b=[empty], frames_per_item=[4], frame_len=2**62)


# ------------------------------------------------------------- row-to-row hints in the kernel


def tiles(shape, tile, ids, offset=(0, 0), shear=0):
    """A segmentation-like image of rectangular tiles (coherent from row to row), optionally
    sheared so that the run above a run often belongs to another pair."""
    y = np.arange(shape[0])[:, None] + offset[0]
    x = np.arange(shape[1])[None, :] + offset[1] + shear * y
    n_cols = (shape[1] + offset[1] + shear * (shape[0] + offset[0])) // tile[1] + 1
    return ids[((y // tile[0]) * n_cols + x // tile[1]) % len(ids)]


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize(
    "width, dtype, shear",
    [
        (15, np.uint64, 1),  # too short for hints
        (16, np.int16, 0),  # the shortest hinted row
        (16, np.uint64, 1),
        (640, np.uint32, 0),
        (640, np.int64, 1),
        (4096, np.uint16, 1),  # the longest hinted row
        (4097, np.uint64, 0),  # too long
    ],
    ids=lambda v: getattr(v, "__name__", str(v)),
)
def test_many_pairs_on_coherent_rows(width, dtype, shear, strategy):
    """Thousands of pairs (a table too big for L1, where the kernel starts trusting the slot of
    the run above) on rows of every kind of width, straight or sheared (the run above is then
    often another pair). Every thread count, and frames cut into blocks, give the reference."""
    overlap, overlap_frames = forced(strategy)
    rng = np.random.default_rng(width)
    info = np.iinfo(dtype)
    ids = np.unique(
        rng.integers(int(info.min), int(info.max), size=20000, dtype=dtype, endpoint=True)
    )
    shape = (max(8, 150_000 // width), width)  # > 2 * 2**16 px: cut into blocks over threads
    a = tiles(shape, (6, 10), rng.permutation(ids), shear=shear)
    b = tiles(shape, (8, 6), rng.permutation(ids), offset=(1, 2), shear=-shear)
    results = [overlap(a, b, threads=t) for t in (1, 2, 3)]
    assert len(results[0]) > 3000
    assert_matches_reference(results[0], a, b)
    for r in results[1:]:
        assert_same_overlap(r, results[0])
    # the same pixels through the masked path and as a two-frame stack
    assert_same_overlap(overlap(a, b, mask=np.ones(shape, bool)), results[0])
    fo = overlap_frames(np.stack([a, b]), np.stack([b, a]), threads=2)
    assert_same_overlap(fo[0], results[0])
    assert_matches_reference(fo[1], b, a)


@pytest.mark.parametrize("layout", ["C", "F", "transposed", "strided", "reversed"])
def test_many_pairs_in_every_layout(layout, tmp_path):
    rng = np.random.default_rng(17)
    ids = rng.integers(0, 2**40, size=5000, dtype=np.uint64)
    x_a = tiles((300, 420), (2, 7), ids, shear=1)
    x_b = tiles((300, 420), (5, 2), ids[::-1], offset=(3, 0))
    a, b = LAYOUTS[layout](x_a, tmp_path), LAYOUTS[layout](x_b, tmp_path)
    want = overlap(np.ascontiguousarray(a), np.ascontiguousarray(b))
    assert len(want) > 3000
    assert_matches_reference(want, a, b)
    for threads in (1, 3):
        assert_same_overlap(overlap(a, b, threads=threads), want)


def test_kernel_direct_call_on_a_large_table():
    """Thousands of pairs (the prefetching path of a large table), called on the
    compiled kernel directly, with one and two threads."""
    rng = np.random.default_rng(18)
    ids = rng.integers(0, 2**31, size=5000, dtype=np.uint64).astype(np.uint32)
    a = tiles((300, 420), (2, 7), ids, shear=1).ravel()
    b = tiles((300, 420), (5, 2), ids[::-1], offset=(3, 0)).ravel()
    want = overlap(a, b)
    assert len(want) > 3000
    for threads in (1, 2):
        raw = _core_call(dtype="u32", a=[a], b=[b], frame_len=a.size, threads=threads)
        np.testing.assert_array_equal(raw.pairs_a, want.pairs_a)
        np.testing.assert_array_equal(raw.pairs_b, want.pairs_b)
        np.testing.assert_array_equal(raw.intersections, want.intersections)


# ------------------------------------------------------------------------------ real data

# the CDnet highway ground truth of frames 470-1700, bundled with the demo
HIGHWAY = Path(__file__).resolve().parents[2] / "data" / "highway"


def _ground_truth(t):
    image = pytest.importorskip("PIL.Image")
    path = HIGHWAY / "groundtruth" / f"gt{t:06d}.png"
    with image.open(path) as im:
        assert im.mode in ("P", "L")
        # palette images: the palette indices are the labels
        return np.asarray(im)


def test_real_frames_of_the_highway_sequence():
    a, b = _ground_truth(800), _ground_truth(801)
    assert a.shape == b.shape == (240, 320) and a.dtype == np.uint8
    ov = overlap(a, b)
    assert_matches_reference(ov, a, b)
    assert ov.n_pixels == a.size and len(ov.labels_a) >= 2
    # unknown-motion pixels (170) left out on both sides, shadows (50) out of A only, and
    # only the lower part of the frame (the road near the camera) counted
    ignore_a, ignore_b = [50, 170], [170]
    road = np.zeros(a.shape, bool)
    road[100:] = True
    for threads in (1, 2):
        ov = overlap(a, b, ignore_a=ignore_a, ignore_b=ignore_b, mask=road, threads=threads)
        assert_matches_reference(ov, a, b, ignore_a, ignore_b, road)
        assert 0 < ov.n_pixels < road.sum()
    # a stack of consecutive frames, frame t against t + 1, as uint16 and as stream
    frames = np.stack([_ground_truth(t) for t in range(800, 806)])
    fo = overlap_frames(frames[:-1], frames[1:], ignore_a=170)
    assert_frames_match_reference(fo, frames[:-1], frames[1:], 170)
    wide = overlap_frames(frames[:-1].astype(np.uint16), list(frames[1:]), ignore_a=170)
    for key in FRAME_COLUMNS:
        np.testing.assert_array_equal(getattr(wide, key), getattr(fo, key), err_msg=key)


def test_unaligned_arrays_give_the_same_table():
    """Labels viewed from an odd byte offset (as arrays unpickled from a network
    buffer can be) are counted like their aligned copies."""
    raw = np.zeros(8 * 40 + 1, np.uint8)
    a = raw[1:].view(np.uint64).reshape(4, 10)
    a[:] = np.arange(40).reshape(4, 10) % 7
    assert not a.flags.aligned
    b = (a.copy() * 3) % 5
    want = reference_overlap(a.copy(), b)
    got = overlap(a, b)
    np.testing.assert_array_equal(got.pairs_a, want["pairs_a"])
    np.testing.assert_array_equal(got.pairs_b, want["pairs_b"])
    np.testing.assert_array_equal(got.intersections, want["intersections"])
    frames = overlap_frames(a[None], b[None])
    np.testing.assert_array_equal(frames.intersections, want["intersections"])


# ------------------------------------------------------------ issue 10: edges of the input


def refilled(frames):
    """A reader that refills one buffer for every frame, as video decoders do."""
    frames = list(frames)
    buffer = np.empty_like(frames[0])
    for f in frames:
        buffer[...] = f
        yield buffer


@pytest.mark.parametrize("shape", [(2, 2), (7, 9), (130, 140)], ids=["tiny", "small", "large"])
def test_a_reader_that_refills_one_buffer_gets_every_frame(shape):
    # Frames held until the window filled were all read as the last one.
    rng = np.random.default_rng(40)
    a = piecewise(rng, (5,) + shape, [0, 1, 2, 3, 999], run=4, dtype=np.uint16)
    b = piecewise(rng, (5,) + shape, [0, 5, 6, 65535], run=6, dtype=np.uint16)
    masks = rng.random((5,) + shape) < 0.75
    want = overlap_frames(a, b, mask=masks)
    assert_same_frames(overlap_frames(refilled(a), refilled(b), mask=masks), want)
    assert_same_frames(overlap_frames(refilled(a), list(b), mask=refilled(masks)), want)
    assert_same_frames(overlap_frames(a, b, mask=refilled(masks)), want)
    # the case of the issue
    frames = [np.full((2, 2), t, np.uint16) for t in range(3)]
    fo = overlap_frames(refilled(frames), refilled(frames))
    assert [f.labels_a.tolist() for f in fo] == [[0], [1], [2]]


def test_consistency_of_a_reader_that_refills_one_buffer():
    # consistency() streams its frames through overlap_frames, so it is covered there
    from segconsist import consistency

    rng = np.random.default_rng(41)
    a = piecewise(rng, (4, 6, 8), [0, 1, 2, 3], run=5, dtype=np.uint16)
    b = piecewise(rng, (4, 6, 8), [0, 5, 6], run=7, dtype=np.uint16)
    want = consistency(a, b).table
    got = consistency(refilled(a), refilled(b)).table
    assert got.equals(want)


def bool_view(values):
    """uint8 bytes viewed as bool: True that is not 1."""
    return np.asarray(values, np.uint8).view(np.bool_)


def test_bool_arrays_whose_bytes_are_not_0_or_1():
    rng = np.random.default_rng(42)
    raw = rng.integers(0, 4, (3, 5, 6)).astype(np.uint8)
    a, clean = bool_view(raw), raw != 0
    b = rng.integers(0, 3, (3, 5, 6)).astype(np.int16)
    mask_raw = rng.integers(0, 3, (5, 6)).astype(np.uint8)
    mask, clean_mask = bool_view(mask_raw), mask_raw != 0
    for t in range(3):
        got = overlap(a[t], b[t], mask=mask)
        assert_matches_reference(got, clean[t], b[t], mask=clean_mask)
        assert got.labels_a.tolist() in ([False, True], [True], [False])
        assert_same_overlap(got, overlap(clean[t], b[t], mask=clean_mask))
        assert_same_overlap(overlap(b[t], a[t]), overlap(b[t], clean[t]))
    want = overlap_frames(clean, b, mask=clean_mask)
    assert_same_frames(overlap_frames(a, b, mask=mask), want)
    assert_same_frames(overlap_frames(list(a), list(b), mask=mask), want)
    masks = bool_view(rng.integers(0, 3, (3, 5, 6)))
    assert_same_frames(
        overlap_frames(a, b, mask=masks), overlap_frames(clean, b, mask=masks.view(np.uint8) != 0)
    )
    assert_same_frames(
        overlap_frames(list(a), list(b), mask=list(masks)),
        overlap_frames(clean, b, mask=masks.view(np.uint8) != 0),
    )


@pytest.mark.slow
def test_many_small_views_of_one_array_reach_the_kernel_as_one_array(monkeypatch):
    # 40,000 2x2 views took 5.8 s: each view was a separate array for the kernel, whose
    # borrow bookkeeping compares every view of one base with every other. Small frames
    # now reach it gathered; the answer is the same.
    rng = np.random.default_rng(43)
    stack = rng.integers(0, 3, (3000, 2, 2)).astype(np.uint16)
    masks = rng.random((3000, 2, 2)) < 0.7
    calls = []
    count = overlap_module._count

    def spy(*args):
        calls.append((len(args[1]), len(args[2]), None if args[5] is None else len(args[5])))
        return count(*args)

    monkeypatch.setattr(overlap_module, "_count", spy)
    want = overlap_frames(stack, stack[::-1], mask=masks)
    for mask in (masks, list(masks), masks[0]):
        calls.clear()
        got = overlap_frames(list(stack), list(stack[::-1]), mask=mask)
        assert calls == [(1, 1, 1)]
        if mask is masks:
            assert_same_frames(got, want)
        else:
            assert_frames_match_reference(
                got, stack, stack[::-1], masks=mask if isinstance(mask, list) else [mask] * 3000
            )


def test_single_image_errors_speak_of_the_image():
    a = np.zeros((2, 3), np.int32)
    cases = [
        ((a, np.zeros((2, 4), np.int32)), {}, ValueError),
        ((np.zeros((2, 3), object), a), {}, TypeError),
        ((a, np.zeros((2, 3), np.float32)), {}, TypeError),
        ((a, np.int32(4)), {}, ValueError),
        ((a, a), {"mask": np.ones((3, 2), bool)}, ValueError),
        ((a, a), {"mask": np.ones((2, 3), np.uint8)}, TypeError),
    ]
    for args, kwargs, error in cases:
        with pytest.raises(error) as info:
            overlap(*args, **kwargs)
        message = str(info.value)
        assert "frame" not in message and "[0]" not in message, message
    with pytest.raises(TypeError, match=r"^a has dtype object"):
        overlap(np.zeros((2, 3), object), a)
    with pytest.raises(ValueError, match=r"^shapes differ: a has shape \(2, 3\)"):
        overlap(a, np.zeros((2, 4), np.int32))
    # frames still name the frame
    with pytest.raises(TypeError, match=r"a\[1\] has dtype object"):
        overlap_frames([a, np.zeros((2, 3), object)], [a, a])


def test_ignore_values_as_numpy_arrays():
    a = np.arange(6).reshape(2, 3)
    for ignore in (np.array(0), np.array([0]), np.array([[0, 5]]), np.array(0, np.uint8)):
        got = overlap(a, a, ignore_a=ignore, ignore_b=ignore)
        assert_matches_reference(
            got, a, a, ignore.reshape(-1).tolist(), ignore.reshape(-1).tolist()
        )
        assert 0 not in got.labels_a
    with pytest.raises(TypeError, match="ignore_a.*float64"):
        overlap(a, a, ignore_a=np.array(0.0))
    with pytest.raises(TypeError, match="ignore_b.*float64"):
        overlap_frames(a[None], a[None], ignore_b=np.array([1.5]))


def test_masked_arrays_are_refused_not_read_without_their_mask():
    data = np.arange(6).reshape(2, 3) % 4
    hidden = np.ma.masked_array(data, mask=[[1, 0, 0], [0, 0, 1]])
    mask = np.ma.masked_array(np.ones((2, 3), bool), mask=[[1, 0, 0], [0, 0, 0]])
    for call in (
        lambda: overlap(hidden, data),
        lambda: overlap(data, hidden),
        lambda: overlap(data, data, mask=mask),
        lambda: overlap_frames(hidden[None], data[None]),
        lambda: overlap_frames([hidden], [data]),
        lambda: overlap_frames(iter([data]), iter([data]), mask=iter([mask])),
        lambda: overlap_frames(data[None], data[None], mask=mask),
        lambda: overlap_frames(data[None], data[None], mask=[mask]),
    ):
        with pytest.raises(TypeError, match="numpy.ma masked array"):
            call()
    # a masked array that hides nothing is its data
    nothing_hidden = np.ma.masked_array(data)
    assert_same_overlap(overlap(nothing_hidden, data), overlap(data, data))


# -------------------------------------------- hypothesis: layouts, sources and bool bytes


def garbled_bools(byte, x):
    """Bool `x` with `byte` (not 0/1) where True: a uint8 buffer viewed as bool."""
    return np.where(x, np.uint8(byte), np.uint8(0)).view(np.bool_)


# layouts that keep the shape (memory-mapping needs a folder, F covers the transposes)
HYPOTHESIS_LAYOUTS = [
    k for k in LAYOUTS if k not in ("memory-mapped", "transposed", "swapped-axes")
] + ["unaligned"]


def _layout(x, kind):
    if kind in ("strided", "reversed", "broadcast") and x.ndim < 2:
        kind = "C"
    if kind == "unaligned":
        raw = np.zeros(x.nbytes + 1, np.uint8)
        y = raw[1:].view(x.dtype).reshape(x.shape)
        y[...] = x
        return y
    return LAYOUTS[kind](x, None)


HYPOTHESIS_SOURCES = {
    "stack": lambda x: x,
    "list": list,
    "generator": lambda x: (f for f in x),
    "refilled": lambda x: refilled(x) if len(x) else iter(()),
    "array-like": ArrayLike,
}


@pytest.mark.parametrize("strategy", STRATEGIES)
@FAST
@given_frame_stacks(
    n_frames=st.integers(0, 4),
    layouts=st.tuples(*[st.sampled_from(HYPOTHESIS_LAYOUTS)] * 3),
    sources=st.tuples(*[st.sampled_from(list(HYPOTHESIS_SOURCES))] * 3),
    mask_kind=st.sampled_from([None, "shared", "per-frame"]),
    garble=st.integers(0, 255),
)
@pytest.mark.slow
def test_layouts_and_sources_match_reference(
    data,
    dtype,
    n_frames,
    frame_shape,
    stretch,
    layouts,
    sources,
    mask_kind,
    garble,
    threads,
    strategy,
):
    overlap, overlap_frames = forced(strategy)
    coarse = (n_frames,) + frame_shape
    a, b, ignore_a, ignore_b = draw_stacks(data, dtype, coarse, stretch)
    masks = None
    if mask_kind == "shared":
        masks = data.draw(bool_image(frame_shape, stretch), label="mask")
    elif mask_kind == "per-frame":
        masks = data.draw(bool_image(coarse, stretch), label="masks")
    # bool frames and masks whose True bytes are not 1 (a uint8 buffer viewed as bool),
    # then the values in the chosen layouts
    given_a = garbled_bools(garble, a) if dtype == np.bool_ and garble > 1 else a
    given_m = masks if masks is None or garble < 2 else garbled_bools(garble, masks)
    a, given_a, b = _layout(a, layouts[0]), _layout(given_a, layouts[0]), _layout(b, layouts[1])
    if masks is not None:
        masks, given_m = _layout(masks, layouts[2]), _layout(given_m, layouts[2])
    want_masks = None if masks is None else ([masks] * len(a) if masks.ndim < a.ndim else masks)
    src = HYPOTHESIS_SOURCES
    mask_arg = given_m
    if given_m is not None and given_m.ndim == a.ndim:
        mask_arg = src[sources[2]](given_m)
    fo = overlap_frames(
        src[sources[0]](given_a),
        src[sources[1]](b),
        ignore_a=ignore_a,
        ignore_b=ignore_b,
        mask=mask_arg,
        threads=threads,
    )
    # the reference in native byte order (np.isin fails on big-endian uint64)
    a, b = (x.astype(native(x.dtype)) for x in (a, b))
    assert_frames_match_reference(
        fo, a, b, ignore_a, ignore_b, None if want_masks is None else list(want_masks)
    )


# ------------------------------------------------------------------------------ strategies


def _noise(rng, shape, labels, dtype):
    return rng.integers(0, labels, size=shape, dtype=np.uint64).astype(dtype)


@pytest.mark.parametrize("strategy", ["runs", "dense", "sort"])
def test_a_forced_strategy_is_the_one_that_ran(strategy):
    rng = np.random.default_rng(30)
    a = piecewise(rng, (200, 300), [0, 5, 70000], run=20, dtype=np.uint32)
    b = piecewise(rng, (200, 300), [1, 2, 3], run=7, dtype=np.uint32)
    ov = overlap(a, b, strategy=strategy)
    assert ov.strategy == strategy
    assert_matches_reference(ov, a, b)
    fo = overlap_frames(np.stack([a, b]), np.stack([b, a]), strategy=strategy, threads=2)
    assert fo.strategies == (strategy, strategy)
    assert [fo[t].strategy for t in range(2)] == [strategy, strategy]
    assert_same_overlap(fo[0], ov)


def test_auto_picks_by_the_look_of_each_frame():
    """Small label ranges count densely, noise over wide ranges is sorted, long runs of wide
    ids are hashed by runs; each frame of one call gets its own."""
    rng = np.random.default_rng(31)
    dense = _noise(rng, (256, 256), 256, np.uint32)
    wide = _noise(rng, (256, 256), 2**32 - 1, np.uint32)
    long_runs = piecewise(rng, (256, 256), rng.integers(0, 2**32, 50), run=400, dtype=np.uint32)
    frames = [dense, wide, long_runs]
    fo = overlap_frames(frames, [f[::-1].copy() for f in frames])
    assert fo.strategies == ("dense", "sort", "runs")
    assert_frames_match_reference(fo, frames, [f[::-1] for f in frames])
    assert overlap(dense, wide).strategy in ("runs", "dense", "sort")


@pytest.mark.parametrize("labels", [256, 65536, 2**32 - 1])
@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.slow
def test_noise_of_every_cardinality_under_every_strategy(labels, strategy):
    rng = np.random.default_rng(labels % 1000)
    a = _noise(rng, (300, 400), labels, np.uint32)
    b = _noise(rng, (300, 400), labels, np.uint32)
    mask = rng.random(a.shape) < 0.9
    for threads in (1, 2):
        assert_matches_reference(overlap(a, b, threads=threads, strategy=strategy), a, b)
        ov = overlap(a, b, mask=mask, ignore_a=[int(a[0, 0])], threads=threads, strategy=strategy)
        assert_matches_reference(ov, a, b, [int(a[0, 0])], (), mask)


def test_tables_not_counted_here_say_no_strategy():
    fo = overlap_frames(np.zeros((2, 3, 3), np.uint8), np.zeros((2, 3, 3), np.uint8))
    assert len(fo.strategies) == 2
    joined = FrameOverlaps.concatenate(
        [fo, FrameOverlaps(*(getattr(fo, name) for name in FRAME_COLUMNS))]
    )
    assert joined.strategies == fo.strategies + (None, None)
    assert joined[3].strategy is None


@pytest.mark.parametrize("bad", ["hash", "", "AUTO"])
def test_unknown_strategies_are_value_errors(bad):
    a = np.zeros((4, 4), np.uint16)
    with pytest.raises(ValueError, match="strategy must be one of"):
        overlap(a, a, strategy=bad)
    with pytest.raises(ValueError, match="strategy must be one of"):
        overlap_frames(a[None], a[None], strategy=bad)
    with pytest.raises(TypeError, match="strategy must be a str"):
        overlap(a, a, strategy=None)
