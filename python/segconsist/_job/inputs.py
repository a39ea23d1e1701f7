"""Opening the inputs of a comparison: A, B, the mask and the speeds, checked before any work.

Also the two keys of the output folder's journal: :func:`table_key` hashes everything the
per-frame tables depend on (a stored chunk is reused only under the same key) and
:func:`final_key` what only the analysis of the whole sequence depends on.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._core import __version__
from .._frames.video import VideoFrames
from .._shared.errors import ComparisonError
from ..io import FrameSource, open_frames, pair_frames, read_pairs
from .calibrating import described as truth_described
from .journal import SCHEMA
from .settings import Settings, is_path


@dataclass
class Inputs:
    source_a: Any
    source_b: Any
    numbers: np.ndarray  # the paired frame numbers, in order
    only_a: np.ndarray
    only_b: np.ndarray
    shape: tuple[int, int]
    mask: np.ndarray | None
    speeds: Any  # pandas.DataFrame or None
    # the ground truth of the calibration (FrameSources holding every compared frame)
    truth: Any = None
    truth_b: Any = None
    video: Any = None  # VideoFrames or None


def _open_options(
    path: Any, *, format, pattern, offset, settings: Settings, shape=None
) -> dict[str, Any]:
    """The keywords of open_frames for one side (the dask workers open it with them too)."""
    options: dict[str, Any] = dict(format=format, offset=offset)
    if pattern is not None:
        options["pattern"] = pattern
    guessed = format
    if guessed is None and is_path(path):
        suffix = Path(path).suffix.lower()
        guessed = {".txt": "mot", ".csv": "mot", ".json": "polygons"}.get(suffix)
    if guessed in ("mot", "polygons"):
        options.update(shape=shape, order=settings.draw_order)
        if guessed == "mot":
            options.update(origin=settings.mot_origin, min_conf=settings.mot_min_conf)
    return options


def side_options(settings: Settings, side: str, shape=None) -> dict[str, Any]:
    return _open_options(
        getattr(settings, side),
        format=getattr(settings, f"format_{side}"),
        pattern=getattr(settings, f"pattern_{side}"),
        offset=getattr(settings, f"offset_{side}"),
        settings=settings,
        shape=shape,
    )


def _frames_of(value: Any, side: str) -> Any:
    """What open_frames reads: a list or tuple of frames is taken as it is (no copy), any other
    iterable of frames is read once into a temporary spool file (see :class:`SpooledFrames`);
    either way memory does not grow with the number of frames."""

    if is_path(value) or isinstance(value, FrameSource) or hasattr(value, "shape"):
        return value
    if isinstance(value, (list, tuple)):
        return FrameList(value, side)
    try:
        frames = iter(value)
    except TypeError:
        raise TypeError(
            f"{side.upper()}: a {type(value).__name__} is no segmentation; pass a path, an array, "
            "a FrameSource or an iterable of frames"
        ) from None
    return SpooledFrames(frames, side)


class _FrameCheck:
    """Frames of one side checked as they come: 2-D, one shape, one dtype; and a digest of them
    all, so that a run's key (and its resume) follows their content."""

    def __init__(self, side: str):
        self.side = side.upper()
        self.shape: tuple[int, ...] | None = None
        self.dtype: np.dtype | None = None
        self.count = 0
        self.digest = hashlib.sha256()

    def add(self, frame: Any) -> np.ndarray:
        frame = np.ascontiguousarray(frame)
        where = f"{self.side}: frame {self.count} of the iterable"
        if frame.ndim != 2:
            raise ComparisonError(f"{where} has shape {frame.shape}; expected (height, width)")
        if self.shape is None:
            self.shape, self.dtype = frame.shape, frame.dtype
            self.digest.update(repr((frame.shape, frame.dtype.str)).encode())
        elif frame.shape != self.shape:
            raise ComparisonError(
                f"{where} has shape {frame.shape} but frame 0 has {self.shape}; frames of "
                "different shapes"
            )
        elif frame.dtype != self.dtype:
            raise ComparisonError(
                f"{where} has dtype {frame.dtype} but frame 0 has {self.dtype}; give every "
                "frame one dtype"
            )
        self.digest.update(frame.data)
        self.count += 1
        return frame

    def finish(self) -> None:
        if self.count == 0:
            raise ComparisonError(f"{self.side}: the iterable holds no frames")

    def described(self, kind: str) -> str:
        return (
            f"{kind} of {self.count} frames {self.shape} {self.dtype} "
            f"sha256:{self.digest.hexdigest()}"
        )


