"""Frame sources: label images on disk or in memory, read one frame at a time.

A *frame source* is a numbered sequence of 2-D integer label frames of one shape. Frames carry
the number they have on disk (``gt000470.png`` is frame 470), so that two segmentations of the
same video are paired by frame number, never by position in a listing:

>>> a = open_frames("results/algorithm_a")            # doctest: +SKIP
>>> b = open_frames("results/algorithm_b.npy")        # doctest: +SKIP
>>> common, only_a, only_b = pair_frames(a, b)         # doctest: +SKIP
>>> for number, frame_a, frame_b in read_pairs(a, b, common, threads=2):  # doctest: +SKIP
...     ...

The readers know nothing of the analysis: they turn files into arrays, check them, and say
clearly which file is wrong when one is. Foreground masks become objects with
:func:`label_components` and :func:`link_components` (they live in :mod:`segconsist.objects`
and are importable from here too); tracker output (MOT boxes, polygons) is
rasterised into label frames by ``open_frames(..., format="mot" | "polygons", shape=(H, W))``.

Every failure to read or check a frame raises :class:`FrameReadError`, whose message names the
file and the frame.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import os
import re
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ._frames.decoding import (
    DEFAULT_MAX_PIXELS,
    LAST_DIGITS,
    check_max_pixels,
    count_files,
    probe_image_file,
    read_ahead,
    read_image_file,
    reraise_fatal,
    rust_decode,
    tiff_page_labels,
    tiff_pages,
)
from ._frames.source import FrameSource
from ._frames.source import as_labels as _as_labels
from ._frames.source import few as _few
from ._frames.source import frame_shape as _frame_shape
from ._frames.source import span as _span
from ._frames.tracker import open_tracker
from ._shared.errors import FrameReadError
from ._shared.threads import resolve_threads

# Foreground masks to objects live in segconsist.objects; the names stay importable here.
from .objects import ComponentLinker, label_components, link_components

__all__ = [
    "ComponentLinker",
    "FrameReadError",
    "FrameSource",
    "label_components",
    "link_components",
    "count_files",
    "open_frames",
    "pair_frames",
    "read_frames",
    "read_pairs",
]

#: Suffixes read as one frame per file inside a folder.
IMAGE_SUFFIXES = (".png", ".tif", ".tiff")
_LOSSY_SUFFIXES = (".jpg", ".jpeg", ".webp")
# "stack.npz:name" or "volume.zarr:group/array"; greedy so that a drive letter or an earlier
# ".zarr" in a parent folder's name does not end the path early.
_NAMED_MEMBER = re.compile(r"^(?P<path>.+\.(?:npz|zarr))[:](?P<name>[^:]+)$", re.IGNORECASE)
#: Who decodes PNG and TIFF files: the Rust decoder where it can ("auto"), only it, or Pillow
#: and tifffile as before.
DECODERS = ("auto", "rust", "pillow")


# ----------------------------------------------------------------------------------------------
# Frame sources


# -- one file per frame -------------------------------------------------------------------------


class _FolderSource(FrameSource):
    format = "folder"

    def __init__(
        self,
        folder: Path,
        files: dict,
        *,
        offset: int,
        decoder: str = "auto",
        max_pixels: int = DEFAULT_MAX_PIXELS,
    ):
        self._folder = folder
        self.decoder = decoder
        self.max_pixels = max_pixels
        super().__init__(sorted(files), name=str(folder), offset=offset)
        self._files = {number + offset: path for number, path in files.items()}

    def path(self, number: int) -> Path | None:
        return self._files.get(int(number))

    def describe(self, number: int) -> str:
        path = self._files.get(int(number))
        return f"{path} (frame {number})" if path is not None else super().describe(number)

    def _read(self, number: int) -> np.ndarray:
        return read_image_file(self._files[number], number, self.decoder, self.max_pixels)

    def decode_items(self, numbers: Iterable[int]) -> list[tuple[str, int | None, str]] | None:
        if self.decoder == "pillow":
            return None
        return [(str(self._files[int(n)]), None, self.describe(n)) for n in numbers]

    def _probe_first(self):
        return probe_image_file(self._files[int(self._numbers[0])], int(self._numbers[0]))


def _scan_folder(folder: Path, pattern: str | None) -> dict:
    """Map frame number -> file for the label images in a folder."""
    try:
        entries = [entry for entry in os.scandir(folder) if not entry.name.startswith(".")]
    except OSError as error:
        raise FrameReadError(f"{folder}: cannot list the folder ({error.strerror})") from None
    if not entries:
        raise FrameReadError(f"{folder}: the folder is empty")
    files = [entry.name for entry in entries if _is_file(entry, folder)]
    if pattern is not None:
        chosen = sorted(Path(name) for name in files if Path(name).match(pattern))
        if not chosen:
            raise FrameReadError(f"{folder}: no file matches pattern={pattern!r}")
    else:
        chosen = sorted(Path(name) for name in files if name.lower().endswith(IMAGE_SUFFIXES))
    images = [name for name in chosen if name.suffix.lower() in IMAGE_SUFFIXES]
    if not images:
        lossy = [name for name in files if name.lower().endswith(_LOSSY_SUFFIXES)]
        hint = ""
        if lossy:
            hint = f"; JPEG/WebP files such as {lossy[0]} are lossy and cannot hold labels"
        held = f"{len(files)} files" if files else "only folders"
        raise FrameReadError(f"{folder}: no PNG or TIFF label images (it holds {held}{hint})")

    by_number: dict = {}
    unnumbered = []
    for name in images:
        # The last run of digits: "cam2_frame_0012.png" is frame 12, not camera 2.
        match = LAST_DIGITS.search(name.stem if name.suffix else name.name)
        if match is None:
            unnumbered.append(name.name)
            continue
        number = int(match.group(1))
        if number >= 2**63:
            raise FrameReadError(
                f"{folder}: {name.name} is numbered {match.group(1)}, past the largest frame "
                f"number {2**63 - 1} (rename it, or pass pattern= to leave it out)"
            )
        if number in by_number:
            raise FrameReadError(
                f"{folder}: {by_number[number].name} and {name.name} both name frame {number}; "
                "pass pattern= to choose one set of files"
            )
        by_number[number] = name
    if unnumbered:
        raise FrameReadError(
            f"{folder}: {unnumbered[0]} has no number in its name (frames are numbered by the "
            "last run of digits in a file name; pass pattern= to leave other files out)"
        )
    return {number: folder / name for number, name in by_number.items()}


def _is_file(entry: os.DirEntry, folder: Path) -> bool:
    """Whether a folder entry is a file; a link that leads nowhere is an error naming it (it
    is a frame the user meant to be there), rather than a file left out without a word."""
    try:
        if entry.is_file():
            return True
        if not entry.is_symlink() or entry.is_dir():
            return False
        if not entry.name.lower().endswith(IMAGE_SUFFIXES):
            return False
        os.stat(entry.path)
    except OSError as error:
        raise FrameReadError(
            f"{folder}: {entry.name} is a link that cannot be followed ({error.strerror}); "
            "point it at its file or remove it"
        ) from None
    return False


def read_frames(
    path: Any,
    *,
    frames: slice | range | Iterable[int] | None = None,
    threads: int | None = None,
    decoder: str = "auto",
    max_pixels: int | None = None,
) -> np.ndarray:
    """Read label frames into one (T, H, W) array, decoding them in parallel.

    Parameters
    ----------
    path : str, path, FrameSource or anything :func:`open_frames` accepts
        A folder of PNG or TIFF frames or a multi-page TIFF is decoded in Rust, frames on
        ``threads`` threads with the GIL released; other sources are read frame by frame.
    frames : slice, range or iterable of int, optional
        Only these frame numbers, as in :func:`open_frames`.
    threads : int, optional
        Decoding threads; default every core this process may use.
    decoder : {"auto", "rust", "pillow"}, default "auto"
        As in :func:`open_frames`.
    max_pixels : int, optional
        As in :func:`open_frames`.

    Returns
    -------
    ndarray
        The frames in number order, in the dtype that holds every frame's (uint16 for a
        folder of 8- and 16-bit PNGs); the same array as stacking ``open_frames(path)``'s
        frames.

    Raises
    ------
    FrameReadError
        As :meth:`FrameSource.read`, for the first frame (in number order) that fails.

    Examples
    --------
    >>> stack = read_frames("data/highway/groundtruth", frames=range(470, 480))  # doctest: +SKIP
    >>> stack.shape, stack.dtype  # doctest: +SKIP
    ((10, 240, 320), dtype('uint8'))
    """
    threads = resolve_threads(threads)
    if isinstance(path, FrameSource):
        source = open_frames(path, frames=frames)
    else:
        source = open_frames(path, frames=frames, decoder=decoder, max_pixels=max_pixels)
    numbers = [int(number) for number in source.numbers]
    items = source.decode_items(numbers)
    if items is not None:
        stack = rust_decode(items, threads, source.decoder, source.max_pixels)
        if stack is not None:
            return stack
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        return np.stack(list(pool.map(source.read, numbers)))


# -- stacks ------------------------------------------------------------------------------------


class _ArraySource(FrameSource):
    """Frames along the first axis of an array-like: ndarray, memmap, zarr, h5py, ..."""

    def __init__(
        self,
        array: Any,
        *,
        name: str,
        format: str,
        path: Path | None = None,
        offset: int = 0,
        copy_frames: bool = False,
    ):
        shape = tuple(int(size) for size in array.shape)
        if len(shape) not in (2, 3):
            raise FrameReadError(
                f"{name}: has shape {shape}; expected (frames, height, width) or one "
                "(height, width) frame"
            )
        dtype = np.dtype(array.dtype)
        _as_labels(np.empty((0, 0), dtype=dtype), name)  # float, object, ... fail here, early
        self._array = array
        self._single = len(shape) == 2
        self._frame_shape = shape if self._single else shape[1:]
        self._path = path
        # Memory-mapped frames are copied so the disk read happens in the reading thread.
        self._copy = copy_frames
        self.format = format
        count = 1 if self._single else shape[0]
        if count == 0:
            raise FrameReadError(f"{name}: the stack has no frames (shape {shape})")
        super().__init__(np.arange(count), name=name, offset=offset)
        self._probed = (self._frame_shape, dtype)

    def path(self, number: int) -> Path | None:
        return self._path

    def describe(self, number: int) -> str:
        index = int(number) - self._offset
        return f"{self.name}, frame {number} (index {index})"

    def _read(self, number: int) -> np.ndarray:
        index = number - self._offset
        try:
            frame = self._array[...] if self._single else self._array[index]
            return np.array(frame) if self._copy else np.asarray(frame)
        except Exception as error:
            reraise_fatal(error)
            raise FrameReadError(f"{self.describe(number)}: cannot read ({error})") from error

    def _probe_first(self):
        return self._frame_shape, np.dtype(self._array.dtype)


class _TiffStackSource(FrameSource):
    """Every page of a (multi-page) TIFF file is one frame."""

    format = "tiff"

    def __init__(
        self,
        path: Path,
        *,
        offset: int,
        decoder: str = "auto",
        max_pixels: int = DEFAULT_MAX_PIXELS,
    ):
        import tifffile

        self._file = path
        self.decoder = decoder
        self.max_pixels = max_pixels
        try:
            with tifffile.TiffFile(path) as tiff:
                count = len(tiff.pages)
        except Exception as error:
            reraise_fatal(error)
            raise FrameReadError(f"{path}: cannot read the TIFF file ({error})") from error
        if count == 0:
            raise FrameReadError(f"{path}: the TIFF file has no pages")
        # One handle per thread: a TiffFile seeks a shared file object and is not thread-safe,
        # while pages decoded on separate handles run in parallel.
        self._local = threading.local()
        self._handles: list = []
        self._handles_lock = threading.Lock()
        super().__init__(np.arange(count), name=str(path), offset=offset)

    def path(self, number: int) -> Path | None:
        return self._file

    def describe(self, number: int) -> str:
        return f"{self._file}, page {int(number) - self._offset} (frame {number})"

    def _rust_handle(self) -> Any:
        """This thread's Rust reader of the file (pages are found once, then seeked to)."""
        pages = getattr(self._local, "rust", None)
        if pages is None:
            pages = tiff_pages(self._file, self.max_pixels)
            self._local.rust = pages
        return pages

    def _handle(self) -> Any:
        tiff = getattr(self._local, "tiff", None)
        if tiff is None:
            import tifffile

            tiff = tifffile.TiffFile(self._file)
            self._local.tiff = tiff
            with self._handles_lock:
                self._handles.append(tiff)
        return tiff

    def decode_items(self, numbers: Iterable[int]) -> list[tuple[str, int | None, str]] | None:
        if self.decoder == "pillow":
            return None
        return [(str(self._file), int(n) - self._offset, self.describe(n)) for n in numbers]

    def _read(self, number: int) -> np.ndarray:
        where = self.describe(number)
        if self.decoder != "pillow":
            try:
                return self._rust_handle().read(number - self._offset, where)
            except NotImplementedError as error:
                if self.decoder == "rust":
                    raise FrameReadError(f"{error} (decoder='rust')") from None
            except ValueError as error:
                raise FrameReadError(str(error)) from None
        try:
            page = self._handle().pages[number - self._offset]
            return tiff_page_labels(page, where, self.max_pixels)
        except Exception as error:
            reraise_fatal(error)
            raise FrameReadError(f"{where}: cannot read ({error})") from error

    def _probe_first(self):
        page = self._handle().pages[int(self._numbers[0]) - self._offset]
        shape = tuple(size for size, axis in zip(page.shape, page.axes) if axis != "S")
        return shape, page.dtype

    def close(self) -> None:
        with self._handles_lock:
            handles, self._handles = self._handles, []
        for tiff in handles:
            tiff.close()
        self._local = threading.local()

    def __copy__(self):
        # A selection shares the file but not the open handles, which belong to threads.
        chosen = object.__new__(type(self))
        chosen.__dict__.update(self.__dict__)
        chosen._local = threading.local()
        chosen._handles = []
        chosen._handles_lock = threading.Lock()
        return chosen

    def __del__(self):
        # At interpreter exit tifffile may already be half torn down; nothing to report then.
        with contextlib.suppress(Exception):
            self.close()


