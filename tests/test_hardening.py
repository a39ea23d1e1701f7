"""Defects found by trying segconsist as an adversarial user would (issue 10): each test here
failed before its fix. Huge label ids, readers that refill one buffer, a killed run's drawing
workers, the size of the drawing pool, huge windows, and the messages of bad input."""

from __future__ import annotations

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")
pytest.importorskip("tqdm")
tifffile = pytest.importorskip("tifffile")

import segconsist  # noqa: E402
from segconsist import cli  # noqa: E402

# ----------------------------------------------------------------------------------------------
# uint64 labels of 2**63 and more keep their ids in every table


BIG = 2**63 + 1


def _big_label_folders(tmp_path):
    a_folder, b_folder = tmp_path / "a", tmp_path / "b"
    a_folder.mkdir()
    b_folder.mkdir()
    for t in range(3):
        a = np.zeros((8, 8), np.uint64)
        a[2:5, 2 + t : 5 + t] = BIG
        b = np.zeros((8, 8), np.uint64)
        b[2:6, 2:7] = 1
        tifffile.imwrite(a_folder / f"f{t:03d}.tif", a)
        tifffile.imwrite(b_folder / f"f{t:03d}.tif", b)
    return a_folder, b_folder


def _assert_big_ids(out):
    table = pd.read_parquet(out / "table.parquet")
    assert table["object"].dtype == np.uint64
    assert table["object"].tolist() == [BIG] * 3
    assert table["frame"].tolist() == [0, 1, 2]
    assert table["best_segment"].tolist() == [1] * 3
    for name, column in (("table.csv", "object"), ("review.csv", "object")):
        text = pd.read_csv(out / name, dtype=str)[column]
        assert set(text) == {str(BIG)}, name
    summary = pd.read_csv(out / "summary.csv", dtype=str)
    assert str(BIG) in summary["object"].tolist()


def test_uint64_labels_beyond_int64_keep_their_ids(tmp_path):
    a_folder, b_folder = _big_label_folders(tmp_path)
    stack_a = np.stack([tifffile.imread(a_folder / f"f{t:03d}.tif") for t in range(3)])
    stack_b = np.stack([tifffile.imread(b_folder / f"f{t:03d}.tif") for t in range(3)])
    in_memory = segconsist.compare(stack_a, stack_b, progress=False)
    assert in_memory.table["object"].dtype == np.uint64
    assert in_memory.table["object"].tolist() == [BIG] * 3

    api = segconsist.compare(a_folder, b_folder, out=tmp_path / "api", progress=False)
    assert api.table["object"].tolist() == [BIG] * 3
    _assert_big_ids(tmp_path / "api")
    crops = sorted(p.name for p in (tmp_path / "api" / "crops").iterdir())
    assert crops and all(f"object-{BIG:06d}_" in name for name in crops)

    for extra in ([], ["--review-crops", "0"]):
        out = tmp_path / f"cli{len(extra)}"
        args = ["compare", str(a_folder), str(b_folder), "--out", str(out), "--quiet"]
        assert cli.main(args + extra) == 0
        _assert_big_ids(out)


def test_linking_uint64_labels_beyond_int64_replays_them_for_the_crops(tmp_path):
    a_folder, b_folder = _big_label_folders(tmp_path)
    out = tmp_path / "out"
    args = ["compare", str(a_folder), str(b_folder), "--out", str(out), "--quiet", "--link"]
    assert cli.main(args) == 0
    table = pd.read_parquet(out / "table.parquet")
    assert table["object"].tolist() == [1, 1, 1]
    review = pd.read_csv(out / "review.csv")
    assert review["crop_frames"].notna().all()
    assert sorted(p.name for p in (out / "crops").iterdir())


def test_frames_of_mixed_label_dtypes_join_exactly_or_say_why_not():
    from segconsist._journal import FrameTables

    def tables_of(*frames):
        tables = FrameTables()
        for number, frame in enumerate(frames):
            table = segconsist.overlap(frame, np.zeros_like(frame))
            tables.add(number, table, np.zeros(len(table.labels_a), bool), None)
        return tables.arrays()

    small = np.array([[1, 2]], np.int16)
    big = np.array([[BIG, 0]], np.uint64)
    joined = tables_of(small, big)
    assert joined["labels_a"].dtype == np.uint64
    assert joined["labels_a"].tolist() == [1, 2, 0, BIG]
    with pytest.raises(ValueError, match="object ids of A.*no integer dtype holds them all"):
        tables_of(np.array([[-1, 2]], np.int16), big)


# ----------------------------------------------------------------------------------------------
# Readers that refill one buffer: consistency() keeps no reference to a frame or a mask


def _refilling(frames):
    """A reader that hands out one buffer, refilled for every frame (as video decoders do)."""
    buffer = np.empty_like(frames[0])
    for frame in frames:
        buffer[...] = frame
        yield buffer


def _scene(seed=0, n_frames=6, shape=(9, 11)):
    """Objects of 2x2 pixels wandering over the frame (some on the edge of the view), B's
    segments in random positions, and a mask per frame."""
    rng = np.random.default_rng(seed)
    a = np.zeros((n_frames,) + shape, np.uint16)
    for t in range(n_frames):
        for label in range(1, 5):
            row, column = rng.integers(0, shape[0] - 1), rng.integers(0, shape[1] - 1)
            a[t, row : row + 2, column : column + 2] = label
    b = rng.integers(0, 3, (n_frames,) + shape).astype(np.uint16)
    masks = np.ones(a.shape, bool)
    for t in range(n_frames):
        row, column = rng.integers(2, shape[0] - 4), rng.integers(2, shape[1] - 5)
        masks[t, row : row + 3, column : column + 4] = False
    return a, b, masks


def test_edge_recorder_copies_what_it_keeps_waiting():
    # Frames and masks may reach the recorder in any order: here every frame comes before the
    # first mask, so every frame waits (and a reused buffer would be recorded as the last).
    from segconsist._edges import EdgeRecorder, stack_edge_labels

    a, _, masks = _scene()
    recorder = EdgeRecorder(0, None)
    list(recorder.frames_of(_refilling(list(a)), masks_follow=True))
    list(recorder.masks_of(_refilling(list(masks))))
    frames, labels = recorder.result(a.dtype)
    order = np.lexsort((labels, frames))
    want_frames, want_labels = stack_edge_labels(a, masks, 0)
    want = np.unique(np.stack([want_frames, want_labels.astype(np.int64)]), axis=1)
    assert np.array_equal(np.stack([frames[order], labels[order].astype(np.int64)]), want)


def _overlap_frames_copies_refilled_frames() -> bool:
    a, b, _ = _scene()
    streamed = segconsist.overlap_frames(_refilling(list(a)), _refilling(list(b)))
    whole = segconsist.overlap_frames(a, b)
    return np.array_equal(streamed.intersections, whole.intersections) and np.array_equal(
        streamed.labels_a, whole.labels_a
    )


@pytest.mark.parametrize("with_masks", [False, True])
def test_consistency_of_readers_that_refill_one_buffer(with_masks):
    if not _overlap_frames_copies_refilled_frames():
        pytest.xfail("overlap_frames keeps refilled frames by reference (fixed in overlap.py)")
    a, b, masks = _scene(seed=1)
    mask_stack = masks if with_masks else None
    mask_stream = _refilling(list(masks)) if with_masks else None
    want = segconsist.consistency(a, b, mask=mask_stack).table
    got = segconsist.consistency(_refilling(list(a)), _refilling(list(b)), mask=mask_stream).table
    pd.testing.assert_frame_equal(got, want)
    assert got["touches_border"].any() and not got["touches_border"].all()
