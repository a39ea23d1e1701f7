"""Fuzzing the Rust decoders against the references: PNG against Pillow, TIFF against tifffile.

Valid files of every kind the decoders meet are built and then mutated (bytes flipped, cut,
inserted; PNG chunk CRCs recomputed so that a change reaches the zlib stream; TIFF segment
offsets and byte counts forged). For each file the Rust decoder (``decoder="rust"``) and the
reference path (``decoder="pillow"``: Pillow or tifffile, with segconsist's checks on what
they return) must give the same array or both refuse it with a FrameReadError. Allowed
disagreements, and only these:

- the Rust decoder declines a file it does not handle (``decoder='rust'; Pillow or tifffile
  may read it``): ``"auto"`` then reads it with the reference;
- the Rust decoder refuses what the reference reads (it is stricter, never wrong). Seen in
  the fuzz runs: an LZW segment without its end code, a segment running past the end of the
  file, more segment offsets than segments, a byte count past the tiff crate's limit, and a
  lone uncompressed strip shorter than the image, which tifffile reads past its byte count;
- PNG: an ancillary chunk with a bad CRC: Pillow refuses the file, the Rust decoder reads it
  (the chunk is skipped; the image data are checked by their own CRC and Adler-32);
- TIFF: a compressed segment that decodes to more bytes than its rows: imagecodecs refuses
  it, the Rust decoder ignores the excess (as both PNG paths ignore data past the last row);
  and a compressed tile whose stream ends inside the padding rows below the image: tifffile
  wants the whole tile, the Rust decoder reads the rows the image has;
- TIFF: a segment of byte count 0 but a non-zero offset is sparse (zeros) for both, but
  tifffile 2026.3 then misplaces the segments after it; the reference is then tifffile on
  the same file with that offset set to 0, which it reads right.

Found by earlier 10,000-example runs and fixed (each has a crafted test in
test_decode_stream_end.py or test_decode_hardening.py): the png and tiff crates stopped
decompressing at the last pixel, so a wrong Adler-32 or an invalid LZW code after it went
unseen (the Rust decoder now reads every stream to its end); a PNG chunk whose type is not
four letters; a lone uncompressed TIFF strip of byte count 0, which tifffile reads from its
offset (both now refused by the Rust decoder); a forged tile size, now refused by both
decoders before decoding. The suite's budget is derandomized so that
the same examples run every time.

Memory stays bounded: both decoders run with ``max_pixels=2**16`` and must refuse any header
that claims more, before decoding.

The number of examples per format is ``SEGCONSIST_FUZZ_EXAMPLES`` (default 200); the
``fuzz`` profile of the issue's check is ``SEGCONSIST_FUZZ_EXAMPLES=10000``.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
tifffile = pytest.importorskip("tifffile")
pytest.importorskip("PIL")

from hypothesis import HealthCheck, assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from segconsist.io import FrameReadError, read_frames  # noqa: E402

EXAMPLES = int(os.environ.get("SEGCONSIST_FUZZ_EXAMPLES", "200"))
MAX_PIXELS = 2**16
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    # The suite's budget is the same examples every run; a larger budget explores anew.
    derandomize=EXAMPLES <= 1000,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
DECLINED = "Pillow or tifffile may read it"

# (colour type, bit depths, channels) of PNG
PNG_KINDS = [(0, (1, 2, 4, 8, 16), 1), (3, (1, 2, 4, 8), 1), (2, (8, 16), 3), (4, (8, 16), 2)]
PNG_KINDS.append((6, (8, 16), 4))


def chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def chunks_of(data: bytes):
    """(start, length, kind) of each whole chunk after the signature."""
    position = 8
    while position + 12 <= len(data):
        length, kind = struct.unpack(">I4s", data[position : position + 8])
        if position + 12 + length > len(data):
            return
        yield position, length, kind
        position += 12 + length


def recompute_crcs(data: bytes) -> bytes:
    out = bytearray(data)
    for start, length, kind in chunks_of(data):
        body = data[start + 8 : start + 8 + length]
        struct.pack_into(">I", out, start + 8 + length, zlib.crc32(kind + body))
    return bytes(out)


def bad_ancillary_crc(data: bytes) -> bool:
    for start, length, kind in chunks_of(data):
        stored = struct.unpack(">I", data[start + 8 + length : start + 12 + length])[0]
        if kind[0] & 0x20 and zlib.crc32(data[start + 4 : start + 8 + length]) != stored:
            return True
    return False


def scanlines(draw, width: int, height: int, bits: int, interlace: int) -> bytes:
    """Filtered scanlines of random content (every byte string of the right size is valid)."""
    passes = [(0, 1, 0, 1)]
    if interlace:
        passes = [(0, 8, 0, 8), (4, 8, 0, 8), (0, 4, 4, 8), (2, 4, 0, 4), (0, 2, 2, 4)]
        passes += [(1, 2, 0, 2), (0, 1, 1, 2)]
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    levels = draw(st.integers(1, 6))  # few distinct bytes, as in label images
    out = bytearray()
    for x0, dx, y0, dy in passes:
        columns, rows = -(-(width - x0) // dx), -(-(height - y0) // dy)
        if columns <= 0 or rows <= 0:
            continue
        line = (columns * bits + 7) // 8
        for _ in range(rows):
            out.append(int(rng.integers(0, 5)))
            out += rng.integers(0, levels, line, dtype=np.uint8).tobytes()
    return bytes(out)


@st.composite
def png_files(draw) -> bytes:
    colour, depths, channels = draw(st.sampled_from(PNG_KINDS))
    depth = draw(st.sampled_from(depths))
    big = draw(st.integers(0, 9)) == 0  # now and then a header claiming a huge image
    width = draw(st.integers(1, 70000 if big else 40))
    height = draw(st.integers(1, 70000 if big else 40))
    interlace = draw(st.integers(0, 1))
    header = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, interlace)
    body = chunk(b"IHDR", header)
    if colour == 3:
        body += chunk(b"PLTE", bytes(k % 256 for k in range(3 * draw(st.integers(1, 256)))))
    if draw(st.booleans()):
        body += chunk(b"tEXt", b"Comment\0fuzz")
    raw = b"" if big else scanlines(draw, width, height, depth * channels, interlace)
    data = zlib.compress(raw, draw(st.integers(0, 9)))
    cut = draw(st.integers(1, 3))
    pieces = [data[k * len(data) // cut : (k + 1) * len(data) // cut] for k in range(cut)]
    body += b"".join(chunk(b"IDAT", piece) for piece in pieces)
    return b"\x89PNG\r\n\x1a\n" + body + chunk(b"IEND", b"")


@st.composite
def mutated(draw, files, fix=None) -> bytes:
    data = bytearray(draw(files))
    for _ in range(draw(st.integers(0, 3))):
        action = draw(st.sampled_from(["flip", "cut", "insert", "delete"]))
        where = draw(st.integers(0, max(len(data) - 1, 0)))
        if action == "flip" and data:
            data[where] ^= draw(st.integers(1, 255))
        elif action == "cut":
            del data[where:]
        elif action == "insert":
            data[where:where] = draw(st.binary(min_size=1, max_size=8))
        elif action == "delete":
            del data[where : where + draw(st.integers(1, 8))]
    data = bytes(data)
    if fix is not None and draw(st.booleans()):
        data = fix(data)
    return data


def tiff_segments(data: bytes, draw) -> bytes:
    """Forge the first page's segment offsets and byte counts: zero (sparse) or smaller."""
    try:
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
            places = [
                (tags[name].valueoffset, tags[name].dtype, tags[name].count) for name in names
            ]
    except Exception:
        return data
    out = bytearray(data)
    for (where, dtype, count), forged in zip(places, draw(st.tuples(st.booleans(), st.booleans()))):
        if not forged:
            continue
        size = {3: 2, 4: 4, 16: 8}.get(int(dtype), 4)
        code = {2: "<H", 4: "<I", 8: "<Q"}[size]
        k = draw(st.integers(0, count - 1))
        if where + (k + 1) * size <= len(out):
            struct.pack_into(code, out, where + k * size, draw(st.sampled_from([0, 1, 5])))
    return bytes(out)