def _open_npy(path: Path, *, offset: int) -> FrameSource:
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as error:
        reraise_fatal(error)
        raise FrameReadError(f"{path}: cannot read the .npy file ({error})") from error
    return _ArraySource(
        array, name=str(path), format="npy", path=path, offset=offset, copy_frames=True
    )


def _open_npz(path: Path, member: str | None, *, offset: int) -> FrameSource:
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = list(archive.files)
            if member is None:
                if len(names) != 1:
                    raise FrameReadError(
                        f"{path}: holds {len(names)} arrays ({', '.join(names) or 'none'}); "
                        f"name one as {path}:NAME"
                    )
                member = names[0]
            if member not in names:
                raise FrameReadError(
                    f"{path}: has no array {member!r} (it has {', '.join(names) or 'none'})"
                )
            array = archive[member]
    except Exception as error:
        reraise_fatal(error)
        raise FrameReadError(f"{path}: cannot read the .npz file ({error})") from error
    return _ArraySource(array, name=f"{path}:{member}", format="npz", path=path, offset=offset)


def _is_zarr(path: Path) -> bool:
    if path.suffix.lower() == ".zarr":
        return True
    return path.is_dir() and any(
        (path / marker).exists() for marker in ("zarr.json", ".zarray", ".zgroup")
    )


