"""Frame readers: every format round-trips exactly, pairing is by number, bad input says so."""

from __future__ import annotations

import json
import struct
import threading
import zlib
from pathlib import Path

import numpy as np
import pytest

PIL = pytest.importorskip("PIL")
tifffile = pytest.importorskip("tifffile")
from PIL import Image

from segconsist import objects
from segconsist._frames.decoding import pillow_labels
from segconsist.io import (
    ComponentLinker,
    FrameReadError,
    FrameSource,
    label_components,
    link_components,
    open_frames,
    pair_frames,
    read_pairs,
)

# the CDnet highway ground truth of frames 470-1700, bundled with the demo
GROUND_TRUTH = Path(__file__).resolve().parents[2] / "data" / "highway" / "groundtruth"


def labels(shape=(5, 7), dtype=np.uint16, seed=0, high=None):
    """A deterministic label image using the top of the dtype's range."""
    rng = np.random.default_rng(seed)
    info = np.iinfo(dtype)
    high = info.max if high is None else high
    frame = rng.integers(max(info.min, 0), high, size=shape, endpoint=True).astype(dtype)
    frame.flat[0] = high  # the extreme value is always present
    return frame


def stack(count=4, shape=(5, 7), dtype=np.uint16):
    return np.stack([labels(shape, dtype, seed=index) for index in range(count)])


def png_bytes(pixels: np.ndarray, *, colour: bool = False, bit_depth: int = 16) -> bytes:
    """A grey (or RGB) PNG written by hand, samples big-endian as the format stores them."""
    height, width = pixels.shape[:2]
    if bit_depth == 16:
        rows = [row.astype(">u2").tobytes() for row in pixels]
    else:  # 1, 2 or 4 bits: samples packed from the high bit, rows padded to whole bytes
        rows = []
        for row in pixels:
            bits = "".join(format(int(value), f"0{bit_depth}b") for value in row)
            bits += "0" * (-len(bits) % 8)
            rows.append(int(bits, 2).to_bytes(len(bits) // 8, "big"))
    raw = b"".join(b"\x00" + row for row in rows)  # filter type 0 per row

    def chunk(tag: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data))
            + tag
            + data
            + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
        )

    header = struct.pack(">IIBBBBB", width, height, bit_depth, 2 if colour else 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


def write_folder(folder: Path, frames: dict, *, name="frame{:04d}.png", mode=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for number, frame in frames.items():
        path = folder / name.format(number)
        if path.suffix == ".png":
            image = Image.fromarray(frame) if mode is None else Image.fromarray(frame, mode)
            image.save(path)
        else:
            tifffile.imwrite(path, frame)
    return folder


def assert_source_equals(source: FrameSource, expected: dict):
    assert source.numbers.tolist() == sorted(expected)
    for number, frame in expected.items():
        got = source.read(number)
        assert got.dtype == frame.dtype, (number, got.dtype, frame.dtype)
        assert got.dtype.isnative
        np.testing.assert_array_equal(got, frame)
    assert source.shape == next(iter(expected.values())).shape


# -- round trips ------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_png_folder_round_trips(tmp_path, dtype):
    frames = {3: labels(dtype=dtype, seed=1), 10: labels(dtype=dtype, seed=2)}
    source = open_frames(write_folder(tmp_path / "f", frames))
    assert source.format == "folder"
    assert source.dtype == np.dtype(dtype)
    assert_source_equals(source, frames)
    assert source.path(10) == tmp_path / "f" / "frame0010.png"


def test_hand_written_16_bit_png_reads_exactly(tmp_path):
    frame = labels(dtype=np.uint16, seed=3)
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "x_0007.png").write_bytes(png_bytes(frame))
    assert_source_equals(open_frames(folder), {7: frame})


@pytest.mark.parametrize("bit_depth", [1, 2, 4])
def test_low_bit_grey_png_keeps_its_labels(tmp_path, bit_depth):
    frame = (np.arange(35).reshape(5, 7) % 2**bit_depth).astype(np.uint8)
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "x_1.png").write_bytes(png_bytes(frame, bit_depth=bit_depth))
    assert_source_equals(open_frames(folder), {1: frame})


def test_pillow_16_bit_modes_become_native_uint16():
    frame = labels(dtype=np.uint16, seed=4)
    big = Image.frombytes("I;16B", frame.shape[::-1], frame.astype(">u2").tobytes())
    little = Image.fromarray(frame)
    wide = Image.fromarray(frame.astype(np.int32))  # older Pillow opens 16-bit PNG as 'I'
    for image in (big, little, wide):
        got = pillow_labels(image, "test")
        assert got.dtype == np.uint16 and got.dtype.isnative, image.mode
        np.testing.assert_array_equal(got, frame)


def test_palette_png_reads_indices_not_colours(tmp_path):
    indices = labels(dtype=np.uint8, seed=5, high=3)
    image = Image.fromarray(indices, "P")
    image.putpalette([255, 0, 0, 0, 255, 0, 0, 0, 255, 9, 9, 9])  # colours unlike the indices
    folder = tmp_path / "p"
    folder.mkdir()
    image.save(folder / "gt000470.png")
    assert Image.open(folder / "gt000470.png").mode == "P"
    assert_source_equals(open_frames(folder), {470: indices})


