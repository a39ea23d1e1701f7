"""The Rust decoder against Pillow and tifffile: same arrays, same errors, never a panic.

Every file is written here: with Pillow and tifffile where they can write it, and with
``write_png`` below (a small PNG writer on zlib) for what Pillow cannot write: 2- and 4-bit
grey, Adam7-interlaced images, 16-bit colour.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

import segconsist
from segconsist.io import FrameReadError, count_files, open_frames, read_frames

Image = pytest.importorskip("PIL.Image")
tifffile = pytest.importorskip("tifffile")

HERE = Path(__file__).resolve().parent
HIGHWAY = HERE.parents[1] / "data" / "highway"

# Adam7: (first row, first column, row step, column step) of each pass.
ADAM7 = [
    (0, 0, 8, 8),
    (0, 4, 8, 8),
    (4, 0, 8, 4),
    (0, 2, 4, 4),
    (2, 0, 4, 2),
    (0, 1, 2, 2),
    (1, 0, 2, 1),
]


def _chunk(kind: bytes, data: bytes, *, crc: int | None = None) -> bytes:
    crc = zlib.crc32(kind + data) if crc is None else crc
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc & 0xFFFFFFFF)


def _rows(samples: np.ndarray, bits: int) -> list[bytes]:
    """Scanlines of (h, w) or (h, w, c) samples at a bit depth, with filter byte 0."""
    samples = samples.reshape(samples.shape[0], -1)
    if bits == 16:
        data = samples.astype(">u2")
        return [b"\0" + row.tobytes() for row in data]
    if bits == 8:
        return [b"\0" + row.astype(np.uint8).tobytes() for row in samples]
    per_byte = 8 // bits
    out = []
    for row in samples.astype(np.uint8):
        padded = np.zeros(-(-len(row) // per_byte) * per_byte, np.uint8)
        padded[: len(row)] = row
        groups = padded.reshape(-1, per_byte)
        shifts = (8 - bits * (np.arange(per_byte) + 1)).astype(np.uint8)
        out.append(b"\0" + (groups << shifts).sum(axis=1).astype(np.uint8).tobytes())
    return out


def write_png(
    path: Path,
    samples: np.ndarray,
    *,
    bits: int = 8,
    colour: int = 0,
    interlace: bool = False,
    palette: bytes | None = None,
) -> Path:
    """A PNG of `samples` ((h, w) or (h, w, channels)) exactly as given, no filtering."""
    height, width = samples.shape[:2]
    header = struct.pack(">IIBBBBB", width, height, bits, colour, 0, 0, int(interlace))
    if interlace:
        rows = []
        for y0, x0, dy, dx in ADAM7:
            part = samples[y0::dy, x0::dx]
            if part.shape[0] and part.shape[1]:
                rows += _rows(part, bits)
    else:
        rows = _rows(samples, bits)
    body = _chunk(b"IHDR", header)
    if palette is not None:
        body += _chunk(b"PLTE", palette)
    body += _chunk(b"IDAT", zlib.compress(b"".join(rows), 6)) + _chunk(b"IEND", b"")
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + body)
    return path


PALETTE = bytes((np.arange(256 * 3) * 7 % 256).astype(np.uint8))


def labels(shape, top: int, seed: int = 0, dtype=np.uint16) -> np.ndarray:
    """Piecewise-constant labels below `top`, as a segmentation looks."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, top, (shape[0] // 4 + 1, shape[1] // 4 + 1))
    return np.repeat(np.repeat(coarse, 4, 0), 4, 1)[: shape[0], : shape[1]].astype(dtype)


