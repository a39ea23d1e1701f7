"""The options of a comparison: the keywords of :func:`segconsist.compare`, checked.

:class:`Settings` holds every option (the command line's flags under Python names);
:func:`check` refuses what the command line's types and choices refuse there, so that a call
from Python fails as early and as clearly as the command. The job itself lives in
:mod:`segconsist.harness`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.errors import ComparisonError
from ..analysis import MIN_FRAMES, THRESHOLD
from ..objects import LINK_MIN_IOU

#: Frames per part file of the output folder: small enough that an interruption loses little,
#: large enough that the journal stays short.
CHUNK_FRAMES = 100

FORMATS = ("folder", "tiff", "npy", "npz", "zarr", "mot", "polygons")


DRAW_ORDERS = ("file", "smaller", "bottom")
DECODERS = ("auto", "rust", "pillow")


@dataclass
class Settings:
    """Everything a comparison depends on: the keywords of :func:`compare`, checked."""

    a: Any
    b: Any
    out: Path | None = None
    format_a: str | None = None
    format_b: str | None = None
    pattern_a: str | None = None
    pattern_b: str | None = None
    offset_a: int = 0
    offset_b: int = 0
    mot_origin: int = 0
    mot_min_conf: float | None = None
    draw_order: str = "file"
    ignore_a: tuple[int, ...] = ()
    ignore_b: tuple[int, ...] = ()
    background_a: int = 0
    background_b: int = 0
    foreground_a: tuple[int, ...] = ()
    components: bool = False
    link: bool = False
    min_size: int = 0
    connectivity: int = 2
    link_min_iou: float = LINK_MIN_IOU
    link_min_overlap: float = 0.0
    mask: Any = None
    frames: tuple[int | None, int | None, int | None] | None = None
    strict: bool = False
    chunk_frames: int = CHUNK_FRAMES
    # analysis of the whole sequence (does not touch the per-frame tables)
    threshold: float = THRESHOLD
    min_frames: int = MIN_FRAMES
    speeds: Any = None
    review_crops: int = 40
    crops_per_stretch: int = 2
    strip_frames: int = 1000  # the most frames the report's frame-by-frame strips hold
    object_figures: int = 200
    # calibration of the flag against ground truth (does not touch the per-frame tables)
    truth: Any = None
    truth_b: Any = None
    truth_foreground: tuple[int, ...] = ()
    ignore_truth: tuple[int, ...] = ()
    failure_below: float = 0.5
    # the report's crops over the original video (a folder of numbered frames)
    video: Any = None
    # how to run
    threads: int | None = None
    scheduler: str | None = None  # a dask.distributed scheduler address
    dask: bool = False  # a local dask.distributed cluster of `threads` worker processes
    restart: bool = False
    force: bool = False
    report: bool = True
    figures: bool = True
    progress: Any = None
    command: str | None = None
    title: str | None = None
    notes: list[str] = field(default_factory=list)
    # who decodes PNG and TIFF files (segconsist.io.open_frames's decoder=)
    decoder: str = "auto"
    # the most pixels of one decoded frame (open_frames's max_pixels=; None: the default)
    max_pixels: int | None = None

    @property
    def mode(self) -> str:
        if self.link:
            return "link-components" if self.components else "link-labels"
        return "components" if self.components else "labels"

    @property
    def quiet(self) -> bool:
        """No bars and no messages on standard error (only warnings)."""
        return self.progress is not None and self.progress is not True


def is_path(value: Any) -> bool:
    return isinstance(value, (str, os.PathLike))


def _refuse(condition: bool, message: str) -> None:
    if condition:
        raise ComparisonError(message)


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def check(settings: Settings) -> None:
    """Refuse what the command line's types and choices refuse there, with the keyword's name."""
    s = settings
    for name, least in (
        ("offset_a", None),
        ("offset_b", None),
        ("background_a", None),
        ("background_b", None),
        ("min_size", 0),
        ("chunk_frames", 1),
        ("min_frames", 1),
        ("review_crops", 0),
        ("crops_per_stretch", 0),
        ("strip_frames", 0),
        ("object_figures", 0),
    ):
        value = getattr(s, name)
        if not _is_int(value):
            raise TypeError(f"{name}={value!r}: expected an integer")
        _refuse(least is not None and value < least, f"{name}={value}: must be {least} or more")
    if s.max_pixels is not None:
        if not _is_int(s.max_pixels):
            raise TypeError(f"max_pixels={s.max_pixels!r}: expected an integer or None")
        _refuse(s.max_pixels < 1, f"max_pixels={s.max_pixels}: must be 1 or more")
    if s.threads is not None:
        if not _is_int(s.threads):
            raise TypeError(f"threads={s.threads!r}: expected an integer or None")
        _refuse(s.threads < 1, f"threads={s.threads}: must be 1 or more")
    for name in ("threshold", "link_min_iou", "link_min_overlap"):
        value = getattr(s, name)
        if not _is_number(value):
            raise TypeError(f"{name}={value!r}: expected a number")
        _refuse(not 0.0 <= value <= 1.0, f"{name}={value}: must lie in [0, 1]")
    for name in ("ignore_a", "ignore_b", "foreground_a"):
        values = getattr(s, name)
        if not all(_is_int(value) for value in values):
            raise TypeError(f"{name}={values!r}: expected integers")
    for name, value, allowed in (
        ("format_a", s.format_a, (None,) + FORMATS),
        ("format_b", s.format_b, (None,) + FORMATS),
        ("draw_order", s.draw_order, DRAW_ORDERS),
        ("connectivity", s.connectivity, (1, 2)),
        ("mot_origin", s.mot_origin, (0, 1)),
        ("decoder", s.decoder, DECODERS),
    ):
        _refuse(value not in allowed, f"{name}={value!r}: expected one of {allowed}")
    if s.frames is not None:
        _refuse(
            len(s.frames) != 3 or not all(v is None or _is_int(v) for v in s.frames),
            f"frames={s.frames!r}: expected (start, stop, step), each an integer or None",
        )
        _refuse(s.frames[2] is not None and s.frames[2] <= 0, "frames: the step must be positive")
    _check_truth(s)
    if s.video is not None and not is_path(s.video):
        raise TypeError(f"video={s.video!r}: expected the path of a folder of video frames")
    progress = s.progress
    if not (progress is None or isinstance(progress, bool) or callable(progress)):
        raise TypeError(f"progress={progress!r}: expected None, True, False or a callable")
    # what only makes sense together (the command line's messages)
    _refuse(
        bool(s.foreground_a) and not s.components,
        "--foreground-a needs --components (A is then a foreground mask)",
    )
    _refuse(
        bool(s.min_size or s.connectivity != 2) and not (s.components or s.link),
        "--min-size and --connectivity need --components or --link",
    )
    if s.scheduler is not None or s.dask:
        _refuse(
            s.scheduler is not None and s.dask,
            "--scheduler and --dask exclude each other (a scheduler's cluster, or a local one)",
        )
        flag = "--dask" if s.dask else "--scheduler"
        _refuse(
            s.link,
            f"--link cannot run with {flag}: linking objects over frames is sequential "
            "(each frame needs the one before) and cannot be split into tasks; leave out "
            f"{flag} or --link",
        )
        _refuse(
            s.scheduler is not None and ":" not in s.scheduler,
            f"--scheduler {s.scheduler}: not a dask.distributed address (e.g. tcp://host:8786)",
        )
        _refuse(
            not (is_path(s.a) and is_path(s.b)),
            f"{flag}: A and B must be paths (the workers open them themselves)",
        )
        need_dask(flag)


def _check_truth(s: Settings) -> None:
    """The calibration's options: types, range, and what needs ``truth``."""
    for name in ("truth_foreground", "ignore_truth"):
        values = getattr(s, name)
        if not all(_is_int(value) for value in values):
            raise TypeError(f"{name}={values!r}: expected integers")
    if not _is_number(s.failure_below):
        raise TypeError(f"failure_below={s.failure_below!r}: expected a number")
    _refuse(
        not 0.0 < s.failure_below <= 1.0, f"failure_below={s.failure_below}: must lie in (0, 1]"
    )
    if s.truth is None:
        given = [
            flag
            for flag, value in (
                ("--truth-b", s.truth_b is not None),
                ("--truth-foreground", bool(s.truth_foreground)),
                ("--ignore-truth", bool(s.ignore_truth)),
                ("--failure-below", s.failure_below != 0.5),
            )
            if value
        ]
        _refuse(bool(given), f"{', '.join(given)} needs --truth (the ground truth of A)")