def test_one_bit_png_reads_as_zero_one(tmp_path):
    mask = labels(dtype=np.uint8, seed=6, high=1).astype(bool)
    folder = tmp_path / "m"
    folder.mkdir()
    Image.fromarray(mask).save(folder / "m1.png")
    assert_source_equals(open_frames(folder), {1: mask.astype(np.uint8)})


@pytest.mark.parametrize("mode", ["RGB", "RGBA"])
def test_grey_saved_as_colour_is_accepted(tmp_path, mode):
    grey = labels(dtype=np.uint8, seed=7)
    pixels = np.repeat(grey[..., None], len(mode), axis=-1)
    if mode == "RGBA":
        pixels[..., 3] = 17  # alpha is ignored
    folder = tmp_path / mode
    folder.mkdir()
    Image.fromarray(pixels, mode).save(folder / "f2.png")
    assert_source_equals(open_frames(folder), {2: grey})


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.uint32, np.int32, ">u2"])
def test_tiff_folder_round_trips(tmp_path, dtype):
    base = np.dtype(dtype).newbyteorder("=")
    frames = {1: labels(dtype=base, seed=8), 2: labels(dtype=base, seed=9)}
    folder = tmp_path / "t"
    folder.mkdir()
    for number, frame in frames.items():
        order = ">" if np.dtype(dtype).byteorder == ">" else "<"
        tifffile.imwrite(folder / f"frame_{number}.tif", frame, byteorder=order)
    assert_source_equals(open_frames(folder), frames)


def test_multipage_tiff_round_trips_with_offset(tmp_path):
    data = stack(5, dtype=np.uint16)
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, data)
    with open_frames(path, offset=100) as source:
        assert source.format == "tiff"
        assert_source_equals(source, {100 + i: data[i] for i in range(5)})
        assert source.path(102) == path
        # Threads read pages on their own handles.
        pairs = list(read_pairs(source, open_frames(data, offset=100), source.numbers, threads=2))
        for _number, frame_a, frame_b in pairs:
            np.testing.assert_array_equal(frame_a, frame_b)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int64, ">u2", bool])
def test_npy_round_trips_memory_mapped(tmp_path, dtype):
    data = stack(3).astype(dtype) if dtype is not bool else stack(3) % 2 == 1
    path = tmp_path / "stack.npy"
    np.save(path, data)
    source = open_frames(path)
    assert source.format == "npy" and source.numbers.tolist() == [0, 1, 2]
    assert isinstance(source._array, np.memmap)
    expected_dtype = np.uint8 if dtype is bool else np.dtype(dtype).newbyteorder("=")
    for index in range(3):
        got = source.read(index)
        assert got.dtype == expected_dtype and got.dtype.isnative
        np.testing.assert_array_equal(got, data[index])
        assert not isinstance(got, np.memmap)  # copied, so the disk read happened in read()


def test_npy_single_frame(tmp_path):
    frame = labels()
    np.save(tmp_path / "one.npy", frame)
    assert_source_equals(open_frames(tmp_path / "one.npy", offset=5), {5: frame})


def test_npz_single_and_named(tmp_path):
    data, other = stack(3), stack(2, dtype=np.uint8)
    np.savez(tmp_path / "one.npz", data)
    np.savez_compressed(tmp_path / "two.npz", labels=data, other=other)
    assert_source_equals(open_frames(tmp_path / "one.npz"), dict(enumerate(data)))
    named = open_frames(f"{tmp_path / 'two.npz'}:other")
    assert named.name.endswith("two.npz:other")
    assert_source_equals(named, dict(enumerate(other)))
    with pytest.raises(FrameReadError, match=r"two\.npz.*2 arrays.*labels, other"):
        open_frames(tmp_path / "two.npz")
    with pytest.raises(FrameReadError, match=r"two\.npz.*no array 'missing'"):
        open_frames(f"{tmp_path / 'two.npz'}:missing")


def test_zarr_array_and_group(tmp_path):
    zarr = pytest.importorskip("zarr")
    data = stack(4, dtype=np.uint16)
    array = zarr.open(
        str(tmp_path / "a.zarr"),
        mode="w",
        shape=data.shape,
        chunks=(1,) + data.shape[1:],
        dtype=data.dtype,
    )
    array[:] = data
    assert_source_equals(open_frames(tmp_path / "a.zarr"), dict(enumerate(data)))

    group = zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    create = getattr(group, "create_array", None) or group.create_dataset  # zarr 3 / zarr 2
    first = create("labels", shape=data.shape, chunks=(1,) + data.shape[1:], dtype=data.dtype)
    first[:] = data
    second = create("other", shape=(2, 3, 3), dtype=np.int32)
    second[:] = 7
    source = open_frames(f"{tmp_path / 'g.zarr'}:labels", offset=1)
    assert source.format == "zarr"
    assert_source_equals(source, {i + 1: data[i] for i in range(4)})
    with pytest.raises(FrameReadError, match=r"g\.zarr.*2 arrays"):
        open_frames(tmp_path / "g.zarr")

    single = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    create = getattr(single, "create_array", None) or single.create_dataset
    only = create("only", shape=(1, 2, 2), dtype=np.uint8)
    only[:] = 3
    assert open_frames(tmp_path / "s.zarr").read(0).tolist() == [[3, 3], [3, 3]]


