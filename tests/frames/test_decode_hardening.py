"""The decoders never return a frame that is not the file's content: sparse TIFF segments,
short strips, extra samples, zlib checksums, truncated and animated PNGs, forged sizes, and the
frame numbers and ignore values at the edges of int64. Every file is made here."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path

import numpy as np
import pytest

import segconsist
from segconsist.io import FrameReadError, count_files, open_frames, read_frames

tifffile = pytest.importorskip("tifffile")
Image = pytest.importorskip("PIL.Image")

DECODERS = ("auto", "rust", "pillow")


# -- crafting files --------------------------------------------------------------------------


def chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def png_file(
    pixels: np.ndarray,
    *,
    idat: bytes | None = None,
    end: bool = True,
    extra: bytes = b"",
    level: int = 6,
) -> bytes:
    """An 8-bit grey PNG of ``pixels``; ``idat`` replaces the image data, ``extra`` goes
    between IHDR and IDAT."""
    height, width = pixels.shape
    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    raw = b"".join(b"\0" + row.tobytes() for row in pixels.astype(np.uint8))
    data = zlib.compress(raw, level) if idat is None else idat
    body = chunk(b"IHDR", header) + extra + chunk(b"IDAT", data)
    return b"\x89PNG\r\n\x1a\n" + body + (chunk(b"IEND", b"") if end else b"")


def frame_folder(tmp_path: Path, files: dict[str, bytes], name: str = "frames") -> Path:
    folder = tmp_path / name
    folder.mkdir()
    for file, data in files.items():
        (folder / file).write_bytes(data)
    return folder


def labels(height: int = 13, width: int = 8) -> np.ndarray:
    return (np.arange(height * width).reshape(height, width) % 5).astype(np.uint8)


def read_with(folder: Path, decoder: str) -> np.ndarray:
    return read_frames(folder, decoder=decoder, threads=1)


def patch_tags(data: bytes, offsets: dict[int, int], counts: dict[int, int]) -> bytes:
    """The TIFF ``data`` with the segment offsets and byte counts of page 0 set as given."""
    import io

    out = bytearray(data)
    with tifffile.TiffFile(io.BytesIO(data)) as tiff:
        page = tiff.pages[0]
        tags = page.tags
        names = (
            ("TileOffsets", "TileByteCounts")
            if page.is_tiled
            else (
                "StripOffsets",
                "StripByteCounts",
            )
        )
        for name, values in zip(names, (offsets, counts)):
            tag = tags[name]
            size = {3: 2, 4: 4, 16: 8}[tag.dtype]
            code = {2: "<H", 4: "<I", 8: "<Q"}[size]
            where = tag.valueoffset
            for k, value in values.items():
                struct.pack_into(code, out, where + k * size, value)
    return bytes(out)


def tiff_bytes(array: np.ndarray, **options) -> bytes:
    import io

    buffer = io.BytesIO()
    tifffile.imwrite(buffer, array, **options)
    return buffer.getvalue()


# -- 1. sparse TIFF segments, short strips -------------------------------------------------


@pytest.mark.parametrize("compression", [None, "zlib"])
@pytest.mark.parametrize("layout", ["strips", "tiles"])
def test_sparse_tiff_segments_are_zeros(tmp_path, compression, layout):
    values = (np.arange(32 * 32).reshape(32, 32) % 2 + 1).astype(np.uint16)
    options = dict(compression=compression)
    options.update(dict(tile=(16, 16)) if layout == "tiles" else dict(rowsperstrip=8))
    data = patch_tags(tiff_bytes(values, **options), {1: 0, 2: 0}, {1: 0, 2: 0})
    folder = frame_folder(tmp_path, {"f0.tif": data})
    want = tifffile.imread(folder / "f0.tif")
    assert want.sum() < values.sum()  # tifffile reads the two segments as zeros
    for decoder in DECODERS:
        got = read_with(folder, decoder)
        np.testing.assert_array_equal(got[0], want, err_msg=decoder)
    tables = count_files([folder / "f0.tif"], [folder / "f0.tif"])
    assert sorted(tables[0].labels_a.tolist()) == [0, 1, 2]


def test_too_small_strip_byte_counts_are_refused(tmp_path):
    values = (np.arange(32 * 32).reshape(32, 32) % 7).astype(np.uint8)
    data = patch_tags(tiff_bytes(values, rowsperstrip=8), {}, {3: 100})
    folder = frame_folder(tmp_path, {"f0.tif": data})
    with pytest.raises(tifffile.TiffFileError, match="corrupted strip"):
        tifffile.imread(folder / "f0.tif")  # the reference refuses it too
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"f0\.tif \(frame 0\)"):
            read_with(folder, decoder)


# -- 4. extra samples ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "shape, options",
    [
        ((2, 16, 16), dict(photometric="minisblack", planarconfig="separate")),
        ((16, 16, 4), dict(photometric="minisblack", planarconfig="contig")),
        ((16, 16, 4), dict(photometric="rgb", extrasamples=["unspecified"])),
    ],
)
def test_tiff_of_several_label_planes_is_refused(tmp_path, shape, options):
    values = (np.arange(np.prod(shape)).reshape(shape) % 9).astype(np.uint8)
    folder = frame_folder(tmp_path, {"f3.tif": tiff_bytes(values, **options)})
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"f3\.tif \(frame 3\).*samples"):
            read_with(folder, decoder)


def test_grey_and_rgb_with_alpha_still_read(tmp_path):
    grey = labels(16, 16)
    rgba = np.dstack([grey, grey, grey, np.full_like(grey, 255)])
    grey_alpha = np.dstack([grey, np.full_like(grey, 255)])
    for name, values in (("rgba", rgba), ("grey-alpha", grey_alpha)):
        options = dict(photometric="rgb") if name == "rgba" else dict(extrasamples=["unassalpha"])
        folder = frame_folder(tmp_path, {"f0.tif": tiff_bytes(values, **options)}, name=name)
        for decoder in ("auto", "pillow"):
            np.testing.assert_array_equal(read_with(folder, decoder)[0], grey)
        with pytest.raises(FrameReadError, match="decoder='rust'; Pillow or tifffile may read it"):
            read_with(folder, "rust")


# -- 2, 3. PNG checksums and truncation ------------------------------------------------------


def test_png_adler32_is_checked(tmp_path):
    pixels = labels(8, 8)
    stored = bytearray(zlib.compress(b"".join(b"\0" + r.tobytes() for r in pixels), 0))
    stored[20] ^= 6  # a pixel byte of the stored block; the chunk CRC is recomputed
    folder = frame_folder(tmp_path, {"f0.png": png_file(pixels, idat=bytes(stored))})
    with pytest.raises(OSError):
        with Image.open(folder / "f0.png") as image:
            image.load()
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"f0\.png \(frame 0\): cannot read the PNG"):
            read_with(folder, decoder)


def _truncated_cases(pixels):
    raw = b"".join(b"\0" + row.tobytes() for row in pixels)
    whole = png_file(pixels)
    return {
        "five of 13 rows": png_file(pixels, idat=zlib.compress(raw[: 5 * (1 + pixels.shape[1])])),
        "no IEND": png_file(pixels, end=False),
        "cut before IEND": whole[: len(whole) - 8],
    }


@pytest.mark.parametrize("case", ["five of 13 rows", "no IEND", "cut before IEND"])
def test_every_decoder_refuses_a_truncated_png(tmp_path, case):
    data = _truncated_cases(labels())[case]
    folder = frame_folder(tmp_path, {"f0.png": data})
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"f0\.png \(frame 0\)"):
            read_with(folder, decoder)


def test_interlaced_png_passes_the_stream_check(tmp_path):
    from segconsist._frames.decoding import _check_png_stream

    pixels = labels(13, 11)
    path = tmp_path / "i.png"
    Image.fromarray(pixels).save(path, interlace=1)  # Pillow writes no interlace; fine either way
    _check_png_stream(path, "i")
    for height, width in [(1, 1), (3, 2), (9, 17)]:
        data = png_file(labels(height, width))
        path.write_bytes(data)
        _check_png_stream(path, "i")


def test_animated_png_is_refused(tmp_path):
    frames = [Image.fromarray(labels() * k) for k in (1, 2, 3)]
    folder = tmp_path / "frames"
    folder.mkdir()
    frames[0].save(folder / "f0.png", save_all=True, append_images=frames[1:])
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"f0\.png \(frame 0\): an animated PNG of 3"):
            read_with(folder, decoder)


def test_bad_ancillary_crc_does_not_fail_the_probe_with_the_rust_decoder(tmp_path):
    pixels = labels()
    text = chunk(b"tEXt", b"Comment\0hello")
    bad = text[:-4] + bytes(b ^ 0xFF for b in text[-4:])
    folder = frame_folder(tmp_path, {"f0.png": png_file(pixels, extra=bad)})
    source = open_frames(folder, decoder="rust")
    assert source.shape == pixels.shape and source.dtype == np.uint8
    np.testing.assert_array_equal(source.read(0), pixels)
    with pytest.raises(FrameReadError, match=r"f0\.png \(frame 0\)"):
        open_frames(folder, decoder="pillow").read(0)


# -- 7. forged sizes ---------------------------------------------------------------------------


def bomb() -> bytes:
    header = struct.pack(">IIBBBBB", 65535, 65535, 8, 0, 0, 0, 0)
    data = zlib.compress(b"\0" * 1000)
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", data) + chunk(b"IEND", b"")
    )


def test_max_pixels_refuses_before_decoding(tmp_path):
    folder = frame_folder(tmp_path, {"f0.png": bomb()})
    assert len(bomb()) < 200
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"f0\.png \(frame 0\).*65535 x 65535.*max_pixels"):
            read_with(folder, decoder)
    small = frame_folder(tmp_path, {"f0.png": png_file(labels())}, name="small")
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"8 x 13 pixels, more than max_pixels=100"):
            read_frames(small, decoder=decoder, max_pixels=100)
        assert read_frames(small, decoder=decoder, max_pixels=104).shape == (1, 13, 8)
    tiff = frame_folder(tmp_path, {"f0.tif": tiff_bytes(labels())}, name="tiff")
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"max_pixels=100"):
            read_frames(tiff, decoder=decoder, max_pixels=100)
    stack = tmp_path / "stack.tif"
    tifffile.imwrite(stack, np.stack([labels()] * 2))
    with pytest.raises(FrameReadError, match=r"page 1 \(frame 1\).*max_pixels=100"):
        open_frames(stack, max_pixels=100).read(1)
    with pytest.raises(FrameReadError, match=r"max_pixels=100"):
        count_files([small / "f0.png"], [small / "f0.png"], max_pixels=100)
    with pytest.raises(ValueError, match="max_pixels=0"):
        open_frames(small, max_pixels=0)
    with pytest.raises(TypeError, match="max_pixels= does not apply"):
        open_frames(np.zeros((2, 3, 3), np.uint8), max_pixels=10)


@pytest.mark.slow
def test_the_bomb_costs_little_memory(tmp_path):
    folder = frame_folder(tmp_path, {f"f{k}.png": bomb() for k in range(4)})
    script = textwrap.dedent(
        f"""
        import resource
        from segconsist.io import FrameReadError, read_frames
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        for decoder in ("rust", "auto", "pillow"):
            try:
                read_frames({str(folder)!r}, decoder=decoder, threads=2)
            except FrameReadError:
                pass
            else:
                raise SystemExit("the bomb was read")
        print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) < 100 * 1024  # KiB: under 100 MB