def tiff_compressions():
    kinds = [None, "zlib"]
    try:
        import imagecodecs  # noqa: F401  tifffile encodes LZW and PackBits with it

        kinds += ["lzw", "packbits"]
    except ImportError:
        pass
    return kinds


@st.composite
def tiff_files(draw) -> bytes:
    dtype = np.dtype(draw(st.sampled_from(["u1", "u2", "u4", "i1", "i2", "i4", ">u2", ">i4"])))
    height, width = draw(st.integers(1, 40)), draw(st.integers(1, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    values = rng.integers(0, draw(st.integers(1, 100)), (height, width)).astype(dtype)
    options: dict = dict(compression=draw(st.sampled_from(tiff_compressions())))
    if draw(st.booleans()):
        options["tile"] = (16, 16)
    else:
        options["rowsperstrip"] = draw(st.integers(1, height))
    if options["compression"] == "zlib" and draw(st.booleans()):
        options["predictor"] = True
    buffer = io.BytesIO()
    tifffile.imwrite(buffer, values, **options)
    data = buffer.getvalue()
    if draw(st.integers(0, 3)) == 0:
        data = tiff_segments(data, draw)
    return data


def decode(path: Path, decoder: str):
    """The frame, or the FrameReadError's message ("declined: ..." when the Rust decoder
    defers to the reference)."""
    try:
        return read_frames(path.parent, decoder=decoder, threads=1, max_pixels=MAX_PIXELS)[0]
    except FrameReadError as error:
        declined = decoder == "rust" and DECLINED in str(error)
        return ("declined: " if declined else "refused: ") + str(error)


def claimed_pixels(path: Path) -> int:
    data = path.read_bytes()
    if path.suffix == ".png" and len(data) >= 24 and data[12:16] == b"IHDR":
        width, height = struct.unpack(">II", data[16:24])
        return width * height
    return 0


def check_agreement(path: Path) -> None:
    rust, reference = decode(path, "rust"), decode(path, "pillow")
    if claimed_pixels(path) > MAX_PIXELS:
        assert isinstance(rust, str) and isinstance(reference, str), "a huge header was read"
    if path.suffix == ".tif" and isinstance(rust, np.ndarray) and _sparse_with_offset(path):
        reference = _reference_of_sparse(path)
    if isinstance(rust, np.ndarray) and isinstance(reference, np.ndarray):
        assert rust.dtype == reference.dtype and rust.shape == reference.shape
        np.testing.assert_array_equal(rust, reference)
        return
    if isinstance(rust, str):
        return  # the Rust decoder defers or refuses: it is stricter, never wrong
    if path.suffix == ".png" and bad_ancillary_crc(path.read_bytes()):
        return  # the Rust decoder skips the chunk; Pillow refuses the file
    if path.suffix == ".tif" and any(word in reference for word in EXCESS):
        return  # a segment inflating to more than its rows; the Rust decoder ignores the rest
    if path.suffix == ".tif" and "corrupted tile" in reference and _compressed(path):
        return  # a tile's stream ending in its padding rows, which the Rust decoder never needs
    raise AssertionError(f"the Rust decoder gives {_what(rust)}, the reference {_what(reference)}")


#: How imagecodecs says a segment decodes to more bytes than its rows take.
EXCESS = ("OUTPUT_TOO_SMALL", "INSUFFICIENT_SPACE")


def _segment_tags(data: bytes):
    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tiff:
            page = tiff.pages[0]
            names = (
                ("TileOffsets", "TileByteCounts")
                if page.is_tiled
                else (
                    "StripOffsets",
                    "StripByteCounts",
                )
            )
            return [page.tags[name] for name in names]
    except Exception:
        return None


def _compressed(path: Path) -> bool:
    with tifffile.TiffFile(path) as tiff:
        return int(tiff.pages[0].compression) != 1


def _sparse_with_offset(path: Path) -> bool:
    tags = _segment_tags(path.read_bytes())
    if tags is None:
        return False
    return any(o and not c for o, c in zip(_values(tags[0]), _values(tags[1])))


def _values(tag) -> list[int]:
    value = tag.value
    return list(value) if isinstance(value, (tuple, list)) else [value]


def _reference_of_sparse(path: Path):
    """tifffile (2026.3) misplaces the segments after one of byte count 0 but a non-zero
    offset; with that offset set to 0 too (the same sparse segment) it reads them right.
    Where the offset to set lies inside a segment's data (a mutated file whose segments
    overlap its own tags), setting it would change pixels: then tifffile's own reading is the
    reference if no segment with data follows the sparse one, and the case is left out if one
    does."""
    data = bytearray(path.read_bytes())
    offsets, counts = _segment_tags(bytes(data))
    size = {3: 2, 4: 4, 16: 8}.get(int(offsets.dtype), 4)
    code = ("<" if data[:2] == b"II" else ">") + {2: "H", 4: "I", 8: "Q"}[size]
    pairs = list(zip(_values(offsets), _values(counts)))
    sparse = [k for k, (o, c) in enumerate(pairs) if o and not c and len(pairs) > 1]
    inside = [
        k
        for k in sparse
        for o, c in pairs
        if o <= offsets.valueoffset + k * size < o + c
        or o < offsets.valueoffset + (k + 1) * size <= o + c
    ]
    if inside:
        assume(all(not c for _, c in pairs[min(sparse) :]))
        return decode(path, "pillow")
    for k in sparse:
        struct.pack_into(code, data, offsets.valueoffset + k * size, 0)
    patched = path.with_name("patched")
    patched.mkdir(exist_ok=True)
    (patched / "f0.tif").write_bytes(bytes(data))
    return decode(patched / "f0.tif", "pillow")


def _what(result) -> str:
    return result if isinstance(result, str) else f"a {result.dtype} array {result.shape}"


@pytest.fixture
def frame_path(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    return folder


@FUZZ
@given(data=mutated(png_files(), fix=recompute_crcs))
@pytest.mark.slow
def test_png_rust_decoder_agrees_with_pillow(frame_path, data):
    path = frame_path / "f0.png"
    path.write_bytes(data)
    check_agreement(path)


@FUZZ
@given(data=mutated(tiff_files()))
@pytest.mark.slow
def test_tiff_rust_decoder_agrees_with_tifffile(frame_path, data):
    path = frame_path / "f0.tif"
    path.write_bytes(data)
    check_agreement(path)