def _open_zarr(path: Path, member: str | None, *, offset: int) -> FrameSource:
    try:
        import zarr
    except ImportError as error:
        raise ImportError(f"reading {path} needs zarr: pip install 'zarr>=2.16'") from error
    name = str(path) if member is None else f"{path}:{member}"
    try:
        node = zarr.open(str(path), mode="r")
        if member is not None:
            node = node[member]
        # Groups are told from arrays by duck typing, which holds for zarr v2 and v3.
        if hasattr(node, "array_keys"):
            arrays = sorted(node.array_keys())
            if len(arrays) != 1:
                raise FrameReadError(
                    f"{name}: is a zarr group with {len(arrays)} arrays "
                    f"({', '.join(arrays) or 'none'}); name one as {path}:NAME"
                )
            node = node[arrays[0]]
            name = f"{path}:{arrays[0]}" if member is None else f"{name}/{arrays[0]}"
    except Exception as error:
        reraise_fatal(error)
        raise FrameReadError(f"{name}: cannot open the zarr array ({error})") from error
    return _ArraySource(node, name=name, format="zarr", path=path, offset=offset)


# -- rasterised tracker output -------------------------------------------------------------------


# -- the entry point -----------------------------------------------------------------------------

_FORMATS = ("folder", "tiff", "npy", "npz", "zarr", "array", "mot", "polygons")