def test_zarr_reads_only_the_requested_frame(tmp_path):
    zarr = pytest.importorskip("zarr")
    data = stack(3, dtype=np.uint8)
    array = zarr.open(
        str(tmp_path / "a.zarr"),
        mode="w",
        shape=data.shape,
        chunks=(1,) + data.shape[1:],
        dtype=data.dtype,
    )
    array[:] = data
    source = open_frames(tmp_path / "a.zarr")
    # Delete the other frames' chunks: reading frame 1 must not touch them.
    root = tmp_path / "a.zarr"
    chunks = [p for p in root.rglob("*") if p.is_file() and not p.name.startswith((".z", "zarr."))]
    assert len(chunks) == 3
    for path in chunks:
        key = path.relative_to(root).as_posix()  # zarr 3: "c/1/0/0", zarr 2: "1.0.0"
        index = key.split("/")[1] if key.startswith("c/") else key.split(".")[0]
        if index != "1":
            path.unlink()
    np.testing.assert_array_equal(source.read(1), data[1])


def test_in_memory_arrays(tmp_path):
    data = stack(3, dtype=np.int32)
    source = open_frames(data, offset=470)
    assert source.format == "array" and source.path(470) is None
    assert_source_equals(source, {470 + i: data[i] for i in range(3)})
    fortran = np.asfortranarray(data)
    np.testing.assert_array_equal(open_frames(fortran).read(2), data[2])
    assert [f.sum() for f in source] == [f.sum() for f in data]
    assert [n for n, _ in source.items()] == [470, 471, 472]
    assert 471 in source and 469 not in source and "x" not in source
    assert open_frames(source) is source


# -- numbering and selection -------------------------------------------------------------------


def test_folder_numbers_come_from_the_last_run_of_digits(tmp_path):
    frame = labels(dtype=np.uint8)
    folder = tmp_path / "cam2"
    for name in ("cam2_frame_0012.png", "cam2_frame_3.png", "gt000470.png"):
        write_folder(folder, {0: frame}, name=name)
    (folder / ".hidden_99.png").write_bytes(b"AppleDouble junk")
    (folder / "notes.txt").write_text("not a frame")
    (folder / "sub_5").mkdir()
    source = open_frames(folder)
    assert source.numbers.tolist() == [3, 12, 470]
    assert source.path(12).name == "cam2_frame_0012.png"


def test_folder_pattern_and_frames_selection(tmp_path):
    frame = labels(dtype=np.uint8)
    folder = tmp_path / "f"
    for number in range(1, 8):
        write_folder(folder, {number: frame}, name="gt{:06d}.png")
        write_folder(folder, {number: frame}, name="in{:06d}.tif")
    with pytest.raises(FrameReadError, match=r"gt000001\.png and in000001\.tif both name frame 1"):
        open_frames(folder)
    assert open_frames(folder, pattern="gt*.png").numbers.tolist() == list(range(1, 8))
    assert open_frames(folder, pattern="in*", frames=slice(3, 6)).numbers.tolist() == [3, 4, 5]
    assert open_frames(folder, pattern="gt*", frames=range(1, 8, 3)).numbers.tolist() == [1, 4, 7]
    assert open_frames(folder, pattern="gt*", frames=[7, 2]).numbers.tolist() == [2, 7]
    assert open_frames(folder, pattern="gt*", offset=-1).numbers.tolist() == list(range(7))
    with pytest.raises(FrameReadError, match="has no frame 9"):
        open_frames(folder, pattern="gt*", frames=[2, 9])
    with pytest.raises(FrameReadError, match="none of its frames"):
        open_frames(folder, pattern="gt*", frames=slice(100, 200))
    with pytest.raises(FrameReadError, match="no file matches pattern"):
        open_frames(folder, pattern="zz*")


def test_duplicate_numbers_are_refused(tmp_path):
    frame = labels(dtype=np.uint8)
    folder = tmp_path / "d"
    write_folder(folder, {0: frame}, name="a_470.png")
    write_folder(folder, {0: frame}, name="a_0470.png")
    with pytest.raises(FrameReadError, match=r"a_0470\.png and a_470\.png both name frame 470"):
        open_frames(folder)


def test_file_without_number_is_refused(tmp_path):
    frame = labels(dtype=np.uint8)
    folder = tmp_path / "n"
    write_folder(folder, {1: frame, 2: frame}, name="f{}.png")
    write_folder(folder, {0: frame}, name="background.png")
    with pytest.raises(FrameReadError, match=r"background\.png has no number"):
        open_frames(folder)
    assert len(open_frames(folder, pattern="f*.png")) == 2


# -- pairing ----------------------------------------------------------------------------------


def test_pair_frames_by_number_with_gaps_on_both_sides(tmp_path):
    frame = labels(dtype=np.uint8)
    a = open_frames(write_folder(tmp_path / "a", {n: frame for n in (1, 2, 3, 5, 8)}))
    b = open_frames(
        write_folder(tmp_path / "b", {n: frame for n in (2, 3, 4, 5, 9)}, name="x_{}.png")
    )
    common, only_a, only_b = pair_frames(a, b)
    assert common.tolist() == [2, 3, 5]
    assert only_a.tolist() == [1, 8]
    assert only_b.tolist() == [4, 9]
    assert pair_frames(tmp_path / "a", tmp_path / "b")[0].tolist() == [2, 3, 5]
    only = r"frames 1, 8 are only in .*a; frames 4, 9 are only in .*b"
    with pytest.raises(FrameReadError, match=only):
        pair_frames(a, b, strict=True)
    same = open_frames(tmp_path / "a")
    assert [x.tolist() for x in pair_frames(a, same, strict=True)] == [[1, 2, 3, 5, 8], [], []]