class FrameList:
    """A list of equal frames as a (T, H, W) array-like for open_frames, without a copy."""

    def __init__(self, frames: list | tuple, side: str):
        check = _FrameCheck(side)
        self._frames = [check.add(frame) for frame in frames]
        check.finish()
        self.shape = (check.count, *check.shape)
        self.dtype = check.dtype
        self.described = check.described("a list")

    def __getitem__(self, index: int) -> np.ndarray:
        return self._frames[index]


class SpooledFrames:
    """An iterator of frames, read once into a temporary file and then read back a frame at a
    time (not memory-mapped, so that reading it does not grow the resident memory either).

    The count need not be known in advance. The file is removed when this object goes. An
    iterator cannot be read twice: a run into ``out=`` resumes over one only when it yields
    the same frames again (their digest is part of the run's key); they are read whole each
    time, and the chunks already done are not computed again.
    """

    def __init__(self, frames: Iterator, side: str):
        check = _FrameCheck(side)
        self._folder = tempfile.TemporaryDirectory(prefix="segconsist-frames-")
        self._path = Path(self._folder.name) / "frames.bin"
        try:
            with open(self._path, "wb") as file:
                for frame in frames:
                    file.write(check.add(frame).data)
        except OSError as error:
            self._folder.cleanup()
            raise ComparisonError(
                f"{side.upper()}: cannot spool the iterable of frames to {self._path} "
                f"({error.strerror}); pass the frames as a list, a stack or a folder"
            ) from None
        check.finish()
        self.shape = (check.count, *check.shape)
        self.dtype = check.dtype
        self.described = check.described("an iterator")
        self._frame_bytes = int(np.prod(check.shape)) * check.dtype.itemsize

    def __getitem__(self, index: int) -> np.ndarray:
        index = int(index)
        if not 0 <= index < self.shape[0]:
            raise IndexError(f"frame {index} of {self.shape[0]}")
        with open(self._path, "rb") as file:
            file.seek(index * self._frame_bytes)
            values = np.fromfile(
                file, dtype=self.dtype, count=self._frame_bytes // self.dtype.itemsize
            )
        return values.reshape(self.shape[1:])


def _open_source(settings: Settings, side: str, shape=None):

    value = _frames_of(getattr(settings, side), side)
    if isinstance(value, (FrameList, SpooledFrames)):
        # An iterator is read once: what the run describes (and reads again) is its spool.
        setattr(settings, side, value)
    options = side_options(settings, side, shape)
    source = open_frames(value, **options)
    decoding = dict(decoder=settings.decoder, max_pixels=settings.max_pixels)
    if source.decoder is not None and not isinstance(value, FrameSource):
        # who decodes, and how large a frame may be, apply to folders and TIFF files only,
        # which the source knows
        if decoding != dict(decoder=source.decoder, max_pixels=None):
            source = open_frames(value, **decoding, **options)
    if settings.frames is not None:
        source = source.select(slice(*settings.frames))
    return source