def open_frames(
    source: Any,
    *,
    frames: slice | range | Iterable[int] | None = None,
    offset: int = 0,
    format: str | None = None,
    pattern: str | None = None,
    shape: tuple[int, int] | None = None,
    order: str = "file",
    min_conf: float | None = None,
    origin: int = 0,
    span: tuple[int, int] | None = None,
    decoder: str = "auto",
    max_pixels: int | None = None,
) -> FrameSource:
    """Open label frames from a folder, a stack file, a zarr array, tracker output or an array.

    Parameters
    ----------
    source : str, path, ndarray, array-like or FrameSource
        What to read; the kind is told from the path unless ``format`` is given:

        - a folder of label images, one frame per file: PNG (8- or 16-bit grey; palette PNG
          read as palette indices, not colours) or single-page TIFF. The frame number is the
          last run of digits in the file name: ``gt000470.png`` is 470, ``cam2_frame_12.tif``
          is 12. Hidden files are skipped; files of other kinds are ignored.
        - a ``.tif``/``.tiff`` file: every page is one frame, numbered 0, 1, ...
        - a ``.npy`` file, (T, H, W) or one (H, W) frame, memory-mapped.
        - a ``.npz`` file holding one array, or ``"stack.npz:NAME"`` for a named one (read whole).
        - a zarr array or group: ``"labels.zarr"`` or ``"labels.zarr:path/in/group"``; a group
          with a single array opens that array. Only the chunks of the requested frame are read.
        - ``.txt``/``.csv``: MOT-challenge boxes, ``.json``: polygons (see Notes); both need
          ``shape``.
        - an ndarray or array-like (zarr, h5py, ...) shaped (T, H, W) or (H, W).
        - a FrameSource, returned as it is (restricted to ``frames`` if given).
    frames : slice, range or iterable of int, optional
        Keep only these frame numbers (numbers, not positions). A slice or range keeps the
        numbers ``start <= n < stop`` (on its step); an explicit list must name existing frames.
    offset : int, default 0
        Added to every frame number, e.g. ``offset=1`` to pair a 0-based stack with 1-based
        file names.
    format : str, optional
        One of ``"folder"``, ``"tiff"``, ``"npy"``, ``"npz"``, ``"zarr"``, ``"array"``,
        ``"mot"``, ``"polygons"``, to override the guess from the path.
    pattern : str, optional
        For folders: a glob on file names (``"gt*.png"``) choosing which files are frames.
    shape : (int, int), optional
        For MOT and polygons, the (height, width) to draw into (required). For other sources,
        the shape the frames must have: a mismatch raises here rather than at the first read.
    order : {"file", "smaller", "bottom"}, default "file"
        MOT and polygons: where objects overlap, which is drawn on top. ``"file"``: the later one
        in the file (so the file's order is the depth order); ``"smaller"``: the smaller one
        (ties in file order); ``"bottom"``: the one whose lowest point is lower in the image,
        i.e. nearer the camera over a ground plane.
    min_conf : float, optional
        MOT: skip rows whose ``conf`` column is below this (in MOT ground truth, 0 marks rows
        to ignore).
    origin : {0, 1}, default 0
        MOT: the pixel coordinate of the first column and row. The MOT devkit counts from 1;
        many trackers write 0-based coordinates.
    span : (int, int), optional
        MOT and polygons: the first and last frame number (inclusive) the output covers; frames
        without records are empty. By default MOT covers its first to last frame and polygons
        the frames listed in the file.
    decoder : {"auto", "rust", "pillow"}, default "auto"
        Folders and TIFF files: who decodes PNG and TIFF. ``"auto"`` uses segconsist's Rust
        decoder for what it reads (grey and palette PNG, 8-bit grey saved as colour, integer
        TIFF of one sample, uncompressed, LZW, Deflate or PackBits, strips or tiles) and
        Pillow or tifffile for the rest; ``"pillow"`` always uses Pillow and tifffile;
        ``"rust"`` refuses what the Rust decoder cannot read. The frames are the same arrays
        either way.
    max_pixels : int, optional
        Folders and TIFF files: the most pixels a frame may have, checked on the file's header
        before anything is allocated (a 150-byte PNG may claim 65535 x 65535 pixels). The
        default, ``DEFAULT_MAX_PIXELS`` = 178,956,970, is Pillow's decompression-bomb
        threshold; Pillow keeps its own limit (``PIL.Image.MAX_IMAGE_PIXELS``) with
        ``decoder="pillow"``.

    Returns
    -------
    FrameSource

    Raises
    ------
    FrameReadError
        For a missing path, an empty folder, a folder with no PNG or TIFF files, two files
        naming one frame, an unreadable, float or colour stack, or a shape other than ``shape``.
    TypeError
        For options that do not apply to the source, or a missing ``shape`` for tracker output.

    Notes
    -----
    PNG modes: ``L`` and ``P`` (indices) give uint8, ``1`` gives uint8 0/1, ``I;16``,
    ``I;16B`` and ``I`` give uint16; 2- and 4-bit grey keep their sample values (Pillow's
    stretch to 0-255 is undone). RGB/RGBA whose three colour channels are equal everywhere
    (grey saved as colour) give that channel; any other colour image raises FrameReadError
    ("RGB where labels are expected"). Alpha is ignored. Float images always raise.

    MOT (``frame, id, bb_left, bb_top, bb_width, bb_height[, conf, ...]``, comma- or
    space-separated): frame numbers are used as written (MOT counts from 1, like its image
    files ``000001.jpg``). A box covers the columns ``round(left) <= c < round(left + width)``
    and likewise rows, clipped to the image; ids must be positive (0 is background).

    Polygons (JSON): ``{"frames": {"470": {"3": [[x, y], ...], "7": [[[x, y], ...], ...]}}}``.
    Frame numbers and object ids are strings of integers; an object is one ring of at least 3
    ``[x, y]`` points or a list of rings (filled one after another, a union; holes are not
    supported). ``x`` is the column and ``y`` the row of pixel centres, so ``(0, 0)`` is the
    centre of the top-left pixel; a pixel is inside if Pillow's ``ImageDraw.polygon`` fills it,
    which includes pixels on the outline: the square ``[[2, 2], [6, 2], [6, 6], [2, 6]]`` covers
    rows and columns 2 to 6. Frames listed with ``{}`` are empty frames.

    Rasterised frames are uint32.

    Examples
    --------
    >>> import numpy as np
    >>> source = open_frames(np.zeros((3, 4, 5), np.uint16), offset=10)
    >>> source.numbers.tolist(), source.shape, source.dtype
    ([10, 11, 12], (4, 5), dtype('uint16'))
    """
    options = {
        "pattern": pattern,
        "min_conf": min_conf,
        "span": span,
        "decoder": decoder,
        "max_pixels": max_pixels,
    }
    defaults = {"pattern": None, "min_conf": None, "span": None, "decoder": "auto"}
    defaults["max_pixels"] = None
    if max_pixels is not None:
        check_max_pixels(max_pixels)
    if decoder not in DECODERS:
        raise ValueError(f"decoder={decoder!r}: expected one of {', '.join(DECODERS)}")
    if order != "file":
        options["order"], defaults["order"] = order, "file"
    if origin != 0:
        options["origin"], defaults["origin"] = origin, 0
    if format is not None and format not in _FORMATS:
        raise ValueError(f"format={format!r}: expected one of {', '.join(_FORMATS)}")

    if isinstance(source, FrameSource):
        _refuse(options, defaults, keep=(), what="an open FrameSource")
        if offset:
            raise TypeError("offset= does not apply to an open FrameSource")
        opened = source
    elif not isinstance(source, (str, os.PathLike)):
        if not all(hasattr(source, attr) for attr in ("shape", "dtype", "__getitem__")):
            raise TypeError(
                f"cannot read frames from a {type(source).__name__}; pass a path, an array or "
                "a FrameSource"
            )
        _refuse(options, defaults, keep=(), what="an array")
        opened = _ArraySource(source, name="array", format="array", offset=offset)
    else:
        opened = _open_path(
            source,
            format=format,
            offset=offset,
            options=options,
            defaults=defaults,
            shape=shape,
            order=order,
            min_conf=min_conf,
            origin=origin,
            span=span,
            pattern=pattern,
            decoder=decoder,
            max_pixels=check_max_pixels(max_pixels),
        )
    opened = opened.select(frames)
    if shape is not None and opened.format not in ("mot", "polygons"):
        expected = _frame_shape(shape)
        if tuple(opened.shape) != expected:
            first = int(opened.numbers[0])
            raise FrameReadError(
                f"{opened.describe(first)}: frames have shape {tuple(opened.shape)}, not the "
                f"expected {expected}"
            )
    return opened