# -- 5, 6. the edges of int64 ----------------------------------------------------------------


def test_uint64_ignore_values_past_int64(tmp_path):
    big = 2**63 + 5
    frame = np.zeros((10, 10), np.uint64)
    frame[:5] = big
    frame[5:] = 3
    folder = tmp_path / "a"
    folder.mkdir()
    tifffile.imwrite(folder / "f0.tif", frame)
    tables = count_files([folder / "f0.tif"], [folder / "f0.tif"], ignore_a=[big])
    assert tables[0].n_pixels == 50
    stack = np.stack([frame, frame])
    comparison = segconsist.compare(stack, stack.astype(np.int64) % 7, ignore_a=[big], report=False)
    assert set(comparison.table["object"].tolist()) == {3}


def test_frame_numbers_past_int64_are_errors_naming_the_file(tmp_path):
    folder = frame_folder(tmp_path, {"f99999999999999999999.png": png_file(labels())})
    with pytest.raises(FrameReadError, match=r"f99999999999999999999\.png is numbered"):
        open_frames(folder)
    edge = frame_folder(
        tmp_path, {f"f{2**63 - 1}.png": png_file(labels()), "f3.png": png_file(labels())}, "edge"
    )
    assert open_frames(edge).numbers.tolist() == [3, 2**63 - 1]
    with pytest.raises(FrameReadError, match=r"offset=1 takes frame numbers past the 64-bit"):
        open_frames(edge, offset=1)
    with pytest.raises(FrameReadError, match=r"offset=-9223372036854775812 takes"):
        open_frames(edge, offset=-(2**63) - 4)
    assert open_frames(edge, offset=-3).numbers.tolist() == [0, 2**63 - 4]
    assert open_frames(edge, offset=-(2**63) - 3).numbers.tolist() == [-(2**63), -4]


