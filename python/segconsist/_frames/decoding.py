"""Label image files to arrays, and pairs of them straight to their tables.

The Rust decoder (``segconsist._core``: PNG and integer TIFF) reads what it can; Pillow and
tifffile read the rest (``decoder="auto"``), everything (``"pillow"``) or nothing
(``"rust"``). Both give the same arrays and name the file and the frame in every error
(:class:`FrameReadError`). :func:`count_items` decodes and counts pairs of frames in one Rust
call, with no frame ever reaching Python. The frame sources of :mod:`segconsist.io` read
their files through these functions.
"""

from __future__ import annotations

import collections
import concurrent.futures
import math
import re
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import _core
from .._shared.errors import FrameReadError
from .._shared.threads import resolve_threads
from ..tables import FrameOverlaps, overlap_frames
from .source import as_labels

#: The frame number in a file name: its last run of digits.
LAST_DIGITS = re.compile(r"(\d+)(?!.*\d)")

#: The most pixels one frame may have unless ``max_pixels=`` says otherwise: Pillow's
#: decompression-bomb threshold (twice ``PIL.Image.MAX_IMAGE_PIXELS``, about 179 Mpx), so
#: that a forged header is refused before anything is allocated for it.
DEFAULT_MAX_PIXELS = 178_956_970


def read_ahead(
    function: Callable[[Any], Any],
    items: Iterable[Any],
    *,
    threads: int = 1,
    window: int = 2,
    name: str = "segconsist-read",
) -> Iterator[Any]:
    """``function(item)`` for each item, yielded in order, computed on ``threads`` worker
    threads at most ``window`` items ahead of the consumer (decoding releases the GIL).

    Closing the generator (or an error) cancels what has not started and waits for the rest.
    """
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=threads, thread_name_prefix=name)
    pending: collections.deque = collections.deque()
    try:
        for item in items:
            pending.append(pool.submit(function, item))
            if len(pending) >= window:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        # Reached on exhaustion, on an error and when the consumer stops early (close()).
        for future in pending:
            future.cancel()
        pool.shutdown(wait=True)


def read_image_file(
    path: Path, number: int, decoder: str = "auto", max_pixels: int = DEFAULT_MAX_PIXELS
) -> np.ndarray:
    if decoder != "pillow":
        items = [(str(path), None, f"{path} (frame {number})")]
        frame = rust_decode(items, 1, decoder, max_pixels)
        if frame is not None:
            return frame[0]
    if path.suffix.lower() == ".png":
        return _read_png(path, number, max_pixels)
    return _read_tiff_file(path, number, max_pixels)


def check_max_pixels(max_pixels: Any) -> int:
    """``max_pixels=`` checked: a positive integer (None for the default)."""
    if max_pixels is None:
        return DEFAULT_MAX_PIXELS
    if isinstance(max_pixels, bool) or not isinstance(max_pixels, (int, np.integer)):
        raise TypeError(f"max_pixels={max_pixels!r}: expected a positive integer")
    if not 1 <= int(max_pixels) < 2**63:
        raise ValueError(f"max_pixels={max_pixels}: expected a positive integer")
    return int(max_pixels)


def _check_size(shape: Sequence[int], max_pixels: int, where: str) -> None:
    """Refuse a frame larger than ``max_pixels`` before it is decoded (as the Rust decoder)."""
    height, width = (tuple(shape) + (1, 1))[:2]
    if height * width > max_pixels:
        raise FrameReadError(
            f"{where}: the image is {width} x {height} pixels, more than max_pixels="
            f"{max_pixels} (a decompression bomb or a forged header; pass a larger max_pixels "
            "if it is real)"
        )