def both(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """A folder's frames through the Rust decoder and through Pillow/tifffile."""
    rust = read_frames(folder, decoder="rust", threads=2)
    pillow = read_frames(folder, decoder="pillow", threads=2)
    source = open_frames(folder, decoder="rust")
    one_by_one = np.stack([source.read(n) for n in source.numbers])
    assert np.array_equal(rust, one_by_one) and rust.dtype == one_by_one.dtype
    return rust, pillow


def same(rust: np.ndarray, pillow: np.ndarray, expected: np.ndarray | None = None) -> None:
    assert rust.dtype == pillow.dtype, (rust.dtype, pillow.dtype)
    assert rust.dtype.isnative
    np.testing.assert_array_equal(rust, pillow)
    if expected is not None:
        np.testing.assert_array_equal(rust, expected)


# ----------------------------------------------------------------------------------- PNG


@pytest.mark.parametrize("interlace", [False, True], ids=["plain", "adam7"])
@pytest.mark.parametrize("bits", [1, 2, 4, 8, 16])
def test_grey_png_every_bit_depth(tmp_path, bits, interlace):
    shape = (37, 29)  # odd sizes: partial bytes at row ends and empty Adam7 passes
    frames = [labels(shape, 1 << min(bits, 12), seed) for seed in range(3)]
    for k, frame in enumerate(frames):
        write_png(tmp_path / f"f{k:03d}.png", frame, bits=bits, interlace=interlace)
    rust, pillow = both(tmp_path)
    same(rust, pillow, np.stack(frames))
    assert rust.dtype == (np.uint16 if bits == 16 else np.uint8)


@pytest.mark.parametrize("interlace", [False, True], ids=["plain", "adam7"])
@pytest.mark.parametrize("bits", [1, 2, 4, 8])
def test_palette_png_gives_indices(tmp_path, bits, interlace):
    frame = labels((21, 35), 1 << bits, 1, np.uint8)
    write_png(tmp_path / "p1.png", frame, bits=bits, colour=3, palette=PALETTE, interlace=interlace)
    rust, pillow = both(tmp_path)
    same(rust, pillow, frame[None])


def test_pillow_written_pngs(tmp_path):
    """What Pillow writes: 16-bit grey (big-endian in the file), 8-bit grey, palette, mode 1."""
    wide = labels((40, 50), 60000, 2)
    Image.fromarray(wide).save(tmp_path / "a0.png")
    Image.fromarray(labels((40, 50), 200, 3, np.uint8)).save(tmp_path / "a1.png")
    palette = Image.fromarray(labels((40, 50), 16, 4, np.uint8), mode="L").convert("P")
    palette.save(tmp_path / "a2.png", bits=4)
    Image.fromarray(labels((40, 50), 2, 5, np.uint8).astype(bool)).save(tmp_path / "a3.png")
    rust, pillow = both(tmp_path)
    same(rust, pillow)
    assert rust.dtype == np.uint16  # one 16-bit frame widens the stack
    np.testing.assert_array_equal(rust[0], wide)
    assert set(np.unique(rust[3])) <= {0, 1}


def test_colour_png_grey_or_refused_as_before(tmp_path):
    grey = labels((12, 10), 250, 6, np.uint8)
    Image.fromarray(np.dstack([grey] * 3)).save(tmp_path / "c0.png")
    Image.fromarray(np.dstack([grey] * 3 + [np.full_like(grey, 9)])).save(tmp_path / "c1.png")
    write_png(tmp_path / "c2.png", np.dstack([grey, grey]), colour=4)
    rust, pillow = both(tmp_path)
    same(rust, pillow, np.stack([grey] * 3))

    def message(path: Path, decoder: str) -> str:
        with pytest.raises(FrameReadError) as caught:
            open_frames(path.parent, decoder=decoder).read(int(path.stem[-1]))
        return str(caught.value)

    cases = {
        "d1.png": lambda p: Image.fromarray(np.dstack([grey, grey, grey + 1])).save(p),
        "e2.png": lambda p: write_png(
            p, np.dstack([grey] * 3).astype(np.uint16), bits=16, colour=2
        ),
        "f3.png": lambda p: write_png(
            p, np.dstack([grey] * 2).astype(np.uint16), bits=16, colour=4
        ),
    }
    for name, write in cases.items():
        folder = tmp_path / name[0]
        folder.mkdir()
        write(folder / name)
        rust = message(folder / name, "rust")
        assert rust == message(folder / name, "pillow")
        assert rust.startswith(f"{folder / name} (frame {name[1]}): ")
        assert "where labels are expected" in rust


def test_real_frames_decode_alike():
    if not (HIGHWAY / "groundtruth").is_dir():
        pytest.skip("the demo data is not in this checkout")
    for folder in ("groundtruth", "motion"):
        rust = read_frames(HIGHWAY / folder, frames=range(470, 530), decoder="rust")
        pillow = read_frames(HIGHWAY / folder, frames=range(470, 530), decoder="pillow")
        same(rust, pillow)
        assert rust.shape == (60, 240, 320)


# ---------------------------------------------------------------------------------- TIFF

TIFF_DTYPES = [np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32]


@pytest.mark.parametrize("dtype", TIFF_DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize(
    "options",
    [
        {},
        {"compression": "zlib"},
        {"compression": "zlib", "predictor": True},
        {"compression": "adobe_deflate"},
        {"tile": (16, 16)},
        {"tile": (16, 32), "compression": "zlib"},
        {"byteorder": ">"},
    ],
    ids=["none", "deflate", "deflate-predictor", "adobe-deflate", "tiled", "tiled-deflate", "big"],
)
def test_tiff_integers(tmp_path, dtype, options):
    info = np.iinfo(dtype)
    frame = labels((45, 70), 1000, 7, np.int64)
    frame = (frame * (info.max // 1000) + info.min // 2).astype(dtype)  # use the whole range
    tifffile.imwrite(tmp_path / "t1.tif", frame, **options)
    rust, pillow = both(tmp_path)
    same(rust, pillow, frame[None])
    assert rust.dtype == dtype


@pytest.mark.parametrize("compression", ["packbits", "tiff_lzw", "tiff_adobe_deflate"])
@pytest.mark.parametrize("mode", ["L", "I;16", "I"])
def test_tiff_written_by_pillow(tmp_path, compression, mode):
    """LZW and PackBits as Pillow (libtiff) writes them; tifffile reads LZW only with
    imagecodecs, so the reference is Pillow's reading of the same file."""
    dtype = {"L": np.uint8, "I;16": np.uint16, "I": np.int32}[mode]
    frame = labels((33, 47), 250, 8, dtype)
    if mode == "I":
        frame = frame * 1_000_003 - 40_000_000
    Image.fromarray(frame).save(tmp_path / "w5.tif", compression=compression)
    rust = read_frames(tmp_path, decoder="rust")
    with Image.open(tmp_path / "w5.tif") as image:
        reference = np.asarray(image)
    same(rust[0], reference.astype(reference.dtype.newbyteorder("=")), frame)


@pytest.mark.parametrize("options", [{}, {"compression": "zlib", "tile": (16, 16)}])
def test_multipage_tiff(tmp_path, options):
    stack = np.stack([labels((30, 40), 5000, seed) for seed in range(7)])
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, stack, **options)
    rust = read_frames(path, decoder="rust", threads=2)
    same(rust, read_frames(path, decoder="pillow"), stack)
    chosen = read_frames(path, frames=[6, 1, 3], decoder="rust")
    same(chosen, stack[[1, 3, 6]])
    source = open_frames(path, decoder="rust", offset=10)
    np.testing.assert_array_equal(source.read(15), stack[5])
    # In a folder, a file is one frame: the message of the Python reader.
    folder = tmp_path / "folder"
    folder.mkdir()
    tifffile.imwrite(folder / "x4.tif", stack)
    for decoder in ("rust", "pillow"):
        with pytest.raises(FrameReadError, match=r"x4\.tif \(frame 4\): has 7 pages; a folder"):
            read_frames(folder, decoder=decoder)


def test_truncated_stack_names_the_page(tmp_path):
    # Six pages (tifffile takes a first axis of 4 or fewer for samples of one page).
    stack = np.stack([labels((30, 40), 5000, seed) for seed in range(6)])
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, stack, compression="zlib")
    data = path.read_bytes()
    # Overwrite the start of page 3's compressed data.
    with tifffile.TiffFile(path) as tiff:
        start = [page.dataoffsets[0] for page in tiff.pages][3]
    cut = bytearray(data)
    cut[start : start + 40] = bytes(40)
    path.write_bytes(bytes(cut))
    source = open_frames(path, decoder="rust")
    np.testing.assert_array_equal(source.read(2), stack[2])
    with pytest.raises(FrameReadError) as caught:
        source.read(3)
    assert str(caught.value).startswith(f"{path}, page 3 (frame 3): cannot read ("), str(
        caught.value
    )
    with pytest.raises(FrameReadError, match=r"page 3 \(frame 3\): cannot read \("):
        read_frames(path, decoder="rust", threads=2)


def test_what_rust_does_not_read_goes_to_tifffile(tmp_path):
    frame = labels((20, 30), 200, 9, np.uint8)
    tifffile.imwrite(tmp_path / "rgb1.tif", np.dstack([frame] * 3), photometric="rgb")
    tifffile.imwrite(tmp_path / "rgb2.tif", frame.astype(np.uint64))
    auto = read_frames(tmp_path)
    same(auto, read_frames(tmp_path, decoder="pillow"), np.stack([frame, frame]))
    with pytest.raises(FrameReadError, match=r"rgb1\.tif \(frame 1\): .*decoder='rust'"):
        read_frames(tmp_path, decoder="rust")
    floats = tmp_path / "float"
    floats.mkdir()
    tifffile.imwrite(floats / "f3.tif", frame.astype(np.float32))
    with pytest.raises(FrameReadError, match=r"f3\.tif \(frame 3\): float image"):
        read_frames(floats)


# --------------------------------------------------------------------------------- errors


def _good_png(path: Path) -> bytes:
    write_png(path, labels((64, 64), 60000, 10), bits=16)
    return path.read_bytes()


def _idat(data: bytes) -> tuple[int, int]:
    at = data.index(b"IDAT")
    return at, struct.unpack(">I", data[at - 4 : at])[0]


def _corrupt_cases(good: bytes) -> dict[str, bytes]:
    at, length = _idat(good)
    bad_crc = bytearray(good)
    bad_crc[at + 4 + length] ^= 0xFF
    bad_header_crc = bytearray(good)
    bad_header_crc[29] ^= 0xFF  # the CRC of IHDR
    bad_data = bytearray(good)
    bad_data[at + 4 + length // 2 : at + 4 + length // 2 + 16] = bytes(range(16))
    return {
        "empty": b"",
        "signature only": good[:8],
        "cut in the header": good[:20],
        "cut in the data": good[: at + length // 2],
        "cut before the data's CRC": good[: at + 4 + length],
        "bad data CRC": bytes(bad_crc),
        "bad header CRC": bytes(bad_header_crc),
        "bad deflate data": bytes(bad_data),
        "not a PNG": b"GIF89a" + bytes(100),
    }


@pytest.mark.parametrize("case", list(_corrupt_cases(b"\0" * 200 + b"IDAT" + b"\0" * 200)))
def test_corrupt_png_names_file_and_frame(tmp_path, case):
    good = _good_png(tmp_path / "good.png")
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "gt000007.png").write_bytes(good)
    bad = folder / "gt000008.png"
    bad.write_bytes(_corrupt_cases(good)[case])
    for read in (
        lambda: read_frames(folder, decoder="rust", threads=2),
        lambda: open_frames(folder, decoder="rust").read(8),
        lambda: read_frames(folder),
        lambda: count_files([folder / "gt000007.png", bad], [folder / "gt000007.png"] * 2),
    ):
        with pytest.raises(FrameReadError) as caught:
            read()
        assert str(caught.value).startswith(f"{bad} (frame 8): cannot read the PNG file ("), str(
            caught.value
        )
    if case == "bad data CRC":
        assert "crc" in str(caught.value).lower()


def test_truncated_and_garbage_tiff(tmp_path):
    frame = labels((50, 60), 3000, 11)
    tifffile.imwrite(tmp_path / "t.tif", frame, compression="zlib")
    data = (tmp_path / "t.tif").read_bytes()
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, bad in enumerate([data[:6], data[:100], data[: len(data) // 2], b"II*\0" + bytes(64)]):
        path = folder / f"bad{k}.tif"
        path.write_bytes(bad)
        with pytest.raises(FrameReadError) as caught:
            open_frames(folder, decoder="rust").read(k)
        assert str(caught.value).startswith(f"{path} (frame {k}): cannot read the TIFF file ("), (
            str(caught.value)
        )
        path.unlink()


def test_frames_of_another_shape(tmp_path):
    for k in range(4):
        Image.fromarray(labels((20, 30) if k != 2 else (30, 20), 300, k)).save(
            tmp_path / f"gt{k:03d}.png"
        )
    for decoder in ("rust", "pillow"):
        with pytest.raises(FrameReadError) as caught:
            read_frames(tmp_path, decoder=decoder, threads=2)
        assert str(caught.value) == (
            f"{tmp_path / 'gt002.png'} (frame 2) has shape (30, 20) but "
            f"{tmp_path / 'gt000.png'} (frame 0) has shape (20, 30); all frames of one source "
            "must have one shape"
        )


def test_bad_options():
    with pytest.raises(ValueError, match="decoder='fast'"):
        open_frames(HERE, decoder="fast")
    with pytest.raises(TypeError, match="decoder= does not apply to an array"):
        open_frames(np.zeros((2, 3, 3), np.uint8), decoder="rust")
    with pytest.raises(ValueError, match="threads=0"):
        read_frames(np.zeros((2, 3, 3), np.uint8), threads=0)
    np.testing.assert_array_equal(read_frames(np.ones((2, 3, 3), np.int16)), np.ones((2, 3, 3)))


# ------------------------------------------------------------------------ decode and count


def _fields(result) -> dict:
    return {name: value for name, value in vars(result).items() if isinstance(value, np.ndarray)}


def assert_same_tables(got, want) -> None:
    got, want = _fields(got), _fields(want)
    assert got.keys() == want.keys()
    for name in want:
        assert got[name].dtype == want[name].dtype, name
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)


@pytest.mark.parametrize("threads", [1, 2])
def test_count_files_equals_overlap_frames(tmp_path, threads):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    shape = (48, 60)
    for k in range(9):
        # A: 16-bit grey; B: palette, but frame 4 is 16-bit (B's tables widen to uint16).
        Image.fromarray(labels(shape, 900, k) * 61).save(tmp_path / "a" / f"a{k:03d}.png")
        b = labels(shape, 40, 100 + k, np.uint8)
        if k == 4:
            Image.fromarray(b.astype(np.uint16) * 300).save(tmp_path / "b" / f"b{k:03d}.png")
        else:
            write_png(tmp_path / "b" / f"b{k:03d}.png", b, colour=3, palette=PALETTE)
    paths_a = sorted((tmp_path / "a").iterdir())
    paths_b = sorted((tmp_path / "b").iterdir())
    stack_a, stack_b = read_frames(tmp_path / "a"), read_frames(tmp_path / "b")
    mask = labels(shape, 2, 55, np.uint8).astype(bool)
    for options in ({}, {"ignore_a": [0, 61], "ignore_b": 3, "mask": mask}):
        got = count_files(paths_a, paths_b, threads=threads, **options)
        assert_same_tables(got, segconsist.overlap_frames(stack_a, stack_b, **options))
    # Some file that only tifffile reads: the same tables through the Python readers.
    tifffile.imwrite(
        tmp_path / "rgb.tif", np.dstack([stack_b[2].astype(np.uint8)] * 3), photometric="rgb"
    )
    paths_b[2] = tmp_path / "rgb.tif"
    want = segconsist.overlap_frames(stack_a, stack_b, ignore_b=[7])
    assert_same_tables(count_files(paths_a, paths_b, ignore_b=[7], threads=threads), want)


def test_count_files_errors_name_file_and_frame(tmp_path):
    for k in range(3):
        Image.fromarray(labels((20, 30), 300, k)).save(tmp_path / f"a{k:03d}.png")
    Image.fromarray(labels((30, 20), 300, 9)).save(tmp_path / "odd.png")
    a = sorted(tmp_path.glob("a*.png"))
    with pytest.raises(FrameReadError) as caught:
        count_files(a, [a[0], a[1], tmp_path / "odd.png"], numbers=[5, 6, 7])
    assert str(caught.value) == (
        f"frames of different shapes: {a[2]} (frame 7) is (20, 30), {tmp_path / 'odd.png'} "
        "(frame 7) is (30, 20)"
    )
    with pytest.raises(FrameReadError, match=r"missing\.png \(frame 1\): cannot read the PNG"):
        count_files(a[:2], [a[0], tmp_path / "missing.png"])
    with pytest.raises(FrameReadError, match=r"a000\.png \(frame 0\): the mask has 12 pixels"):
        count_files(a, a, mask=np.ones((3, 4), bool))
    with pytest.raises(ValueError, match="3 files of A but 2 of B"):
        count_files(a, a[:2])
    assert len(count_files([], [])) == 0


@pytest.mark.parametrize("threads", [0, segconsist._core.MAX_THREADS + 1, 10**9])
def test_decoders_take_the_kernels_thread_bound(tmp_path, threads):
    # the decoders built a pool of `threads` threads per call, with no upper bound
    from PIL import Image

    from segconsist import _core

    path = tmp_path / "f1.png"
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(path)
    bound = f"between 1 and {_core.MAX_THREADS}"
    with pytest.raises(ValueError, match=bound):
        _core.decode_frames([str(path)] * 2, [None, None], ["a", "b"], threads)
    with pytest.raises(ValueError, match=bound):
        read_frames(tmp_path, threads=threads)
    with pytest.raises(ValueError, match=bound):
        count_files([path, path], [path, path], threads=threads)
