"""segconsist.dask: the same tables and the same consistency table as in memory, bit for bit,
however the arrays are chunked, on the threaded scheduler and on a real LocalCluster."""

from __future__ import annotations

import functools
import subprocess
import sys

import numpy as np
import pytest

da = pytest.importorskip("dask.array")

import segconsist
import segconsist.dask as sd

FRAME_COLUMNS = (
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
)
IMAGE_COLUMNS = (
    "pairs_a",
    "pairs_b",
    "intersections",
    "index_a",
    "index_b",
    "labels_a",
    "areas_a",
    "labels_b",
    "areas_b",
)


def assert_same(got, expected, columns):
    assert type(got) is type(expected)
    for name in columns:
        left, right = getattr(got, name), getattr(expected, name)
        assert isinstance(left, np.ndarray), name
        assert left.dtype == right.dtype, f"{name}: {left.dtype} != {right.dtype}"
        np.testing.assert_array_equal(left, right, err_msg=name)
    if isinstance(expected, segconsist.FrameOverlaps):
        assert len(got) == len(expected)
        for t in range(len(expected)):
            assert_same(got[t], expected[t], IMAGE_COLUMNS)
    else:
        assert got.n_pixels == expected.n_pixels


def blocky(rng, shape, n_labels, cell=(1, 3, 4), dtype=np.uint16):
    """Piecewise-constant labels: a coarse random grid blown up by ``cell`` (objects, not noise)."""
    coarse = rng.integers(0, n_labels, [-(-s // c) for s, c in zip(shape, cell)])
    for axis, c in enumerate(cell):
        coarse = coarse.repeat(c, axis=axis)
    return coarse[tuple(slice(0, s) for s in shape)].astype(dtype)


@pytest.fixture(scope="module")
def stacks():
    rng = np.random.default_rng(1)
    a = blocky(rng, (7, 23, 31), 6)
    b = blocky(rng, (7, 23, 31), 9, cell=(1, 2, 5))
    return a, b


# ----------------------------------------------------------------------------- frame stacks


@pytest.mark.parametrize(
    "chunks_a, chunks_b",
    [
        ((1, 23, 31), (1, 23, 31)),  # over frames
        ((3, 23, 31), (3, 23, 31)),
        ((7, 5, 8), (7, 5, 8)),  # over space
        ((2, 6, 7), (2, 6, 7)),  # both
        ((1, 1, 31), (1, 1, 31)),  # one row per block
        ((3, 10, 9), (2, 23, 4)),  # A and B chunked differently
        ((7, 23, 31), (1, 4, 4)),
    ],
)
def test_overlap_frames_equals_in_memory(stacks, chunks_a, chunks_b):
    a, b = stacks
    got = sd.overlap_frames(da.from_array(a, chunks=chunks_a), da.from_array(b, chunks=chunks_b))
    assert_same(got, segconsist.overlap_frames(a, b), FRAME_COLUMNS)


@pytest.mark.parametrize("split_every", [2, 3, {1: 2, 2: 5}, 64])
@pytest.mark.slow
def test_any_tree_fan_in_gives_the_same_tables(stacks, split_every):
    a, b = stacks
    got = sd.overlap_frames(da.from_array(a, chunks=(2, 3, 4)), b, split_every=split_every)
    assert_same(got, segconsist.overlap_frames(a, b), FRAME_COLUMNS)


@pytest.mark.parametrize("per_frame", [False, True])
def test_masks(stacks, per_frame):
    a, b = stacks
    rng = np.random.default_rng(2)
    mask = rng.random(a.shape if per_frame else a.shape[1:]) < 0.7
    mask_chunks = (2, 11, 5) if per_frame else (4, 13)
    got = sd.overlap_frames(
        da.from_array(a, chunks=(3, 7, 10)),
        da.from_array(b, chunks=(2, 23, 6)),
        mask=da.from_array(mask, chunks=mask_chunks),
    )
    assert_same(got, segconsist.overlap_frames(a, b, mask=mask), FRAME_COLUMNS)


def test_ignores_and_everything_ignored(stacks):
    a, b = stacks
    chunked = da.from_array(a, chunks=(2, 8, 8))
    for ignore_a, ignore_b in [(0, ()), ((1, 2), 3), ((), (0, 1, 2, 70000))]:
        got = sd.overlap_frames(chunked, b, ignore_a=ignore_a, ignore_b=ignore_b)
        expected = segconsist.overlap_frames(a, b, ignore_a=ignore_a, ignore_b=ignore_b)
        assert_same(got, expected, FRAME_COLUMNS)
    everything = tuple(range(6))
    got = sd.overlap_frames(chunked, b, ignore_a=everything)
    assert_same(got, segconsist.overlap_frames(a, b, ignore_a=everything), FRAME_COLUMNS)
    assert len(got.intersections) == 0 and len(got) == a.shape[0]


def test_40_bit_ids_stay_sparse():
    # ids up to 2**40 on both sides (and 2**63 - 1): any dense table of them would need TiB
    rng = np.random.default_rng(3)
    ids_a = rng.integers(1, 1 << 40, 40, dtype=np.uint64)
    ids_b = np.append(rng.integers(1, 1 << 40, 59, dtype=np.uint64), np.uint64(2**63 - 1))
    a = ids_a[blocky(rng, (5, 24, 40), 40, cell=(1, 5, 6), dtype=np.intp)]
    b = ids_b[blocky(rng, (5, 24, 40), 60, cell=(1, 4, 7), dtype=np.intp)]
    got = sd.overlap_frames(
        da.from_array(a, chunks=(2, 7, 9)), da.from_array(b, chunks=(5, 24, 13))
    )
    assert_same(got, segconsist.overlap_frames(a, b), FRAME_COLUMNS)
    assert got.pairs_a.dtype == np.uint64


@pytest.mark.parametrize(
    "dtype_a, dtype_b",
    [
        (np.bool_, np.bool_),
        (np.int8, np.uint8),
        (np.int64, np.int16),
        (np.uint32, np.uint32),
        (">u2", ">i4"),  # big-endian stays as in memory
    ],
)
def test_label_dtypes(dtype_a, dtype_b):
    rng = np.random.default_rng(4)
    a = blocky(rng, (4, 12, 13), 2 if dtype_a == np.bool_ else 5, dtype=np.int64)
    b = blocky(rng, (4, 12, 13), 2 if dtype_b == np.bool_ else 5, cell=(1, 2, 2), dtype=np.int64)
    if np.dtype(dtype_a).kind == "i":
        a = a - 2
    a, b = a.astype(dtype_a), b.astype(dtype_b)
    chunked_a, chunked_b = da.from_array(a, chunks=(3, 5, 6)), da.from_array(b, chunks=(2, 12, 4))
    assert_same(
        sd.overlap_frames(chunked_a, chunked_b), segconsist.overlap_frames(a, b), FRAME_COLUMNS
    )
    assert_same(
        sd.overlap(chunked_a[1], chunked_b[1]), segconsist.overlap(a[1], b[1]), IMAGE_COLUMNS
    )


def test_numpy_and_zarr_inputs_are_wrapped(stacks, tmp_path):
    zarr = pytest.importorskip("zarr")
    a, b = stacks
    store_a = zarr.create_array(
        str(tmp_path / "a.zarr"), shape=a.shape, dtype=a.dtype, chunks=(2, 8, 8)
    )
    store_a[...] = a
    store_b = zarr.create_array(
        str(tmp_path / "b.zarr"), shape=b.shape, dtype=b.dtype, chunks=(3, 23, 5)
    )
    store_b[...] = b
    expected = segconsist.overlap_frames(a, b)
    assert_same(sd.overlap_frames(a, b), expected, FRAME_COLUMNS)
    assert_same(sd.overlap_frames(store_a, store_b), expected, FRAME_COLUMNS)
    assert_same(
        sd.overlap_frames(str(tmp_path / "a.zarr"), da.from_zarr(store_b)), expected, FRAME_COLUMNS
    )


def test_empty_stacks():
    for shape in [(0, 4, 5), (3, 0, 5)]:
        a = np.zeros(shape, np.uint8)
        assert_same(
            sd.overlap_frames(da.from_array(a), a), segconsist.overlap_frames(a, a), FRAME_COLUMNS
        )


# ------------------------------------------------------------------------------ one image


@pytest.mark.parametrize("chunks", [(64, 64, 64), (5, 7, 6), (3, 16, 9), (2, 19, 4)])
def test_volume_chunked_in_every_axis(chunks):
    rng = np.random.default_rng(5)
    ids = rng.integers(0, 1 << 40, 300, dtype=np.uint64)
    a = ids[blocky(rng, (17, 19, 23), 300, cell=(3, 4, 4), dtype=np.intp)]
    b = ids[blocky(rng, (17, 19, 23), 300, cell=(2, 5, 3), dtype=np.intp)]
    mask = rng.random(a.shape) < 0.9
    chunked = da.from_array(a, chunks=chunks)
    assert_same(sd.overlap(chunked, b), segconsist.overlap(a, b), IMAGE_COLUMNS)
    expected = segconsist.overlap(a, b, mask=mask, ignore_a=int(ids[0]), ignore_b=int(ids[1]))
    got = sd.overlap(
        chunked,
        da.from_array(b, chunks=(9, 4, 23)),
        mask=mask,
        ignore_a=int(ids[0]),
        ignore_b=int(ids[1]),
    )
    assert_same(got, expected, IMAGE_COLUMNS)


def test_one_dimensional_and_four_dimensional_images():
    rng = np.random.default_rng(6)
    line_a, line_b = rng.integers(0, 4, 50), rng.integers(0, 3, 50)
    assert_same(
        sd.overlap(da.from_array(line_a, chunks=7), line_b),
        segconsist.overlap(line_a, line_b),
        IMAGE_COLUMNS,
    )
    a = blocky(rng, (3, 6, 7, 8), 5, cell=(1, 2, 3, 2))
    b = blocky(rng, (3, 6, 7, 8), 5, cell=(1, 3, 2, 4))
    assert_same(
        sd.overlap_frames(da.from_array(a, chunks=(2, 3, 4, 5)), b),
        segconsist.overlap_frames(a, b),
        FRAME_COLUMNS,
    )


def test_schedulers_by_name(stacks):
    a, b = stacks
    expected = segconsist.overlap_frames(a, b)
    chunked = da.from_array(a, chunks=(2, 8, 8))
    for scheduler in ("threads", "synchronous"):
        assert_same(sd.overlap_frames(chunked, b, scheduler=scheduler), expected, FRAME_COLUMNS)


# ----------------------------------------------------------------------------- bad input


def test_bad_input_raises_clearly(stacks):
    a, b = stacks
    with pytest.raises(ValueError, match=r"shapes differ.*\(7, 23, 31\).*\(7, 23, 30\)"):
        sd.overlap_frames(a, b[:, :, :30])
    with pytest.raises(TypeError, match="float"):
        sd.overlap_frames(a.astype(np.float32), b)
    with pytest.raises(TypeError, match="bool"):
        sd.overlap_frames(a, b, mask=np.ones(a.shape[1:], np.uint8))
    with pytest.raises(ValueError, match="mask has shape"):
        sd.overlap_frames(a, b, mask=np.ones((4, 4), bool))
    with pytest.raises(ValueError, match="at least one dimension"):
        sd.overlap_frames(a[0, 0], b[0, 0])
    with pytest.raises(ValueError, match="0-d"):
        sd.overlap(np.int64(3), np.int64(3))
    with pytest.raises(TypeError, match="ignore_a"):
        sd.overlap_frames(a, b, ignore_a=[1.5])
    with pytest.raises(TypeError, match="background_a"):
        sd.consistency(a, b, background_a="zero")
    with pytest.raises(TypeError, match="not both"):
        sd.overlap_frames(a, b, scheduler="threads", client=object())


@pytest.mark.slow
def test_import_error_names_the_extra():
    code = (
        "import sys; sys.modules['dask'] = None\n"
        "try:\n import segconsist.dask\nexcept ImportError as e:\n print(e)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "segconsist[dask]" in out.stdout


# ---------------------------------------------------------------------------- consistency


pd = pytest.importorskip("pandas")


def objects_and_segments(rng, n_frames=6, shape=(30, 40)):
    """A: a few rectangles moving on background 0; B: their segments cut in two, a background."""
    a = np.zeros((n_frames, *shape), np.uint16)
    b = np.ones((n_frames, *shape), np.uint16)
    b[:, :2] = 0  # unlabeled border rows
    starts = rng.integers(0, 20, (4, 2))
    for t in range(n_frames):
        for k, (y, x) in enumerate(starts):
            y, x = y + t, (x + 2 * t) % 34
            a[t, y : y + 8, x : x + 6] = k + 1
            b[t, y + 1 : y + 9, x : x + 3] = 10 + 2 * k
            b[t, y + 1 : y + 9, x + 3 : x + 7] = 11 + 2 * k
    return a, b


@pytest.mark.parametrize("mask_kind", [None, "shared", "per_frame"])
@pytest.mark.parametrize("chunks", [(1, 30, 40), (2, 9, 11), (6, 4, 40)])
def test_consistency_table_equals_in_memory(mask_kind, chunks):
    rng = np.random.default_rng(7)
    a, b = objects_and_segments(rng)
    mask = None
    if mask_kind == "shared":
        mask = np.ones(a.shape[1:], bool)
        mask[20:, 25:] = False
    elif mask_kind == "per_frame":
        mask = np.ones(a.shape, bool)
        for t in range(a.shape[0]):
            mask[t, : 2 + t, 10:] = False
    options = {"background_b": 0, "ignore_b": (), "frame_numbers": np.arange(300, 306)}
    expected = segconsist.consistency(a, b, mask=mask, **options)
    got = sd.consistency(
        da.from_array(a, chunks=chunks), da.from_array(b, chunks=(3, 30, 7)), mask=mask, **options
    )
    pd.testing.assert_frame_equal(got.table, expected.table)
    assert got.frame_shape == expected.frame_shape
    assert expected.table["touches_border"].any() and not expected.table["touches_border"].all()
    pd.testing.assert_frame_equal(got.symmetric(), expected.symmetric())


def test_consistency_with_ignores_and_backgrounds():
    rng = np.random.default_rng(8)
    a, b = objects_and_segments(rng)
    options = {"background_a": 2, "background_b": 1, "ignore_a": 0, "ignore_b": (10, 13)}
    expected = segconsist.consistency(a, b, **options)
    got = sd.consistency(da.from_array(a, chunks=(4, 7, 13)), b, **options)
    pd.testing.assert_frame_equal(got.table, expected.table)


# ------------------------------------------------------------------ frame sources (CLI)


def test_overlaps_from_sources_on_threads(tmp_path):
    rng = np.random.default_rng(9)
    a, b = objects_and_segments(rng, n_frames=9)
    np.save(tmp_path / "a.npy", a)
    np.save(tmp_path / "b.npy", b)
    mask = np.ones(a.shape[1:], bool)
    mask[:5, :5] = False
    numbers = [2, 3, 4, 5, 6, 7, 8]  # frames 0 and 1 left out, as pair_frames may do
    result = sd.overlaps_from_sources(
        str(tmp_path / "a.npy"),
        str(tmp_path / "b.npy"),
        numbers,
        ignore_b=0,
        mask=mask,
        frames_per_task=3,
    )
    assert_same(
        result.frame_overlaps,
        segconsist.overlap_frames(a[2:], b[2:], ignore_b=0, mask=mask),
        FRAME_COLUMNS,
    )
    assert result.frame_shape == a.shape[1:]
    assert len(result.border_labels) == len(numbers)
    for labels, frame in zip(result.border_labels, a[2:]):
        np.testing.assert_array_equal(labels, segconsist.border_labels(frame, mask=mask))
    got = segconsist.consistency_from_overlaps(
        result.frame_overlaps,
        frame_numbers=numbers,
        frame_shape=result.frame_shape,
        border_touch=result.border_labels,
    )
    expected = segconsist.consistency(a[2:], b[2:], ignore_b=0, mask=mask, frame_numbers=numbers)
    pd.testing.assert_frame_equal(got.table, expected.table)
    # open sources work too, on threads
    opened = [segconsist.io.open_frames(str(tmp_path / name)) for name in ("a.npy", "b.npy")]
    again = sd.overlaps_from_sources(*opened, numbers, ignore_b=0, mask=mask, workers=2)
    assert_same(again.frame_overlaps, result.frame_overlaps, FRAME_COLUMNS)


# ------------------------------------------------------------- a real distributed cluster


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    # not the default client: the other tests keep the threaded scheduler
    client = distributed.Client(cluster, set_as_default=False)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def zarr_stores(tmp_path_factory):
    zarr = pytest.importorskip("zarr")
    folder = tmp_path_factory.mktemp("zarr")
    rng = np.random.default_rng(10)
    ids = rng.integers(1, 1 << 40, 400, dtype=np.uint64)
    volume_a = ids[blocky(rng, (24, 40, 36), 400, cell=(3, 5, 4), dtype=np.intp)]
    volume_b = ids[blocky(rng, (24, 40, 36), 400, cell=(4, 4, 6), dtype=np.intp)]
    frames_a, frames_b = objects_and_segments(rng, n_frames=12)
    arrays = {
        "volume_a": (volume_a, (8, 16, 12)),
        "volume_b": (volume_b, (12, 40, 9)),
        "frames_a": (frames_a, (3, 15, 40)),
        "frames_b": (frames_b, (4, 30, 20)),
    }
    paths = {}
    for name, (array, chunks) in arrays.items():
        paths[name] = str(folder / f"{name}.zarr")
        store = zarr.create_array(paths[name], shape=array.shape, dtype=array.dtype, chunks=chunks)
        store[...] = array
    return paths, {name: array for name, (array, _) in arrays.items()}


@pytest.mark.slow
def test_local_cluster_volume_from_zarr(client, zarr_stores):
    paths, arrays = zarr_stores
    a, b = da.from_zarr(paths["volume_a"]), da.from_zarr(paths["volume_b"])
    got = sd.overlap(a, b, client=client)
    assert_same(got, segconsist.overlap(arrays["volume_a"], arrays["volume_b"]), IMAGE_COLUMNS)


@pytest.mark.slow
def test_local_cluster_frames_and_consistency_from_zarr(client, zarr_stores):
    paths, arrays = zarr_stores
    a, b = da.from_zarr(paths["frames_a"]), da.from_zarr(paths["frames_b"])
    mask = np.ones(a.shape[1:], bool)
    mask[25:, :8] = False
    expected = segconsist.overlap_frames(arrays["frames_a"], arrays["frames_b"], mask=mask)
    assert_same(sd.overlap_frames(a, b, mask=mask, scheduler=client), expected, FRAME_COLUMNS)
    got = sd.consistency(a, b, mask=mask, client=client)
    pd.testing.assert_frame_equal(
        got.table, segconsist.consistency(arrays["frames_a"], arrays["frames_b"], mask=mask).table
    )


def test_local_cluster_opens_sources_on_the_workers(client, zarr_stores):
    paths, arrays = zarr_stores
    numbers = list(range(12))
    result = sd.overlaps_from_sources(
        paths["frames_a"], paths["frames_b"], numbers, scheduler=client, frames_per_task=5
    )
    assert_same(
        result.frame_overlaps,
        segconsist.overlap_frames(arrays["frames_a"], arrays["frames_b"]),
        FRAME_COLUMNS,
    )
    source = segconsist.io.open_frames(paths["frames_a"])
    with pytest.raises(TypeError, match="cannot be sent to worker processes"):
        sd.overlaps_from_sources(source, paths["frames_b"], numbers, scheduler=client)


def test_local_cluster_reads_png_folders_by_frame_number(client, tmp_path):
    image = pytest.importorskip("PIL.Image")
    rng = np.random.default_rng(11)
    a, b = objects_and_segments(rng, n_frames=5)
    for name, stack in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        for t, frame in enumerate(stack):
            image.fromarray(frame).save(tmp_path / name / f"frame{100 + t:04d}.png")
    mask = np.ones(a.shape[1:], bool)
    mask[-3:] = False
    numbers = [101, 102, 104]
    result = sd.overlaps_from_sources(
        str(tmp_path / "a"),
        str(tmp_path / "b"),
        numbers,
        open_a={"pattern": "frame*.png"},
        mask=mask,
        scheduler=client,
        frames_per_task=2,
    )
    chosen = [1, 2, 4]
    assert_same(
        result.frame_overlaps,
        segconsist.overlap_frames(a[chosen], b[chosen], mask=mask),
        FRAME_COLUMNS,
    )
    got = segconsist.consistency_from_overlaps(
        result.frame_overlaps,
        frame_numbers=numbers,
        frame_shape=result.frame_shape,
        border_touch=result.border_labels,
    )
    expected = segconsist.consistency(a[chosen], b[chosen], mask=mask, frame_numbers=numbers)
    pd.testing.assert_frame_equal(got.table, expected.table)


@pytest.mark.slow
def test_batches_on_a_cluster_of_its_own_in_order(tmp_path):
    pytest.importorskip("distributed")
    rng = np.random.default_rng(12)
    a, b = objects_and_segments(rng, n_frames=7)
    np.save(tmp_path / "a.npy", a)
    np.save(tmp_path / "b.npy", b)
    objects = functools.partial(np.bitwise_and, 3)  # any per-frame function that pickles
    batches = [[0, 1, 2], [3], [4, 5, 6]]
    parts = list(
        sd.iter_overlaps_from_sources(
            str(tmp_path / "a.npy"),
            str(tmp_path / "b.npy"),
            batches,
            objects_a=objects,
            local=True,
            workers=1,
        )
    )
    assert [part.numbers for part in parts] == batches
    for part, batch in zip(parts, batches):
        expected = segconsist.overlap_frames(a[batch] & 3, b[batch])
        assert_same(part.frame_overlaps, expected, FRAME_COLUMNS)
        for labels, frame in zip(part.border_labels, a[batch] & 3):
            np.testing.assert_array_equal(labels, segconsist.border_labels(frame))


# ------------------------------------------------------------------ the sparse merge itself


@pytest.mark.parametrize("dtype", [np.int8, np.uint16, np.int64, np.uint64])
@pytest.mark.parametrize("n_values", [3, None])
def test_sort_order_is_a_lexsort(dtype, n_values):
    from segconsist.dask import _sort_order

    rng = np.random.default_rng(13)
    info = np.iinfo(dtype)
    extremes = np.array([info.min, info.max, 0, 1], dtype=dtype)

    def column():
        values = rng.integers(info.min, info.max, 300, dtype=dtype, endpoint=True)
        if n_values:  # few distinct values: many ties to break on the next key
            values = rng.choice(values[:n_values], 300)
        values[:40] = rng.choice(extremes, 40)
        return values

    frames = rng.integers(0, 5, 300)
    a, b = column(), column()
    order = _sort_order(frames, a, b)
    rows = [(int(f), int(x), int(y)) for f, x, y in zip(frames, a, b)]
    assert [rows[i] for i in order] == sorted(rows)


def test_hash_collisions_fall_back_to_the_exact_sum(monkeypatch):
    import segconsist.dask as module

    rng = np.random.default_rng(14)
    a = blocky(rng, (3, 20, 20), 5)
    b = blocky(rng, (3, 20, 20), 7, cell=(1, 2, 5))
    expected = segconsist.overlap_frames(a, b)
    # every row hashes alike: only the exact path can tell them apart
    monkeypatch.setattr(module, "_mixed", lambda x: np.zeros_like(x))
    got = sd.overlap_frames(da.from_array(a, chunks=(1, 4, 4)), b, split_every=4)
    assert_same(got, expected, FRAME_COLUMNS)