def need_dask(flag: str) -> None:
    """Raise a ComparisonError naming ``flag`` when dask or dask.distributed is missing."""
    try:
        import distributed  # noqa: F401

        import dask  # noqa: F401  (the distributed runner needs both)
    except ImportError:
        raise ComparisonError(
            f"{flag} needs dask and dask.distributed: pip install 'segconsist[dask]'"
        ) from None


def shown(value: Any) -> str:
    """How the report names an input: the path as given, or what kind of object it is."""
    if is_path(value):
        return os.fspath(value)
    shape = getattr(value, "shape", None)
    return f"an array of shape {tuple(shape)}" if shape is not None else type(value).__name__


def replaced(settings: Settings, **changes: Any) -> Settings:
    values = {item.name: getattr(settings, item.name) for item in fields(settings)}
    values.update(changes)
    return Settings(**values)


def python_call(settings: Settings) -> str:
    """The call, as the manifest and the report record it when no command line is given."""
    defaults = Settings(a=None, b=None)
    parts = [repr(shown(settings.a)), repr(shown(settings.b))]
    if settings.out is not None:
        parts.append(f"out={os.fspath(settings.out)!r}")
    for item in fields(Settings):
        if item.name in ("a", "b", "out", "command", "progress"):
            continue
        value = getattr(settings, item.name)
        if item.name in ("mask", "speeds", "truth", "truth_b", "video"):
            if value is not None:
                parts.append(f"{item.name}={shown(value)!r}")
        elif value != getattr(defaults, item.name):
            parts.append(f"{item.name}={value!r}")
    return f"segconsist.compare({', '.join(parts)})"
