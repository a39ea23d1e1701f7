"""Ground truth for the calibration: reading it, cutting it into objects, its kernel tables.

:func:`truth_overlaps` gives the contingency tables of a segmentation (A or B) against the truth
for :func:`segconsist.calibrate`, from any form of truth; :func:`truth_objects` is the one place
where class masks are cut into truth objects and ignored values get their label, so that the
comparison's own pass over the truth frames (:mod:`segconsist._job.calibrating`) counts exactly as
``calibrate`` does.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from ..io import FrameSource, open_frames
from ..objects import label_components
from ..tables import FrameOverlaps, overlap_frames

#: The label that truth pixels to be ignored get when ``truth_foreground`` cuts truth into objects.
IGNORED = int(np.iinfo(np.uint32).max)


def frames_at(source: Any, numbers: np.ndarray, name: str) -> Any:
    """The frames of ``source`` for the consistency's frame numbers.

    Paths and FrameSources are opened with :func:`segconsist.io.open_frames` and restricted to
    the frame numbers; arrays and iterables are taken position by position.
    """

    if isinstance(source, (str, os.PathLike)):
        source = open_frames(source)
    if isinstance(source, FrameSource):
        missing = np.setdiff1d(numbers, source.numbers)
        if missing.size:
            shown = ", ".join(str(n) for n in missing[:8])
            raise ValueError(
                f"{name} ({source.name}) has no frame {shown}"
                f"{' ...' if missing.size > 8 else ''}: it must hold every frame of the "
                "consistency (were the consistency's frame_numbers= given, e.g. a.numbers?)"
            )
        return source.select(list(numbers))
    return source


def _cut(frames: Iterable[Any], foreground, ignore, min_size: int) -> Iterator[np.ndarray]:

    for frame in frames:
        frame = np.asarray(frame)
        labels = label_components(np.isin(frame, foreground), min_size=min_size, connectivity=2)
        if ignore:
            labels[np.isin(frame, ignore)] = IGNORED
        yield labels


def truth_objects(
    frames: Any, foreground: Sequence[int] | None, ignore: Sequence[int], min_size: int = 0
) -> tuple[Any, tuple[int, ...]]:
    """Truth frames as objects, and the truth labels the kernel must leave out of every count.

    Without ``foreground`` the frames are the objects and ``ignore`` is left out. With it, the
    pixels of the ``foreground`` values are cut into 8-connected components (one object each,
    those under ``min_size`` pixels dropped), the ``ignore`` pixels get the label
    :data:`IGNORED` (then the one left out) and everything else is background 0.
    """
    ignore = tuple(int(value) for value in ignore)
    if foreground is None:
        return frames, ignore
    return _cut(frames, foreground, ignore, min_size), (IGNORED,) if ignore else ()


def truth_overlaps(
    truth: Any, frames_of_segmentation: Any, numbers: np.ndarray, *, who: str, options: dict
) -> FrameOverlaps:
    """The contingency tables of a segmentation (A or B) against truth, from any truth form."""
    if isinstance(truth, FrameOverlaps):
        if len(truth) != len(numbers):
            raise ValueError(
                f"the truth tables of {who} have {len(truth)} frames, the consistency has "
                f"{len(numbers)}"
            )
        return truth
    name = "a" if who == "A" else "b"
    if frames_of_segmentation is None:
        raise TypeError(
            f"to compute the truth IoUs of {who}, pass {name}= (the frames of {who}), "
            f"or pass its truth tables as a FrameOverlaps"
        )
    frames = frames_at(frames_of_segmentation, numbers, name)
    truth_frames, ignore = truth_objects(
        frames_at(truth, numbers, "truth" if who == "A" else "truth_b"),
        options["foreground"],
        options["ignore"],
        options["min_size"],
    )
    if isinstance(frames, np.ndarray) != isinstance(truth_frames, np.ndarray):
        frames, truth_frames = iter(frames), iter(truth_frames)
    truth_name = "truth" if who == "A" else "truth_b"
    try:
        fo = overlap_frames(frames, truth_frames, ignore_b=ignore, threads=options["threads"])
    except ValueError as error:
        # overlap_frames names its arguments a and b; here they are the segmentation and its truth
        names = {"a": name, "b": truth_name}
        message = re.sub(r"\b([ab]) has shape", lambda m: f"{names[m[1]]} has shape", str(error))
        raise ValueError(f"{who} against its truth ({truth_name}=): {message}") from None
    if len(fo) != len(numbers):
        raise ValueError(
            f"{who} and its truth have {len(fo)} frames, the consistency has {len(numbers)}"
        )
    return fo