def test_no_common_frames_is_an_error():
    with pytest.raises(FrameReadError, match=r"no frame numbers in common.*0–2.*10–12"):
        pair_frames(stack(3), open_frames(stack(3), offset=10))


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_read_pairs_in_order(tmp_path, threads):
    frames_a = {n: labels(dtype=np.uint16, seed=n) for n in range(20)}
    frames_b = {n: labels(dtype=np.uint8, seed=100 + n) for n in range(5, 25)}
    a = open_frames(write_folder(tmp_path / "a", frames_a))
    b = open_frames(write_folder(tmp_path / "b", frames_b, name="{}.tif"))
    common = pair_frames(a, b)[0]
    got = list(read_pairs(a, b, common, threads=threads, window=3))
    assert [number for number, _, _ in got] == list(range(5, 20))
    for number, frame_a, frame_b in got:
        np.testing.assert_array_equal(frame_a, frames_a[number])
        np.testing.assert_array_equal(frame_b, frames_b[number])


class CountingStack:
    """An array-like that counts how many frames have been read."""

    def __init__(self, data):
        self.data, self.shape, self.dtype = data, data.shape, data.dtype
        self.reads = 0
        self.lock = threading.Lock()

    def __getitem__(self, index):
        with self.lock:
            self.reads += 1
        return self.data[index]


def test_read_pairs_look_ahead_is_bounded():
    counting = CountingStack(stack(200, shape=(2, 2), dtype=np.uint8))
    a = open_frames(counting)
    window = 4
    for consumed, _ in enumerate(
        read_pairs(a, stack(200, (2, 2), np.uint8), a.numbers, threads=2, window=window), start=1
    ):
        assert counting.reads <= consumed + window
    assert counting.reads == 200


def test_read_pairs_stops_its_pool_when_abandoned():
    data = stack(100, shape=(2, 2), dtype=np.uint8)
    before = threading.active_count()
    pairs = read_pairs(data, data, range(100), threads=2, window=2)
    next(pairs)
    pairs.close()
    assert threading.active_count() == before


def test_read_pairs_checks_options_at_once():
    with pytest.raises(ValueError, match="threads=0"):
        read_pairs(stack(2), stack(2), [0], threads=0)


def test_read_pairs_different_shapes_names_both_files(tmp_path):
    a = open_frames(write_folder(tmp_path / "a", {1: labels((4, 4), np.uint8)}))
    b = open_frames(write_folder(tmp_path / "b", {1: labels((4, 5), np.uint8)}))
    for threads in (1, 2):
        both = r"a/frame0001\.png.*\(4, 4\).*b/frame0001\.png.*\(4, 5\)"
        with pytest.raises(FrameReadError, match=both):
            list(read_pairs(a, b, [1], threads=threads))


def test_read_pairs_corrupt_file_raises_in_order(tmp_path):
    frames = {n: labels(dtype=np.uint8, seed=n) for n in range(1, 7)}
    folder = write_folder(tmp_path / "a", frames)
    data = (folder / "frame0004.png").read_bytes()
    (folder / "frame0004.png").write_bytes(data[: len(data) // 2])  # truncated
    source = open_frames(folder)
    seen = []
    with pytest.raises(FrameReadError, match=r"frame0004\.png \(frame 4\)"):
        for number, _, _ in read_pairs(source, source, source.numbers, threads=2, window=4):
            seen.append(number)
    assert seen == [1, 2, 3]


# -- bad input --------------------------------------------------------------------------------


def test_missing_empty_and_imageless_folders(tmp_path):
    with pytest.raises(FrameReadError, match=r"nowhere: no such file or folder"):
        open_frames(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FrameReadError, match=r"empty: the folder is empty"):
        open_frames(tmp_path / "empty")
    jpegs = tmp_path / "jpegs"
    jpegs.mkdir()
    Image.fromarray(labels(dtype=np.uint8)).save(jpegs / "f1.jpg")
    (jpegs / "readme.txt").write_text("")
    with pytest.raises(FrameReadError, match=r"jpegs: no PNG or TIFF.*f1\.jpg.*lossy"):
        open_frames(jpegs)


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "cannot read the PNG"),
        (b"not a png at all", "cannot read the PNG"),
        ("truncated", "cannot read the PNG"),
        ("jpeg", "cannot read the PNG"),
    ],
)
def test_unreadable_png_names_the_file(tmp_path, content, message):
    folder = write_folder(tmp_path / "f", {1: labels(dtype=np.uint8)})
    bad = folder / "frame0002.png"
    if content == "truncated":
        data = (folder / "frame0001.png").read_bytes()
        bad.write_bytes(data[:-30])
    elif content == "jpeg":  # a JPEG under a .png name would give lossy labels
        Image.fromarray(labels(dtype=np.uint8)).save(bad, format="JPEG")
    else:
        bad.write_bytes(content)
    source = open_frames(folder)
    with pytest.raises(FrameReadError, match=rf"frame0002\.png \(frame 2\): {message}"):
        source.read(2)


