"""The frame source: a numbered sequence of 2-D integer label frames, read one at a time.

:class:`FrameSource` is the base of every reader of :mod:`segconsist.io` (folders, stacks, zarr,
arrays) and of the tracker sources of :mod:`segconsist._frames.tracker`; it pairs frames by number,
checks each frame it reads and names the file and the frame when one is wrong. The readers
themselves, and :func:`segconsist.io.open_frames`, live in :mod:`segconsist.io`, which exports
this class.
"""

from __future__ import annotations

import copy
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.errors import FrameReadError


class FrameSource:
    """A numbered sequence of 2-D integer label frames of one shape.

    Made by :func:`open_frames`; not constructed directly.

    Attributes
    ----------
    numbers : ndarray of int64
        The frame numbers, sorted ascending, read-only.
    format : str
        ``"folder"``, ``"tiff"``, ``"npy"``, ``"npz"``, ``"zarr"``, ``"array"``, ``"mot"`` or
        ``"polygons"``.
    name : str
        The path (or ``"array"``) used in messages.
    decoder : str or None
        Folders and TIFF files: who decodes PNG and TIFF (``"auto"``, ``"rust"`` or
        ``"pillow"``, as in :func:`open_frames`); None for other sources.

    Notes
    -----
    Iterating a source yields its frames in number order; :meth:`items` yields
    ``(number, frame)``. Frames are read on demand, so a source holds one frame at a time, except
    ``.npz`` stacks, which are read whole (a zip member cannot be memory-mapped). A source is
    safe to read from several threads at once.
    """

    format = "?"
    decoder: str | None = None
    #: The most pixels a decoded frame may have (folders and TIFF files).
    max_pixels: int = 178_956_970

    def __init__(self, numbers: Sequence[int], *, name: str, offset: int = 0):
        numbers = _shifted(numbers, int(offset), name)
        numbers.setflags(write=False)
        self._numbers = numbers
        self._offset = int(offset)
        self.name = name
        self._probed: tuple[tuple[int, ...], np.dtype | None] | None = None
        self._probe_lock = threading.Lock()

    # -- the public surface --------------------------------------------------------------------

    @property
    def numbers(self) -> np.ndarray:
        return self._numbers

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of every frame, (height, width); read from the first frame's header."""
        return self._probe()[0]

    @property
    def dtype(self) -> np.dtype | None:
        """Label dtype of the first frame (of every frame for stacks), or None if unknown.

        Files in a folder may differ (some 8-bit, some 16-bit PNG); each frame is read with its
        own dtype.
        """
        return self._probe()[1]

    def __len__(self) -> int:
        return len(self._numbers)

    def __contains__(self, number: object) -> bool:
        try:
            return self._position(int(number)) is not None  # type: ignore[call-overload]
        except (TypeError, ValueError):
            return False

    def __iter__(self) -> Iterator[np.ndarray]:
        for number in self._numbers:
            yield self.read(int(number))

    def items(self) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(number, frame)`` in number order."""
        for number in self._numbers:
            yield int(number), self.read(int(number))

    def read(self, number: int) -> np.ndarray:
        """Read one frame.

        Parameters
        ----------
        number : int
            A frame number from :attr:`numbers`.

        Returns
        -------
        ndarray
            2-D integer label array (bool frames become uint8 0/1), native byte order. It may
            be a read-only view of the underlying array.

        Raises
        ------
        FrameReadError
            If the number is not in the source, the file is unreadable or corrupt, or the
            frame is float, colour, or of a shape different from the source's.
        """
        number = int(number)
        if self._position(number) is None:
            raise FrameReadError(f"{self.name}: there is no frame {number}")
        frame = self._read(number)
        return self._check_frame(frame, number)

    def path(self, number: int) -> Path | None:
        """The file that holds frame ``number``, or None for in-memory arrays."""
        return None

    def describe(self, number: int) -> str:
        """Name frame ``number`` for a message: its file and number."""
        return f"{self.name}, frame {number}"

    def decode_items(self, numbers: Iterable[int]) -> list[tuple[str, int | None, str]] | None:
        """What the Rust decoder reads for frames ``numbers``: ``(file, TIFF page or None,
        name for messages)`` each; None when it reads no frame of this source (arrays, zarr,
        tracker output, ``decoder="pillow"``)."""
        return None

    def select(self, frames: slice | range | Iterable[int] | None) -> FrameSource:
        """A source with only some of these frames (see ``frames`` in :func:`open_frames`)."""
        if frames is None:
            return self
        numbers = select_numbers(self._numbers, frames, self.name)
        chosen = copy.copy(self)
        chosen._numbers = numbers
        chosen._probed = None
        chosen._probe_lock = threading.Lock()
        return chosen

    def close(self) -> None:
        """Release open file handles (only multi-page TIFF sources hold any)."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        numbers = self._numbers
        span = f"{numbers[0]}–{numbers[-1]}" if len(numbers) else "none"
        try:
            about = f", shape {self.shape}, {self.dtype}"
        except FrameReadError:
            about = ""
        return f"<FrameSource {self.format} {self.name!r}: {len(numbers)} frames {span}{about}>"

    # -- for subclasses ------------------------------------------------------------------------

    def _position(self, number: int) -> int | None:
        position = int(np.searchsorted(self._numbers, number))
        if position < len(self._numbers) and self._numbers[position] == number:
            return position
        return None

    def _read(self, number: int) -> np.ndarray:
        raise NotImplementedError

    def _probe_first(self) -> tuple[tuple[int, ...], np.dtype | None]:
        """Shape and dtype of the first frame, cheaply (a header, not a decode, where possible)."""
        frame = self._read(int(self._numbers[0]))
        return tuple(frame.shape[:2]), frame.dtype

    def _probe(self) -> tuple[tuple[int, ...], np.dtype | None]:
        if self._probed is None:
            with self._probe_lock:
                if self._probed is None:
                    self._probed = self._probe_first()
        return self._probed

    def _check_frame(self, frame: np.ndarray, number: int) -> np.ndarray:
        frame = np.asarray(frame)
        where = self.describe(number)
        if frame.ndim != 2:
            raise FrameReadError(f"{where}: has shape {frame.shape}; expected a 2-D label image")
        frame = as_labels(frame, where)
        if frame.shape != self.shape:
            first = int(self._numbers[0])
            raise FrameReadError(
                f"{where} has shape {frame.shape} but {self.describe(first)} has shape "
                f"{self.shape}; all frames of one source must have one shape"
            )
        return frame