def rust_decode(
    items: list, threads: int, decoder: str, max_pixels: int = DEFAULT_MAX_PIXELS
) -> np.ndarray | None:
    """Decode ``(path, page or None, name for messages)`` items in Rust into a (T, H, W) stack.

    None when the Rust decoder does not handle a file (float or colour TIFF, say) and
    ``decoder`` is ``"auto"``: the caller then reads with Pillow or tifffile.
    """

    paths, pages, wheres = zip(*items) if items else ((), (), ())
    try:
        return _core.decode_frames(list(paths), list(pages), list(wheres), threads, max_pixels)
    except NotImplementedError as error:
        if decoder == "rust":
            raise FrameReadError(
                f"{error} (decoder='rust'; Pillow or tifffile may read it)"
            ) from None
        return None
    except ValueError as error:
        raise FrameReadError(str(error)) from None


def tiff_pages(path: Path, max_pixels: int | None = None) -> Any:
    """A Rust reader of the pages of one TIFF file (its pages found once, then seeked to);
    a page of more than ``max_pixels`` pixels (default :data:`DEFAULT_MAX_PIXELS`) is refused."""
    if max_pixels is None:
        return _core.TiffPages(str(path), str(path))
    return _core.TiffPages(str(path), str(path), max_pixels)


def probe_image_file(path: Path, number: int):
    where = f"{path} (frame {number})"
    if path.suffix.lower() == ".png":
        height, width, depth, colour = png_header(path, where)
        return (height, width), np.dtype(np.uint16 if (depth, colour) == (16, 0) else np.uint8)
    import tifffile

    try:
        with tifffile.TiffFile(path) as tiff:
            page = tiff.pages[0]
            shape = tuple(size for size, axis in zip(page.shape, page.axes) if axis != "S")
            return shape[:2] if len(shape) >= 2 else shape, page.dtype
    except Exception as error:
        reraise_fatal(error)
        raise FrameReadError(f"{where}: cannot read the TIFF header ({error})") from error


def png_header(path: Path, where: str) -> tuple[int, int, int, int]:
    """(height, width, bit depth, colour type) from a PNG's IHDR, read here rather than by
    Pillow: Pillow's open also checks the chunks after IHDR, and a bad ancillary chunk must not
    fail a file the chosen decoder reads (the decoders say what is wrong when they read it)."""
    try:
        with open(path, "rb") as file:
            head = file.read(26)
    except OSError as error:
        raise FrameReadError(f"{where}: cannot read the PNG header ({error})") from error
    if len(head) < 26 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise FrameReadError(f"{where}: cannot read the PNG header (not a PNG file)")
    width, height, depth, colour = struct.unpack(">IIBB", head[16:26])
    return height, width, depth, colour


def reraise_fatal(error: BaseException) -> None:
    # Decoders raise a zoo of types for bad data (OSError, SyntaxError, ValueError, zlib.error,
    # struct.error, ...); all of them mean "this file is unreadable", except running out of memory.
    if isinstance(error, (FrameReadError, MemoryError)):
        raise error


_PILLOW_DTYPES = {
    "1": np.dtype(np.uint8),
    "L": np.dtype(np.uint8),
    "P": np.dtype(np.uint8),
    "LA": np.dtype(np.uint8),
    "RGB": np.dtype(np.uint8),
    "RGBA": np.dtype(np.uint8),
    "I;16": np.dtype(np.uint16),
    "I;16L": np.dtype(np.uint16),
    "I;16B": np.dtype(np.uint16),
    "I;16N": np.dtype(np.uint16),
    "I": np.dtype(np.uint16),
    "F": np.dtype(np.float32),
}