def test_rgb_png_names_the_file(tmp_path):
    pixels = np.zeros((4, 4, 3), np.uint8)
    pixels[1, 1] = (255, 0, 0)
    folder = tmp_path / "rgb"
    folder.mkdir()
    Image.fromarray(pixels, "RGB").save(folder / "frame_3.png")
    rgb = r"frame_3\.png \(frame 3\): RGB where labels are expected"
    with pytest.raises(FrameReadError, match=rgb):
        open_frames(folder).read(3)
    (folder / "frame_3.png").write_bytes(png_bytes(np.zeros((2, 2, 3), np.uint16), colour=True))
    with pytest.raises(FrameReadError, match=r"frame_3\.png.*16-bit RGB where labels are expected"):
        open_frames(folder).read(3)


def test_float_images_are_refused(tmp_path):
    folder = tmp_path / "float"
    folder.mkdir()
    tifffile.imwrite(folder / "f_1.tif", np.zeros((3, 3), np.float32))
    with pytest.raises(FrameReadError, match=r"f_1\.tif \(frame 1\): float image \(float32\)"):
        open_frames(folder).read(1)
    np.save(tmp_path / "float.npy", np.zeros((2, 3, 3)))
    with pytest.raises(FrameReadError, match=r"float\.npy.*float64"):
        open_frames(tmp_path / "float.npy")
    with pytest.raises(FrameReadError, match="float"):
        open_frames(np.zeros((2, 3, 3), np.float32))
    tifffile.imwrite(tmp_path / "float_stack.tif", np.zeros((2, 3, 5)), photometric="minisblack")
    with pytest.raises(FrameReadError, match=r"float_stack\.tif, page 1 \(frame 1\): float"):
        open_frames(tmp_path / "float_stack.tif").read(1)


def test_frames_of_different_shapes_in_one_folder(tmp_path):
    frames = {1: labels((4, 4), np.uint8), 2: labels((4, 6), np.uint8)}
    folder = write_folder(tmp_path / "f", frames)
    source = open_frames(folder)
    with pytest.raises(FrameReadError, match=r"frame0002\.png.*\(4, 6\).*frame0001\.png.*\(4, 4\)"):
        source.read(2)
    expected = r"frame0001\.png.*\(4, 4\), not the expected \(5, 5\)"
    with pytest.raises(FrameReadError, match=expected):
        open_frames(folder, shape=(5, 5))