# -- 12. folders -------------------------------------------------------------------------------


@pytest.mark.skipif(not hasattr(os, "symlink"), reason="no symbolic links")
def test_links_that_cannot_be_followed_are_named(tmp_path):
    folder = frame_folder(tmp_path, {"f0.png": png_file(labels())})
    os.symlink(folder / "f2.png", folder / "f1.png")  # leads nowhere
    with pytest.raises(FrameReadError, match=r"f1\.png is a link that cannot be followed"):
        open_frames(folder)
    (folder / "f1.png").unlink()
    os.symlink(folder / "f3.png", folder / "f2.png")
    os.symlink(folder / "f2.png", folder / "f3.png")  # a loop
    with pytest.raises(FrameReadError, match=r"f[23]\.png is a link that cannot be followed"):
        open_frames(folder)
    (folder / "f2.png").unlink()
    (folder / "f3.png").unlink()
    os.symlink(folder / "f0.png", folder / "f5.png")
    assert open_frames(folder).numbers.tolist() == [0, 5]


# -- found by the 10,000-example fuzz run ------------------------------------------------------


def test_a_chunk_not_named_by_four_letters_is_refused(tmp_path):
    text = chunk(b"tEX|", b"Comment\0fuzz")  # ancillary by its first letter, but not a name
    folder = frame_folder(tmp_path, {"f0.png": png_file(labels(), extra=text)})
    with pytest.raises(Exception, match="cannot identify"):
        Image.open(folder / "f0.png")
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"f0\.png \(frame 0\)"):
            read_with(folder, decoder)