def _read_png(path: Path, number: int, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    from PIL import Image

    where = f"{path} (frame {number})"
    # Before Pillow opens it, so that the limit is this one (Pillow has its own, too).
    _check_size(png_header(path, where)[:2], max_pixels, where)
    try:
        with Image.open(path, formats=("PNG",)) as image:
            frames = getattr(image, "n_frames", 1)
            if frames > 1:
                raise FrameReadError(
                    f"{where}: an animated PNG of {frames} frames; a folder holds one frame per "
                    "file (save each frame as its own PNG)"
                )
            rawmode = _pillow_rawmode(image)
            # Pillow reduces 16-bit colour PNGs to 8 bits per channel: labels would be lost.
            if image.mode in ("LA", "RGB", "RGBA") and rawmode.endswith(";16B"):
                # Pillow opens 16-bit grey with alpha as RGBA: tell it by the raw mode.
                kind = "grey with alpha" if rawmode.startswith("LA") else "RGB"
                raise FrameReadError(
                    f"{where}: 16-bit {kind} where labels are expected; save labels as one "
                    "grey channel"
                )
            image.load()
            # Pillow fills rows the data does not reach with zeros and stops reading at the
            # last row; the Rust decoder refuses such files, and so does this check.
            _check_png_stream(path, where)
            labels = pillow_labels(image, where)
            # Pillow stretches 2- and 4-bit grey to 0-255 (label 1 becomes 85 or 17); undo it,
            # exactly, since the stretch multiplies by 85 or 17.
            stretch = _LOW_BIT_STRETCH.get(rawmode)
            return labels // stretch if stretch else labels
    except Exception as error:
        reraise_fatal(error)
        raise FrameReadError(f"{where}: cannot read the PNG file ({error})") from error


_LOW_BIT_STRETCH = {"L;2": 85, "L;4": 17}
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


def _check_png_stream(path: Path, where: str) -> None:
    """Raise FrameReadError unless the PNG's chunks run intact to IEND and its image data
    inflate (Adler-32 checked) to exactly the rows the header promises, no more, no less."""
    with open(path, "rb") as file:
        data = file.read()
    position, header, inflater, inflated = 8, None, zlib.decompressobj(), 0
    while True:
        if position + 12 > len(data):
            raise FrameReadError(f"{where}: cannot read the PNG file (it ends before IEND)")
        length, kind = struct.unpack(">I4s", data[position : position + 8])
        body = data[position + 8 : position + 8 + length]
        crc = data[position + 8 + length : position + 12 + length]
        if len(body) < length or len(crc) < 4:
            raise FrameReadError(f"{where}: cannot read the PNG file (it ends before IEND)")
        critical = not kind[0] & 0x20
        if critical and zlib.crc32(kind + body) != struct.unpack(">I", crc)[0]:
            raise FrameReadError(f"{where}: cannot read the PNG file (bad CRC in {kind!r})")
        position += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body[:13])
        elif kind == b"IDAT":
            try:
                # Bounded pieces: counting the inflated bytes must not hold the image twice.
                piece = inflater.decompress(body, 1 << 20)
                while piece:
                    inflated += len(piece)
                    piece = inflater.decompress(inflater.unconsumed_tail, 1 << 20)
            except zlib.error as error:
                raise FrameReadError(f"{where}: cannot read the PNG file ({error})") from None
        elif kind == b"IEND":
            break
    # Data past the last row are ignored, as libpng and the Rust decoder ignore them.
    if header is not None and not (inflater.eof and inflated >= _png_data_size(header)):
        raise FrameReadError(f"{where}: cannot read the PNG file (the image data are truncated)")