def test_other_bad_sources(tmp_path):
    folder = tmp_path / "multi"
    folder.mkdir()
    tifffile.imwrite(folder / "f_1.tif", stack(2, dtype=np.uint8))
    with pytest.raises(FrameReadError, match=r"f_1\.tif \(frame 1\): has 2 pages"):
        open_frames(folder).read(1)
    (tmp_path / "junk.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(FrameReadError, match=r"junk\.npy: cannot read"):
        open_frames(tmp_path / "junk.npy")
    np.save(tmp_path / "four.npy", np.zeros((1, 2, 3, 4), np.uint8))
    with pytest.raises(FrameReadError, match=r"four\.npy.*\(1, 2, 3, 4\)"):
        open_frames(tmp_path / "four.npy")
    (tmp_path / "image.png").write_bytes(b"")
    with pytest.raises(FrameReadError, match=r"image\.png: is one image"):
        open_frames(tmp_path / "image.png")
    (tmp_path / "data.bin").write_bytes(b"")
    with pytest.raises(FrameReadError, match=r"data\.bin: cannot tell the format"):
        open_frames(tmp_path / "data.bin")
    with pytest.raises(FrameReadError, match="there is no frame 7"):
        open_frames(stack(2)).read(7)
    with pytest.raises(TypeError, match="pattern= does not apply"):
        open_frames(stack(2), pattern="*.png")
    with pytest.raises(TypeError, match="cannot read frames from a list"):
        open_frames([1, 2])
    assert issubclass(FrameReadError, ValueError)


# -- tracker output ----------------------------------------------------------------------------


def test_mot_boxes_rasterise(tmp_path):
    path = tmp_path / "tracks.txt"
    path.write_text(
        "# frame, id, left, top, width, height, conf, x, y, z\n"
        "1, 3, 1, 1, 2, 3, 0.9, -1, -1, -1\n"
        "1, 4, 2, 2, 3, 1, 0.8, -1, -1, -1\n"  # overlaps id 3 at (2, 2); later in the file
        "1, 5, 6, 4, 5, 5, 0.2, -1, -1, -1\n"  # clipped at the right and bottom
        "3 7 -2 -1 3 2 1 -1 -1 -1\n"  # space-separated, clipped at the left and top
        "\n"
    )
    source = open_frames(path, shape=(5, 7))
    assert source.format == "mot" and source.dtype == np.uint32
    assert source.numbers.tolist() == [1, 2, 3]  # frame 2 has no rows: empty
    assert source.read(1).tolist() == [
        [0, 0, 0, 0, 0, 0, 0],
        [0, 3, 3, 0, 0, 0, 0],
        [0, 3, 4, 4, 4, 0, 0],
        [0, 3, 3, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 5],
    ]
    assert not source.read(2).any()
    assert source.read(3).tolist()[0] == [7, 0, 0, 0, 0, 0, 0]
    assert not source.read(3)[1:].any()

    smaller_on_top = open_frames(path, shape=(5, 7), order="smaller").read(1)
    assert smaller_on_top[2, 2] == 4  # 3 pixels beat 6
    file_reversed = tmp_path / "reversed.txt"
    file_reversed.write_text("1,4,2,2,3,1\n1,3,1,1,2,3\n")
    assert open_frames(file_reversed, shape=(5, 7)).read(1)[2, 2] == 3
    assert open_frames(file_reversed, shape=(5, 7), order="smaller").read(1)[2, 2] == 4
    assert open_frames(file_reversed, shape=(5, 7), order="bottom").read(1)[2, 2] == 3

    confident = open_frames(path, shape=(5, 7), min_conf=0.5)
    assert 5 not in confident.read(1)
    one_based = open_frames(path, shape=(5, 7), origin=1).read(1)
    assert one_based[0, 0] == 3 and one_based[1, 1] == 4
    spanned = open_frames(path, shape=(5, 7), span=(0, 4), offset=469)
    assert spanned.numbers.tolist() == [469, 470, 471, 472, 473]
    np.testing.assert_array_equal(spanned.read(470), source.read(1))


@pytest.mark.parametrize("kind", ["mot", "polygons"])
def test_tracker_source_keeps_its_shape_when_frames_are_chosen(tmp_path, kind):
    # select() (frames= of open_frames and of compare) once dropped the shape the frames are
    # drawn at: the chosen source could tell neither its shape nor read a frame.
    if kind == "mot":
        path = tmp_path / "tracks.txt"
        path.write_text("1,3,1,1,2,3\n2,3,2,1,2,3\n3,3,3,1,2,3\n")
    else:
        square = [[1, 1], [3, 1], [3, 3], [1, 3]]
        path = tmp_path / "outlines.json"
        path.write_text(json.dumps({"frames": {str(n): {"3": square} for n in (1, 2, 3)}}))
    whole = open_frames(path, shape=(5, 7))
    for chosen in (whole.select([2, 3]), open_frames(path, shape=(5, 7), frames=slice(2, None))):
        assert chosen.numbers.tolist() == [2, 3]
        assert chosen.shape == (5, 7) and chosen.dtype == np.uint32
        for number in (2, 3):
            np.testing.assert_array_equal(chosen.read(number), whole.read(number))
        assert "shape (5, 7)" in repr(chosen)


def test_mot_fractional_boxes_round_to_the_nearest_edge(tmp_path):
    path = tmp_path / "t.csv"
    # Edges: columns 0.6 -> 1 and 2.8 -> 3, rows 0.4 -> 0 and 1.4 -> 1.
    path.write_text("1,1,0.6,0.4,2.2,1.0\n")
    assert open_frames(path, shape=(3, 5)).read(1).tolist() == [
        [0, 1, 1, 0, 0],
        [0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0],
    ]


@pytest.mark.parametrize(
    "text, message",
    [
        ("1,-1,0,0,2,2,0.5\n", r"line 1: id -1"),
        ("1,2,0,0,2,2\n1,2,1,1,2,2\n", r"line 2: id 2 appears twice in frame 1 \(also on line 1\)"),
        ("1,2,0,0\n", r"line 1: has 4 columns"),
        ("1,2,0,0,2,2\nframe,id,x,y,w,h\n", r"line 2: not a MOT row"),
        ("1.5,2,0,0,2,2\n", r"line 1: frame and id must be whole numbers"),
        ("", r"holds no frames"),
    ],
)
def test_bad_mot_files(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(FrameReadError, match=rf"bad\.txt.*{message}"):
        open_frames(path, shape=(4, 4))


def test_mot_needs_a_shape(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1,1,0,0,1,1\n")
    with pytest.raises(TypeError, match=r"needs shape=\(height, width\)"):
        open_frames(path)
    with pytest.raises(TypeError, match="pattern= does not apply"):
        open_frames(path, shape=(2, 2), pattern="*")


def test_polygons_rasterise(tmp_path):
    document = {
        "frames": {
            "470": {
                "3": [[2, 2], [6, 2], [6, 6], [2, 6]],  # covers rows and columns 2..6
                "9": [[[0, 0], [1, 0], [1, 1], [0, 1]], [[8, 0], [9, 0], [9, 1], [8, 1]]],
            },
            "471": {"4": [[2, 2], [5, 2], [2, 5]]},
            "472": {},
        }
    }
    path = tmp_path / "outlines.json"
    path.write_text(json.dumps(document))
    source = open_frames(path, shape=(8, 10))
    assert source.format == "polygons" and source.numbers.tolist() == [470, 471, 472]
    frame = source.read(470)
    expected = np.zeros((8, 10), np.uint32)
    expected[2:7, 2:7] = 3
    expected[0:2, 0:2] = 9
    expected[0:2, 8:10] = 9
    np.testing.assert_array_equal(frame, expected)
    assert source.read(471)[2:6, 2:6].tolist() == [
        [4, 4, 4, 4],
        [4, 4, 4, 0],
        [4, 4, 0, 0],
        [4, 0, 0, 0],
    ]
    assert not source.read(472).any()


def test_polygon_overlap_order(tmp_path):
    big = [[0, 0], [5, 0], [5, 5], [0, 5]]
    small = [[2, 2], [3, 2], [3, 3], [2, 3]]
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"frames": {"1": {"2": small, "1": big}}}))
    assert open_frames(path, shape=(6, 6)).read(1)[2, 2] == 1  # the later one, on top
    assert open_frames(path, shape=(6, 6), order="smaller").read(1)[2, 2] == 2
    low = [[0, 4], [5, 4], [5, 5], [0, 5]]
    path.write_text(json.dumps({"frames": {"1": {"2": low, "1": small + [[2, 5]]}}}))
    # Both reach row 5; ties keep file order, so the later one (1) is on top.
    assert open_frames(path, shape=(6, 6), order="bottom").read(1)[5, 2] == 1