def _refuse(options: dict, defaults: dict, *, keep: tuple[str, ...], what: str) -> None:
    for key, value in options.items():
        if key not in keep and value != defaults[key]:
            raise TypeError(f"{key}= does not apply to {what}")


def _open_path(
    source,
    *,
    format,
    offset,
    options,
    defaults,
    shape,
    order,
    min_conf,
    origin,
    span,
    pattern,
    decoder="auto",
    max_pixels=DEFAULT_MAX_PIXELS,
) -> FrameSource:
    text = os.fspath(source)
    path, member = Path(text), None
    match = _NAMED_MEMBER.match(text)
    if match and not path.exists():
        path, member = Path(match.group("path")), match.group("name")
    if not path.exists():
        raise FrameReadError(f"{path}: no such file or folder")
    if format is None:
        format = _guess_format(path)
    if member is not None and format not in ("npz", "zarr"):
        raise FrameReadError(f"{text}: only .npz and zarr sources take a :NAME")

    if format in ("mot", "polygons"):
        _refuse(options, defaults, keep=("min_conf", "order", "origin", "span"), what=format)
        if format == "polygons":
            _refuse(options, defaults, keep=("order", "span"), what=format)
        return open_tracker(
            path,
            format,
            shape=shape,
            offset=offset,
            order=order,
            min_conf=min_conf,
            origin=origin,
            span=span,
        )
    if format == "folder":
        _refuse(options, defaults, keep=("pattern", "decoder", "max_pixels"), what="a folder")
        if not path.is_dir():
            raise FrameReadError(f"{path}: is not a folder")
        files = _scan_folder(path, pattern)
        return _FolderSource(path, files, offset=offset, decoder=decoder, max_pixels=max_pixels)
    keep = ("decoder", "max_pixels") if format == "tiff" else ()
    _refuse(options, defaults, keep=keep, what=f"a {format} source")
    if format == "zarr":
        return _open_zarr(path, member, offset=offset)
    if path.is_dir():
        raise FrameReadError(f"{path}: is a folder, not a {format} file")
    if format == "npy":
        return _open_npy(path, offset=offset)
    if format == "npz":
        return _open_npz(path, member, offset=offset)
    if format == "tiff":
        return _TiffStackSource(path, offset=offset, decoder=decoder, max_pixels=max_pixels)
    raise FrameReadError(f"{path}: format {format!r} is for in-memory arrays, not files")