def as_labels(frame: np.ndarray, where: str) -> np.ndarray:
    """Check an array holds integer labels; native byte order; bool becomes uint8."""
    kind = frame.dtype.kind
    if kind == "b":
        return frame.view(np.uint8)
    if kind == "f":
        raise FrameReadError(
            f"{where}: float image ({frame.dtype}) where integer labels are expected"
        )
    if kind not in "iu":
        raise FrameReadError(f"{where}: {frame.dtype} values where integer labels are expected")
    if not frame.dtype.isnative:
        # The kernel and numpy's fast paths want native order; labels survive the swap exactly.
        frame = frame.astype(frame.dtype.newbyteorder("="))
    return frame


def select_numbers(numbers: np.ndarray, frames: Any, name: str) -> np.ndarray:
    if isinstance(frames, range):
        if frames.step < 0:
            frames = sorted(frames)
        else:
            frames = slice(frames.start, frames.stop, frames.step)
    if isinstance(frames, slice):
        start = numbers[0] if frames.start is None else frames.start
        stop = numbers[-1] + 1 if frames.stop is None else frames.stop
        step = 1 if frames.step is None else frames.step
        if step <= 0:
            raise ValueError(f"frames={frames!r}: the step must be positive")
        keep = (numbers >= start) & (numbers < stop) & ((numbers - start) % step == 0)
        chosen = numbers[keep]
    else:
        wanted = np.unique(np.asarray(list(frames), dtype=np.int64))
        missing = np.setdiff1d(wanted, numbers)
        if len(missing):
            raise FrameReadError(f"{name}: has no frame {few(missing)} (asked for by frames=)")
        chosen = wanted
    if len(chosen) == 0:
        raise FrameReadError(
            f"{name}: none of its frames ({span(numbers)}) is in frames={frames!r}"
        )
    chosen = np.array(chosen, dtype=np.int64)
    chosen.setflags(write=False)
    return chosen


def few(numbers: np.ndarray, limit: int = 8) -> str:
    shown = ", ".join(str(int(n)) for n in numbers[:limit])
    if len(numbers) > limit:
        shown += f", ... ({len(numbers)} in all)"
    return shown


def span(numbers: np.ndarray) -> str:
    if len(numbers) == 0:
        return "no frames"
    if len(numbers) == 1:
        return f"1 frame, number {numbers[0]}"
    return f"{len(numbers)} frames numbered {numbers[0]}–{numbers[-1]}"


def frame_shape(shape: Any) -> tuple[int, int]:
    shape = tuple(int(size) for size in shape)
    if len(shape) != 2 or min(shape) <= 0:
        raise ValueError(f"shape={shape}: expected (height, width), both positive")
    return shape  # type: ignore[return-value]


_INT64 = (-(2**63), 2**63 - 1)


def _shifted(numbers: Sequence[int], offset: int, name: str) -> np.ndarray:
    """Frame numbers plus ``offset`` as int64, refused (not wrapped) past int64's range."""
    try:
        values = np.asarray(numbers, dtype=np.int64)
    except OverflowError:
        raise FrameReadError(
            f"{name}: a frame number does not fit a 64-bit integer (numbers go up to {_INT64[1]})"
        ) from None
    if len(values):
        low, high = int(values.min()) + offset, int(values.max()) + offset
        if low < _INT64[0] or high > _INT64[1]:
            raise FrameReadError(
                f"{name}: offset={offset} takes frame numbers past the 64-bit range "
                f"({int(values.min())}..{int(values.max())} become {low}..{high})"
            )
    # In uint64, modulo 2**64: exact whenever the result fits, even for an offset that doesn't.
    shifted = values.view(np.uint64) + np.uint64(offset % 2**64)
    return shifted.view(np.int64)