@pytest.mark.parametrize("offset, count", [(0, 0), (None, 0)])
def test_a_lone_uncompressed_strip_of_byte_count_0_is_refused(tmp_path, offset, count):
    values = labels(4, 4) + 1
    data = tiff_bytes(values, rowsperstrip=4)
    patched = patch_tags(data, {} if offset is None else {0: offset}, {0: count})
    folder = frame_folder(tmp_path, {"f0.tif": patched})
    # tifffile reads the bytes at the offset (the header when it is 0); GDAL would say zeros.
    assert tifffile.imread(folder / "f0.tif").shape == (4, 4)
    for decoder in ("auto", "rust"):
        with pytest.raises(FrameReadError, match=r"f0\.tif \(frame 0\).*the one segment"):
            read_with(folder, decoder)


def test_a_forged_tile_size_is_refused_before_decoding(tmp_path):
    import io

    data = tiff_bytes(labels(16, 16), tile=(16, 16), compression="zlib")
    with tifffile.TiffFile(io.BytesIO(data)) as tiff:
        tag = tiff.pages[0].tags["TileLength"]
        where, code = tag.valueoffset, "<I" if int(tag.dtype) == 4 else "<H"
    forged = bytearray(data)
    struct.pack_into(code, forged, where, 16 * 4096)  # a 16 x 65536 tile for a 16 x 16 image
    folder = frame_folder(tmp_path, {"f0.tif": bytes(forged)})
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=r"f0\.tif \(frame 0\).*max_pixels"):
            read_frames(folder, decoder=decoder, threads=1, max_pixels=2**16)