def _read_mask(mask: Any, shape: tuple[int, int]) -> np.ndarray:
    if not is_path(mask):
        values = np.asarray(mask)
        where = f"mask (an array of shape {values.shape})"
    else:
        path, file = os.fspath(mask), Path(mask)
        where = f"--mask {path}"
        if not file.is_file():
            raise ComparisonError(f"--mask {path}: no such file")
        try:
            if file.suffix.lower() == ".npy":
                values = np.load(file, allow_pickle=False)
            else:
                from PIL import Image

                with Image.open(file) as image:
                    plain = image.mode in ("1", "L", "P", "I", "I;16")
                    values = np.asarray(image if plain else image.convert("L"))
        except Exception as error:  # any decoder error means the file is unreadable
            raise ComparisonError(
                f"--mask {path}: cannot read it as an image or .npy ({error})"
            ) from None
        if values.ndim == 3:
            values = values.any(axis=2)
    if values.shape != tuple(shape):
        shown = where if is_path(mask) else "mask"
        raise ComparisonError(
            f"{shown} has shape {values.shape}, but the frames have shape {tuple(shape)}"
        )
    return np.ascontiguousarray(values != 0)


def _read_speeds(speeds: Any):
    import pandas as pd

    if is_path(speeds):
        path, file = os.fspath(speeds), Path(speeds)
        where = f"--speeds {path}"
        if not file.is_file():
            raise ComparisonError(f"{where}: no such file")
        try:
            speeds = pd.read_csv(file)
        except Exception as error:
            raise ComparisonError(f"{where}: cannot read it as CSV ({error})") from None
    elif isinstance(speeds, pd.DataFrame):
        where = "speeds"
    else:
        raise TypeError(f"speeds={type(speeds).__name__}: expected a CSV path or a DataFrame")
    missing = {"frame", "object", "speed"} - set(speeds.columns)
    if missing:
        raise ComparisonError(
            f"{where}: needs columns frame, object, speed; it has "
            f"{', '.join(map(str, speeds.columns)) or 'none'}"
        )
    for column in ("frame", "object", "speed"):
        if not pd.api.types.is_numeric_dtype(speeds[column]):
            raise ComparisonError(f"{where}: column {column} must hold numbers")
    return speeds[["frame", "object", "speed"]]


def open_inputs(settings: Settings) -> Inputs:

    try:
        source_b = _open_source(settings, "b")
        source_a = _open_source(settings, "a", shape=tuple(source_b.shape))
        numbers, only_a, only_b = pair_frames(source_a, source_b, strict=settings.strict)
        # Read one pair now: a wrong dtype or shape fails before anything is written.
        first = int(numbers[0])
        for _, frame_a, _ in read_pairs(source_a, source_b, [first], threads=1):
            shape = tuple(int(size) for size in frame_a.shape)
    except (ValueError, TypeError) as error:  # FrameReadError, and options that do not apply
        raise ComparisonError(str(error)) from None
    mask = None if settings.mask is None else _read_mask(settings.mask, shape)
    speeds = None if settings.speeds is None else _read_speeds(settings.speeds)
    inputs = Inputs(source_a, source_b, numbers, only_a, only_b, shape, mask, speeds)
    inputs.truth = _open_truth(settings, "truth", numbers, shape)
    inputs.truth_b = _open_truth(settings, "truth_b", numbers, shape)
    if settings.video is not None:
        inputs.video = VideoFrames(settings.video, shape)
        inputs.video.check_first(numbers)
    return inputs