@pytest.mark.parametrize(
    "text, message",
    [
        ("{", "cannot read the polygon JSON"),
        ('{"frames": {"1": {"2": [[0, 0], [1, 1]]}}}', r"frame 1, object 2: a ring needs at least"),
        ('{"frames": {"1": {"0": [[0, 0], [1, 1], [1, 0]]}}}', r"frame 1: object id 0"),
        ('{"frames": {"x": {}}}', r"frame key 'x' is not an integer"),
        ('{"frames": {"1": {"2": [[0,0],[1,1],[1,0]], "2": [[0,0],[1,0],[0,1]]}}}', "twice"),
        ("[1, 2]", "expected"),
    ],
)
def test_bad_polygon_files(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(FrameReadError, match=rf"bad\.json.*{message}"):
        open_frames(path, shape=(4, 4))


# -- components ---------------------------------------------------------------------------------


def test_label_components_connectivity_and_min_size():
    mask = np.array(
        [
            [1, 0, 0, 1],
            [0, 1, 0, 1],
            [0, 0, 0, 0],
            [1, 1, 1, 0],
        ],
        bool,
    )
    assert label_components(mask).tolist() == [
        [1, 0, 0, 2],
        [0, 1, 0, 2],
        [0, 0, 0, 0],
        [3, 3, 3, 0],
    ]
    assert label_components(mask, connectivity=1).tolist() == [
        [1, 0, 0, 2],
        [0, 3, 0, 2],
        [0, 0, 0, 0],
        [4, 4, 4, 0],
    ]
    assert label_components(mask * 255, connectivity=1, min_size=2).tolist() == [
        [0, 0, 0, 1],
        [0, 0, 0, 1],
        [0, 0, 0, 0],
        [2, 2, 2, 0],
    ]
    assert label_components(mask).dtype == np.uint32
    assert not label_components(np.zeros((3, 3), bool)).any()
    with pytest.raises(ValueError, match="connectivity=3"):
        label_components(mask, connectivity=3)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32, np.uint64, np.int64])
@pytest.mark.parametrize(
    "options",
    [
        dict(components=True, link=True, min_size=3, foreground=(7, 9), ignore=(5,)),
        dict(components=True, link=True, ignore=(5, 300)),
        dict(components=True, link=True, min_size=2),
        dict(link=True, ignore=(5,)),
    ],
)
def test_replayed_objects_are_those_linked(dtype, options):
    """What the crops read back (replay from the stored mapping) is what was compared, in every
    link mode, with foreground values, ignored values (one out of uint8's range) and small
    components dropped."""
    rng = np.random.default_rng(3)
    frames = [rng.choice(np.array([0, 5, 7, 9], dtype=dtype), size=(12, 16)) for _ in range(6)]
    frames[2][:] = 0  # a frame with no object
    linking = objects.ObjectsOfA(**options)
    replaying = objects.ObjectsOfA(**options)
    for raw in frames:
        linked, (keys, ids) = linking(raw)
        np.testing.assert_array_equal(replaying.replay(raw, keys, ids), linked)


@pytest.mark.parametrize("dtype", [np.uint8, np.int16, np.uint32, np.int64, np.uint64, bool])
def test_is_any_matches_isin(dtype):
    from segconsist._shared.arrays import held_labels, is_any

    values = (np.arange(99).reshape(9, 11) * 7 % 40).astype(dtype)
    if values.dtype.kind in "iu":
        values[0, 0] = np.iinfo(values.dtype).max  # the top of the range looked up too
    picks = [int(v) for v in np.unique(values)[-3:]] + [-1, 300, 2**64 - 1]
    for chosen in (picks[:1], picks[:3], picks):  # one at a time, and np.isin past four
        held = held_labels(values, chosen)
        reference = np.isin(values, np.array(held, dtype=values.dtype))
        np.testing.assert_array_equal(is_any(values, held), reference)
        if values.dtype.kind in "iu":
            # out-of-range labels are dropped, never wrapped into range
            info = np.iinfo(values.dtype)
            assert all(info.min <= v <= info.max for v in held)
            assert not np.isin(values, [v for v in chosen if v not in held]).any()


def frame_with(shape, *boxes):
    mask = np.zeros(shape, bool)
    for top, left, height, width in boxes:
        mask[top : top + height, left : left + width] = True
    return mask