def _png_data_size(header: tuple[int, ...]) -> int:
    """The bytes the filtered scanlines of a PNG take, by its IHDR fields."""
    width, height, depth, colour, _, _, interlace = header
    bits = depth * _PNG_CHANNELS.get(colour, 1)
    if not interlace:
        return height * (1 + (width * bits + 7) // 8)
    total = 0
    # Adam7: (first column, column step, first row, row step) of each pass.
    for x0, dx, y0, dy in (
        (0, 8, 0, 8), (4, 8, 0, 8), (0, 4, 4, 8), (2, 4, 0, 4),
        (0, 2, 2, 4), (1, 2, 0, 2), (0, 1, 1, 2),
    ):  # fmt: skip
        columns, rows = (width - x0 + dx - 1) // dx, (height - y0 + dy - 1) // dy
        if columns > 0 and rows > 0:
            total += rows * (1 + (columns * bits + 7) // 8)
    return total


def _pillow_rawmode(image: Any) -> str:
    try:
        args = image.tile[0][-1]
        return args if isinstance(args, str) else str(args[0])
    except (IndexError, TypeError, AttributeError):
        return ""


def pillow_labels(image: Any, where: str) -> np.ndarray:
    """A decoded Pillow image as a 2-D label array."""
    mode = image.mode
    if mode in ("L", "P"):
        # np.asarray of a palette image gives the palette indices, which are the labels.
        return np.asarray(image)
    if mode == "1":
        return np.asarray(image).astype(np.uint8)
    if mode.startswith("I;16"):
        return as_labels(np.asarray(image), where)
    if mode == "I":
        # Older Pillow opens 16-bit grey PNG as 32-bit 'I'; PNG holds at most 16 unsigned bits.
        labels = np.asarray(image)
        if labels.size and (labels.min() < 0 or labels.max() > 0xFFFF):
            return labels
        return labels.astype(np.uint16)
    if mode == "F":
        raise FrameReadError(f"{where}: float image where integer labels are expected")
    if mode in ("LA", "RGB", "RGBA"):
        return _grey_from_colour(np.asarray(image), has_alpha=mode in ("LA", "RGBA"), where=where)
    raise FrameReadError(f"{where}: image mode {mode!r} cannot hold labels")


def _grey_from_colour(pixels: np.ndarray, *, has_alpha: bool, where: str) -> np.ndarray:
    """Labels from a (H, W, C) image whose colour channels are all equal; alpha is ignored."""
    channels = pixels[..., :-1] if has_alpha else pixels
    grey = channels[..., 0]
    for channel in range(1, channels.shape[-1]):
        if not np.array_equal(channels[..., channel], grey):
            raise FrameReadError(
                f"{where}: RGB where labels are expected (the colour channels differ); save "
                "labels as a grey or palette image"
            )
    return np.ascontiguousarray(grey)


def _read_tiff_file(path: Path, number: int, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    import tifffile

    where = f"{path} (frame {number})"
    try:
        with tifffile.TiffFile(path) as tiff:
            pages = len(tiff.pages)
            if pages != 1:
                raise FrameReadError(
                    f"{where}: has {pages} pages; a folder holds one frame per file (open a "
                    "multi-page TIFF by its file name)"
                )
            return tiff_page_labels(tiff.pages[0], where, max_pixels)
    except Exception as error:
        reraise_fatal(error)
        raise FrameReadError(f"{where}: cannot read the TIFF file ({error})") from error


def tiff_page_labels(page: Any, where: str, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    axes = getattr(page, "axes", "")
    _check_size([size for size, axis in zip(page.shape, axes) if axis in "YX"], max_pixels, where)
    # tifffile decodes a tile or strip whole: a forged tile size is a bomb of its own.
    chunk = math.prod(int(n) for n in getattr(page, "chunks", ()))
    if chunk > max_pixels:
        raise FrameReadError(
            f"{where}: a tile or strip of {chunk} samples, more than max_pixels={max_pixels} "
            "(a forged header; pass a larger max_pixels if it is real)"
        )
    samples = int(getattr(page, "samplesperpixel", 1))
    extra = [int(value) for value in getattr(page, "extrasamples", ())]
    # Extra samples marked as alpha (1, 2) are dropped; any other sample beyond the colour
    # ones is a second label plane, which no one channel can stand for.
    colour = 3 if int(getattr(page, "photometric", 1)) == 2 else 1
    if samples > 1 and (samples - colour != len(extra) or any(v not in (1, 2) for v in extra)):
        if colour == 1:
            raise FrameReadError(
                f"{where}: has {samples} samples per pixel (label planes); a label image has "
                "one: save each plane as its own frame"
            )
        raise FrameReadError(
            f"{where}: RGB with {samples - 3} extra samples that are not alpha; save labels "
            "as one grey channel"
        )
    # One thread a file: the reader already decodes files in parallel, and tifffile's own
    # threads over one page's segments crashed its codecs once on a corrupt file (a fuzz case).
    pixels = page.asarray(maxworkers=1)
    if "S" in axes and pixels.ndim == 3:
        pixels = np.moveaxis(pixels, axes.index("S"), -1)
        has_alpha = bool(extra)
        if pixels.dtype.kind == "f":
            raise FrameReadError(
                f"{where}: float image ({pixels.dtype}) where integer labels are expected"
            )
        return _grey_from_colour(pixels, has_alpha=has_alpha, where=where)
    return pixels


def count_files(
    paths_a: Sequence[Any],
    paths_b: Sequence[Any],
    *,
    numbers: Sequence[int] | None = None,
    ignore_a: Iterable[int] = (),
    ignore_b: Iterable[int] = (),
    mask: np.ndarray | None = None,
    threads: int | None = None,
    max_pixels: int | None = None,
):
    """Decode frame files pair by pair and count their contingency tables, in one call.

    Equal to ``overlap_frames(read_frames(A), read_frames(B), ...)`` for the same files, but
    no frame is kept: each pair is decoded and counted by one worker thread, in Rust, and
    only its table comes back. Files the Rust decoder does not read (float or colour TIFF)
    are read with Pillow or tifffile and counted by :func:`segconsist.overlap_frames`.

    Parameters
    ----------
    paths_a, paths_b : sequences of str or path
        Equally many PNG or single-page TIFF files; ``paths_a[k]`` is paired with
        ``paths_b[k]``.
    numbers : sequence of int, optional
        The frame number of each pair, for messages; by default the last run of digits in
        the file name of A, as in a folder source.
    ignore_a, ignore_b : iterable of int, optional
        Labels left out of every count, as in :func:`segconsist.overlap_frames`.
    mask : ndarray of bool, optional
        One frame-shaped mask for every pair.
    threads : int, optional
        Worker threads; default every core this process may use.
    max_pixels : int, optional
        The most pixels a frame may have (default :data:`DEFAULT_MAX_PIXELS`, about 179
        million, Pillow's decompression-bomb threshold); a larger header is refused before
        anything is allocated for it.

    Returns
    -------
    FrameOverlaps
        One table per pair, in order; label columns in the dtype that holds every frame's.

    Raises
    ------
    FrameReadError
        For the first pair (in order) with a missing, truncated or corrupt file, an image that
        cannot hold labels, a frame of A whose shape differs from the first frame of A, a
        frame of B whose shape differs from its frame of A, a frame of more than
        ``max_pixels`` pixels, or a mask of another shape; the message names the file and the
        frame.

    Examples
    --------
    >>> tables = count_files(["a/f0.png", "a/f1.png"], ["b/f0.png", "b/f1.png"])  # doctest: +SKIP
    >>> len(tables)  # doctest: +SKIP
    2
    """

    paths_a = [Path(path) for path in paths_a]
    paths_b = [Path(path) for path in paths_b]
    if len(paths_a) != len(paths_b):
        raise ValueError(f"{len(paths_a)} files of A but {len(paths_b)} of B")
    if numbers is None:
        numbers = [_file_number(path, k) for k, path in enumerate(paths_a)]
    numbers = [int(number) for number in numbers]
    if len(numbers) != len(paths_a):
        raise ValueError(f"{len(numbers)} numbers for {len(paths_a)} pairs of files")
    threads = resolve_threads(threads)
    max_pixels = check_max_pixels(max_pixels)
    ignores = [
        label_values(values, name)
        for values, name in ((ignore_a, "ignore_a"), (ignore_b, "ignore_b"))
    ]
    if mask is not None:
        mask = np.ascontiguousarray(mask)
        if mask.dtype != np.bool_:
            raise TypeError(f"mask must be a bool array, got dtype {mask.dtype}")
    items = [
        [(str(path), None, f"{path} (frame {number})") for path, number in zip(paths, numbers)]
        for paths in (paths_a, paths_b)
    ]
    try:
        tables, _ = count_items(
            *items,
            ignore_a=ignores[0],
            ignore_b=ignores[1],
            mask=mask,
            threads=threads,
            max_pixels=max_pixels,
        )
    except NotImplementedError:
        # Some file needs Pillow or tifffile: read this run of pairs the way the sources do.
        def read(k: int) -> tuple[np.ndarray, np.ndarray]:
            return (
                read_image_file(paths_a[k], numbers[k], max_pixels=max_pixels),
                read_image_file(paths_b[k], numbers[k], max_pixels=max_pixels),
            )

        with concurrent.futures.ThreadPoolExecutor(threads) as pool:
            pairs = list(pool.map(read, range(len(paths_a))))
        return overlap_frames(
            [a for a, _ in pairs],
            [b for _, b in pairs],
            ignore_a=ignores[0],
            ignore_b=ignores[1],
            mask=mask,
            threads=threads,
        )
    return tables


_DTYPE_CODES = {
    f"{kind}{bits}": np.dtype(f"{kind}{bits // 8}") for kind in "ui" for bits in (8, 16, 32, 64)
}


def count_items(
    items_a: Sequence[tuple[str, int | None, str]],
    items_b: Sequence[tuple[str, int | None, str]],
    *,
    ignore_a: Sequence[int] = (),
    ignore_b: Sequence[int] = (),
    mask: np.ndarray | None = None,
    threads: int = 1,
    shape: tuple[int, int] | None = None,
    edge: Sequence[int] | None = None,
    max_pixels: int = DEFAULT_MAX_PIXELS,
):
    """Decode frame pairs ``(items_a[k], items_b[k])`` and count their tables in one Rust call.

    An item is ``(path, TIFF page or None for a file of one frame, name for messages)``.
    ``ignore_a``/``ignore_b`` hold integer labels (those no int64 holds are in no frame the
    Rust decoder gives, which are at most 32 bits wide), ``mask`` is a C-contiguous bool frame,
    ``shape`` the (height, width) every frame must have, ``edge`` the flat indices of the
    pixels on the edge of the view.

    Returns the tables (a FrameOverlaps; label columns in the dtype that holds every frame's)
    and, with ``edge``, a bool array along their ``labels_a``: whether the label is at an edge
    pixel of its frame (else None). Raises FrameReadError for the first pair with a file that
    holds no labels, and NotImplementedError for a file only Pillow or tifffile may read.
    """

    sides = [
        [list(column) for column in zip(*items)] or [[], [], []] for items in (items_a, items_b)
    ]
    try:
        raw, code_a, code_b, touching = _core.decode_count(
            *sides[0],
            *sides[1],
            _int64_only(ignore_a),
            _int64_only(ignore_b),
            mask,
            threads,
            shape=None if shape is None else tuple(int(size) for size in shape),
            edge=None if edge is None else [int(index) for index in edge],
            max_pixels=max_pixels,
        )
    except ValueError as error:
        raise FrameReadError(str(error)) from None
    dtype_a, dtype_b = _DTYPE_CODES[code_a], _DTYPE_CODES[code_b]
    columns = {name: getattr(raw, name) for name in FrameOverlaps.COLUMNS}
    for name in ("pairs_a", "labels_a"):
        columns[name] = columns[name].astype(dtype_a)
    for name in ("pairs_b", "labels_b"):
        columns[name] = columns[name].astype(dtype_b)
    return FrameOverlaps(**columns), touching


def _file_number(path: Path, position: int) -> int:
    match = LAST_DIGITS.search(path.stem)
    return int(match.group(1)) if match else position


def label_values(values: Any, name: str) -> list[int]:
    """Ignore values as Python ints, kept if some label dtype (int64 or uint64) holds them:
    a uint64 frame read by tifffile may hold labels of 2**63 and more."""
    if isinstance(values, (int, np.integer)):
        values = [values]
    out = []
    for value in values:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"{name} must hold integer labels, got {value!r}")
        if -(2**63) <= int(value) < 2**64:
            out.append(int(value))
    return out


def _int64_only(values: Sequence[int]) -> list[int]:
    return [int(value) for value in values if -(2**63) <= int(value) < 2**63]