def _open_truth(settings: Settings, name: str, numbers: np.ndarray, shape) -> Any:
    """The truth of A (``truth``) or of B (``truth_b``) as a FrameSource, checked: it holds every
    compared frame, of the frames' shape. A path is read as open_frames reads it (frame numbers
    from the file names); an array or iterable of frames is numbered as that side's frames are."""

    value = getattr(settings, name)
    if value is None:
        return None
    side = "a" if name == "truth" else "b"
    where = f"--{name.replace('_', '-')} {os.fspath(value)}" if is_path(value) else name
    try:
        if is_path(value) or isinstance(value, FrameSource):
            source = open_frames(value)
        else:
            offset = getattr(settings, f"offset_{side}")
            source = open_frames(_frames_of(value, name), offset=offset)
    except (ValueError, TypeError, OSError) as error:
        raise ComparisonError(f"{where}: {error}") from None
    missing = np.setdiff1d(numbers, source.numbers)
    if missing.size:
        shown = ", ".join(str(int(n)) for n in missing[:8])
        more = f", ... ({missing.size} in all)" if missing.size > 8 else ""
        raise ComparisonError(
            f"{where} has no frame {shown}{more}: the truth must hold every frame compared "
            "(compare only the frames it has with --frames / frames=)"
        )
    try:
        frame = source.read(int(numbers[0]))  # a wrong dtype or shape fails before any work
    except (ValueError, TypeError, OSError) as error:
        raise ComparisonError(f"{where}: {error}") from None
    if tuple(frame.shape) != tuple(shape):
        raise ComparisonError(
            f"{where}: its frames have shape {tuple(frame.shape)}, A's and B's {tuple(shape)}"
        )
    return source.select(list(numbers))


def _described(value: Any) -> Any:
    """A path as an absolute path; an array by a digest of its values; else what it is."""
    if is_path(value):
        return str(Path(value).resolve())
    if isinstance(value, (FrameList, SpooledFrames)):
        return value.described
    if isinstance(value, np.ndarray):
        digest = hashlib.sha256(repr((value.shape, value.dtype.str)).encode())
        digest.update(np.ascontiguousarray(value).tobytes())
        return f"array {value.shape} {value.dtype} sha256:{digest.hexdigest()}"
    return f"in memory: {type(value).__name__}"


def table_key(settings: Settings, inputs: Inputs) -> tuple[str, dict[str, Any]]:
    """The hash of everything the per-frame tables depend on, and what went into it."""

    described = {
        "schema": SCHEMA,
        "version": __version__,
        "a": _described(settings.a),
        "b": _described(settings.b),
        "frames": hashlib.sha256(inputs.numbers.astype("<i8").tobytes()).hexdigest(),
        "mask": None
        if inputs.mask is None
        else hashlib.sha256(np.packbits(inputs.mask).tobytes()).hexdigest(),
    }
    for name in (
        "format_a",
        "format_b",
        "pattern_a",
        "pattern_b",
        "offset_a",
        "offset_b",
        "mot_origin",
        "mot_min_conf",
        "draw_order",
        "ignore_a",
        "ignore_b",
        "background_a",
        "background_b",
        "foreground_a",
        "components",
        "link",
        "min_size",
        "connectivity",
        "link_min_iou",
        "link_min_overlap",
        "chunk_frames",
    ):
        value = getattr(settings, name)
        described[name] = list(value) if isinstance(value, tuple) else value
    text = json.dumps(described, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest(), described


def final_key(settings: Settings, inputs: Inputs) -> str:
    speeds = None
    if is_path(settings.speeds):
        speeds = hashlib.sha256(Path(settings.speeds).read_bytes()).hexdigest()
    elif inputs.speeds is not None:
        speeds = inputs.speeds.to_csv(index=False)
        speeds = hashlib.sha256(speeds.encode()).hexdigest()
    described = dict(
        threshold=settings.threshold,
        min_frames=settings.min_frames,
        speeds=speeds,
        review_crops=settings.review_crops,
        crops_per_stretch=settings.crops_per_stretch,
        strip_frames=settings.strip_frames,
        object_figures=settings.object_figures,
        title=settings.title,
        notes=settings.notes,
    )
    if not settings.figures:  # only then, so that the key of a run with figures is unchanged
        described["figures"] = False
    if settings.truth is not None:  # likewise: the key of a run without truth is unchanged
        described["truth"] = dict(
            truth_described(settings, inputs),
            truth=_described(settings.truth),
            truth_b=_described(settings.truth_b),
        )
    if settings.video is not None:  # likewise
        described["video"] = str(Path(settings.video).resolve())
    return hashlib.sha256(json.dumps(described, sort_keys=True).encode()).hexdigest()
