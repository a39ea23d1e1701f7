"""The compressed data after the last pixel are checked too: a PNG's zlib stream must run
intact to its end (Adler-32 included) and a TIFF's LZW segment must hold no invalid code,
even when every row was decoded before the fault (the fuzz findings of issue 19). Pillow and
tifffile refuse such files; so does every decoder of segconsist. Every file is made here."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from segconsist.io import FrameReadError, read_frames

tifffile = pytest.importorskip("tifffile")
pytest.importorskip("PIL")

DECODERS = ("auto", "rust", "pillow")


def chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def png_of_pieces(width: int, height: int, pieces: list[bytes], *, interlace: int = 0) -> bytes:
    """An 8-bit grey PNG whose image data are ``pieces``, one IDAT chunk each."""
    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, interlace)
    body = chunk(b"IHDR", header) + b"".join(chunk(b"IDAT", piece) for piece in pieces)
    return b"\x89PNG\r\n\x1a\n" + body + chunk(b"IEND", b"")


def scanlines(width: int, height: int, *, interlace: int = 0) -> bytes:
    """Filtered scanlines of every filter type (bytes 0..4 are valid filter bytes too)."""
    from segconsist._frames.decoding import _png_data_size

    size = _png_data_size((width, height, 8, 0, 0, 0, interlace))
    return (np.arange(size) * 7 % 5).astype(np.uint8).tobytes()


def refused_by_zlib(pieces: list[bytes]) -> None:
    """The reference: zlib refuses the image data (Pillow itself stops at the last row, but
    segconsist's Pillow path inflates the stream to its end as zlib does)."""
    inflater = zlib.decompressobj()
    with pytest.raises(zlib.error):
        inflater.decompress(b"".join(pieces))
        if not inflater.eof:
            raise zlib.error("the stream does not end")


def refused_by_all(path: Path, reason: str) -> None:
    for decoder in DECODERS:
        with pytest.raises(FrameReadError, match=rf"(?i){path.name} \(frame 0\).*({reason})"):
            read_frames(path.parent, decoder=decoder, threads=1)


def write(tmp_path: Path, name: str, data: bytes) -> Path:
    folder = tmp_path / name
    folder.mkdir()
    path = folder / "f0.png"
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("interlace", [0, 1])
def test_a_wrong_adler32_after_the_last_row_is_refused(tmp_path, interlace):
    raw = scanlines(9, 7, interlace=interlace)
    right = zlib.compress(raw, 9)
    wrong = right[:-1] + bytes([right[-1] ^ 0x5A])
    # The checksum alone in the last IDAT chunk: every row is decoded before it.
    path = write(
        tmp_path, "adler", png_of_pieces(9, 7, [wrong[:-4], wrong[-4:]], interlace=interlace)
    )
    refused_by_zlib([wrong])
    refused_by_all(path, "checksum|adler|incorrect data check")
    path.write_bytes(png_of_pieces(9, 7, [right[:-4], right[-4:]], interlace=interlace))
    for decoder in DECODERS:  # the same file with the right checksum reads
        assert read_frames(path.parent, decoder=decoder, threads=1).shape == (1, 7, 9)


def test_a_broken_end_of_the_deflate_stream_is_refused(tmp_path):
    raw = scanlines(12, 5)
    packer = zlib.compressobj(6)
    head = packer.compress(raw) + packer.flush(zlib.Z_SYNC_FLUSH)  # every row, byte-aligned
    # A final block of the reserved type 3 where the stream's last block should be.
    tail = b"\x07\x00\x00\x00\x00\x00"
    path = write(tmp_path, "end", png_of_pieces(12, 5, [head, tail]))
    refused_by_zlib([head, tail])
    refused_by_all(path, "invalid|corrupt|block type")


def test_a_stream_without_its_end_is_refused(tmp_path):
    raw = scanlines(12, 5)
    packer = zlib.compressobj(6)
    head = packer.compress(raw) + packer.flush(zlib.Z_SYNC_FLUSH)  # no final block, no checksum
    path = write(tmp_path, "open", png_of_pieces(12, 5, [head]))
    refused_by_zlib([head])
    refused_by_all(path, "truncated|end|insufficient")


def lzw_literals(data: np.ndarray, extra: tuple[int, ...] = ()) -> bytes:
    """TIFF LZW (MSB first, 9-bit codes) of ``data`` as one literal code a byte, after a clear
    code, then the codes ``extra`` and the end code. The table stays under 511 entries, so
    every code takes 9 bits."""
    assert data.size < 250
    codes = [256, *data.ravel().tolist(), *extra, 257]
    bits = "".join(format(code, "09b") for code in codes)
    bits += "0" * (-len(bits) % 8)
    return int(bits, 2).to_bytes(len(bits) // 8, "big")


def tiff_of_segment(
    width: int, height: int, segment: bytes, *, tile: int = 0, compression: int = 5
) -> bytes:
    """A little-endian 8-bit grey TIFF of one strip, or of one ``tile`` x ``tile`` tile, LZW
    (5) or Deflate (8) compressed."""
    layout = [(278, 3, height)]  # RowsPerStrip
    if tile:
        layout = [(322, 3, tile), (323, 3, tile)]  # TileWidth, TileLength
    places = (324, 325) if tile else (273, 279)  # the segment's offset and byte count
    tags = [(256, 3, width), (257, 3, height), (258, 3, 8), (259, 3, compression), (262, 3, 1)]
    tags += [(277, 3, 1), *layout, (places[0], 4, 0), (places[1], 4, len(segment))]
    tags.sort()
    offset = 8 + 2 + 12 * len(tags) + 4
    ifd = struct.pack("<H", len(tags))
    for tag, kind, value in tags:
        value = offset if tag == places[0] else value
        packed = struct.pack("<HH", value, 0) if kind == 3 else struct.pack("<I", value)
        ifd += struct.pack("<HHI", tag, kind, 1) + packed
    ifd += struct.pack("<I", 0)
    return b"II*\0" + struct.pack("<I", 8) + ifd + segment


def refused_like_tifffile(folder: Path, reference: str, reason: str) -> None:
    """tifffile refuses the folder's file with ``reference`` in its message, and every decoder
    of segconsist refuses it with ``reason``."""
    with pytest.raises(Exception, match=reference):
        tifffile.imread(folder / "f0.tif")
    refused_by_all(folder / "f0.tif", reason)


def lzw_folder(tmp_path: Path, name: str, data: bytes) -> Path:
    folder = tmp_path / name
    folder.mkdir()
    (folder / "f0.tif").write_bytes(data)
    return folder


def test_an_invalid_lzw_code_in_a_tiles_padding_is_refused(tmp_path):
    imagecodecs = pytest.importorskip("imagecodecs")  # tifffile decodes LZW with it
    pixels = (np.arange(64).reshape(8, 8) % 6).astype(np.uint8)
    tile = np.zeros((16, 16), np.uint8)
    tile[:8, :8] = pixels
    encoded = imagecodecs.lzw_encode(tile.tobytes())
    whole = lzw_folder(tmp_path, "whole", tiff_of_segment(8, 8, encoded, tile=16))
    for decoder in DECODERS:
        np.testing.assert_array_equal(read_frames(whole, decoder=decoder, threads=1)[0], pixels)
    # The 8 rows of the image, then code 400 where the padding rows go (the table ends at
    # code 385 then): tifffile decodes the tile whole and refuses it; the tiff crate stopped
    # at the last pixel of the image.
    data = tiff_of_segment(8, 8, lzw_literals(tile[:8], [400]), tile=16)
    refused_like_tifffile(lzw_folder(tmp_path, "padding", data), "LZW_CORRUPT", "lzw|corrupt")


def test_an_lzw_strip_is_read_to_its_end_code(tmp_path):
    pytest.importorskip("imagecodecs")
    pixels = (np.arange(64).reshape(8, 8) % 6).astype(np.uint8)
    folder = lzw_folder(tmp_path, "strip", tiff_of_segment(8, 8, lzw_literals(pixels, [400])))
    # tifffile stops at the strip's last pixel and reads it; the Rust decoder refuses the
    # invalid code after it (stricter, never wrong), and so "auto" does.
    np.testing.assert_array_equal(tifffile.imread(folder / "f0.tif"), pixels)
    for decoder in ("auto", "rust"):
        with pytest.raises(FrameReadError, match=r"f0\.tif \(frame 0\).*corrupt LZW data"):
            read_frames(folder, decoder=decoder, threads=1)


def test_a_deflate_segment_is_inflated_to_its_end(tmp_path):
    pixels = (np.arange(64).reshape(8, 8) % 6).astype(np.uint8)
    packer = zlib.compressobj(6)
    head = packer.compress(pixels.tobytes()) + packer.flush(zlib.Z_SYNC_FLUSH)
    whole = zlib.compress(pixels.tobytes())
    cases = {
        "no last block": head,  # every pixel, but the stream never ends
        "wrong Adler-32": whole[:-1] + bytes([whole[-1] ^ 1]),
    }
    for case, segment in cases.items():
        folder = lzw_folder(tmp_path, case, tiff_of_segment(8, 8, segment, compression=8))
        refused_like_tifffile(folder, "BAD_DATA|DATA_ERROR", "deflate|Adler|truncated")


def test_a_packbits_run_cut_by_the_segment_end_is_refused(tmp_path):
    pytest.importorskip("imagecodecs")  # tifffile decodes PackBits with it
    pixels = (np.arange(64).reshape(8, 8) % 6).astype(np.uint8)
    # Each row one literal run of 8 bytes (header 7); then, after the last pixel, a literal
    # header asking for 4 bytes where the segment has 2 (the fuzz's finding: the tiff crate
    # stops at the last pixel and returned the frame).
    literal = b"".join(b"\x07" + row.tobytes() for row in pixels)
    whole = lzw_folder(tmp_path, "whole", tiff_of_segment(8, 8, literal, compression=32773))
    for decoder in DECODERS:
        np.testing.assert_array_equal(read_frames(whole, decoder=decoder, threads=1)[0], pixels)
    cut = tiff_of_segment(8, 8, literal + b"\x03\x01\x02", compression=32773)
    refused_like_tifffile(lzw_folder(tmp_path, "cut", cut), "INPUT_CORRUPT", "packbits|corrupt")