def _guess_format(path: Path) -> str:
    if _is_zarr(path):
        return "zarr"
    if path.is_dir():
        return "folder"
    suffix = path.suffix.lower()
    guesses = {
        ".npy": "npy",
        ".npz": "npz",
        ".tif": "tiff",
        ".tiff": "tiff",
        ".txt": "mot",
        ".csv": "mot",
        ".json": "polygons",
    }
    if suffix in guesses:
        return guesses[suffix]
    if suffix == ".png":
        raise FrameReadError(f"{path}: is one image; open the folder that holds the frames")
    raise FrameReadError(
        f"{path}: cannot tell the format from the name; pass format= (one of {', '.join(_FORMATS)})"
    )


# ----------------------------------------------------------------------------------------------
# Pairing two sources


def _as_source(source: Any) -> FrameSource:
    return source if isinstance(source, FrameSource) else open_frames(source)


def pair_frames(
    source_a: Any, source_b: Any, *, strict: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pair two sources by frame number.

    Parameters
    ----------
    source_a, source_b : FrameSource or anything :func:`open_frames` accepts
    strict : bool, default False
        Raise if any frame is on one side only, instead of reporting it.

    Returns
    -------
    common, only_a, only_b : ndarray of int64
        Sorted frame numbers in both sources, in A only, in B only.

    Raises
    ------
    FrameReadError
        If the sources have no frame number in common, or, with ``strict``, if any frame is on
        one side only.

    Examples
    --------
    >>> import numpy as np
    >>> a = open_frames(np.zeros((4, 2, 2), np.uint8))            # frames 0-3
    >>> b = open_frames(np.zeros((4, 2, 2), np.uint8), offset=2)  # frames 2-5
    >>> [x.tolist() for x in pair_frames(a, b)]
    [[2, 3], [0, 1], [4, 5]]
    """
    source_a, source_b = _as_source(source_a), _as_source(source_b)
    numbers_a, numbers_b = source_a.numbers, source_b.numbers
    common = np.intersect1d(numbers_a, numbers_b, assume_unique=True)
    only_a = np.setdiff1d(numbers_a, numbers_b, assume_unique=True)
    only_b = np.setdiff1d(numbers_b, numbers_a, assume_unique=True)
    if len(common) == 0:
        raise FrameReadError(
            f"no frame numbers in common: {source_a.name} has {_span(numbers_a)}, "
            f"{source_b.name} has {_span(numbers_b)}"
        )
    if strict and (len(only_a) or len(only_b)):
        parts = []
        if len(only_a):
            parts.append(f"frames {_few(only_a)} are only in {source_a.name}")
        if len(only_b):
            parts.append(f"frames {_few(only_b)} are only in {source_b.name}")
        raise FrameReadError("; ".join(parts))
    return common, only_a, only_b


def _read_pair(source_a: FrameSource, source_b: FrameSource, number: int):
    frame_a = source_a.read(number)
    frame_b = source_b.read(number)
    if frame_a.shape != frame_b.shape:
        raise FrameReadError(
            f"frames of different shapes: {source_a.describe(number)} is {frame_a.shape}, "
            f"{source_b.describe(number)} is {frame_b.shape}"
        )
    return number, frame_a, frame_b


def read_pairs(
    source_a: Any,
    source_b: Any,
    numbers: Iterable[int],
    *,
    threads: int | None = 1,
    window: int | None = None,
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Read frame pairs in order, decoding ahead on a thread pool.

    Parameters
    ----------
    source_a, source_b : FrameSource or anything :func:`open_frames` accepts
    numbers : iterable of int
        Frame numbers to read, in the order to yield them (usually ``pair_frames(a, b)[0]``).
    threads : int or None, default 1
        Decoding threads; 1 reads in the calling thread, None uses every core. PNG (zlib) and
        TIFF decoding release the GIL, so threads decode in parallel.
    window : int, optional
        Most pairs decoded ahead of the consumer (default ``4 * threads``); memory is bounded
        by this, not by the number of frames.

    Yields
    ------
    number : int
    frame_a, frame_b : ndarray
        2-D integer label arrays of equal shape.

    Raises
    ------
    FrameReadError
        When a frame is missing, unreadable, corrupt, float or colour, or the two frames of a
        pair differ in shape (the message names both files). Raised in frame order, after every
        earlier pair has been yielded.
    """
    # Checked here, not at the first next(), so that a bad option fails where it is given.
    source_a, source_b = _as_source(source_a), _as_source(source_b)
    threads = resolve_threads(threads)
    window = 4 * threads if window is None else int(window)
    if window < 1:
        raise ValueError(f"window={window}: expected 1 or more")
    numbers = (int(number) for number in numbers)
    if threads == 1:
        return (_read_pair(source_a, source_b, number) for number in numbers)
    return _read_pairs_threaded(source_a, source_b, numbers, threads=threads, window=window)


def _read_pairs_threaded(source_a, source_b, numbers, *, threads, window):
    def read(number: int):
        return _read_pair(source_a, source_b, number)

    return read_ahead(read, numbers, threads=threads, window=window)