def test_link_components_over_a_short_sequence():
    shape = (6, 12)
    masks = [
        frame_with(shape, (0, 0, 2, 3)),  # A appears
        frame_with(shape, (0, 1, 2, 3), (4, 8, 2, 2)),  # A moves right, B appears
        frame_with(shape, (0, 2, 2, 3), (4, 7, 2, 2)),  # both move
        frame_with(shape, (0, 3, 2, 3)),  # B leaves
        frame_with(shape, (0, 3, 2, 3), (4, 8, 2, 2)),  # something appears where B was: new id
    ]
    linked = list(link_components(iter(masks)))
    ids = [sorted(set(frame[frame > 0].tolist())) for frame in linked]
    assert ids == [[1], [1, 2], [1, 2], [1], [1, 3]]
    assert linked[2][0, 2] == 1 and linked[2][4, 7] == 2
    assert all(frame.dtype == np.uint32 for frame in linked)
    for frame, mask in zip(linked, masks):
        np.testing.assert_array_equal(frame > 0, mask)


def test_link_components_merge_and_split():
    shape = (4, 12)
    big_and_small = frame_with(shape, (0, 0, 4, 5), (0, 7, 2, 2))
    merged = frame_with(shape, (0, 0, 4, 9))
    linker = ComponentLinker(min_iou=0.1)
    first = linker(big_and_small)
    assert first[0, 0] == 1 and first[0, 7] == 2
    # The merged blob keeps the id of the object it overlaps best (the big one); 2 ends.
    second = linker(merged)
    assert set(second[second > 0].tolist()) == {1}
    # It splits again: the part overlapping the blob best keeps 1, the other is new.
    third = linker(big_and_small)
    assert third[0, 0] == 1 and third[0, 7] == 3
    assert linker.next_id == 4


def test_link_components_thresholds_and_ties():
    shape = (2, 10)
    # Two equal objects each overlapping the same new component equally: the lower id wins.
    linker = ComponentLinker()
    assert linker(frame_with(shape, (0, 0, 2, 2), (0, 4, 2, 2)))[0].tolist() == [
        1,
        1,
        0,
        0,
        2,
        2,
        0,
        0,
        0,
        0,
    ]
    assert linker(frame_with(shape, (0, 1, 2, 4)))[0].tolist() == [0, 1, 1, 1, 1, 0, 0, 0, 0, 0]
    # A tiny overlap is no match under min_iou, but is under containment.
    small, grown = frame_with(shape, (0, 0, 1, 1)), frame_with(shape, (0, 0, 2, 10))
    strict = ComponentLinker(min_iou=0.1)
    strict(small)
    assert strict(grown)[0, 0] == 2
    containment = ComponentLinker(min_iou=0.0, min_overlap=0.5)
    containment(small)
    assert containment(grown)[0, 0] == 1


def test_linker_state_resumes_a_run():
    masks = [frame_with((3, 8), (0, i, 2, 3), (0, 7 - i, 1, 1)) for i in range(4)]
    whole = list(link_components(masks))
    first = ComponentLinker()
    resumed = [first(mask) for mask in masks[:2]]
    state = first.state()
    second = ComponentLinker()
    second.restore(state)
    resumed += [second(mask) for mask in masks[2:]]
    for expected, got in zip(whole, resumed):
        np.testing.assert_array_equal(expected, got)


def test_link_prelabelled_components():
    frames = [np.array([[0, 7, 7, 0, 9]]), np.array([[0, 0, 5, 5, 5]])]
    linked = list(link_components(frames, labelled=True))
    assert linked[0].tolist() == [[0, 1, 1, 0, 2]]
    # 5 overlaps old 1 (one pixel, IoU 1/4) and old 2 (one pixel, IoU 1/3): 2 wins.
    assert linked[1].tolist() == [[0, 0, 2, 2, 2]]


def test_pair_table_of_the_linker_matches_a_plain_count():
    rng = np.random.default_rng(1)
    previous = rng.integers(0, 6, (30, 40)).astype(np.uint32)
    current = rng.integers(0, 5, (30, 40)).astype(np.uint32)
    got = objects.pair_table(previous, current)
    # A plain reference: every (p, c) with both non-zero.
    pairs = {}
    for p, c in zip(previous.ravel(), current.ravel()):
        if p and c:
            pairs[p, c] = pairs.get((p, c), 0) + 1
    keys = sorted(pairs)
    assert list(zip(got[0].tolist(), got[1].tolist())) == [tuple(map(int, k)) for k in keys]
    assert got[2].tolist() == [pairs[k] for k in keys]
    assert got[3].tolist() == [int((previous == p).sum()) for p, _ in keys]
    assert got[4].tolist() == [int((current == c).sum()) for _, c in keys]


# -- the real ground truth ---------------------------------------------------------------------


def test_cdnet_highway_ground_truth_reads_as_uint8_labels():
    source = open_frames(GROUND_TRUTH)
    assert source.numbers.tolist() == list(range(470, 1701))
    assert source.shape == (240, 320) and source.dtype == np.uint8
    seen = set()
    chosen = source.numbers[::7]
    for _number, frame, _ in read_pairs(source, source, chosen, threads=2):
        assert frame.dtype == np.uint8 and frame.shape == (240, 320)
        seen.update(np.unique(frame).tolist())
    assert seen <= {0, 50, 85, 170, 255}
    assert {0, 255} <= seen
    vehicles = link_components(source.read(n) == 255 for n in range(800, 806))
    assert all(frame.max() >= 1 for frame in vehicles)
