"""A comparison's calibration against ground truth: ``compare(truth=...)``.

After the per-frame tables of A against B are complete (all chunks, computed now or resumed from
the journal), one more pass reads A and the truth frames (and B and ``truth_b``), counts the
tables of A's objects (as compared: components and links replayed from the stored tables)
against the truth, and hands them to :func:`segconsist.calibrate` as FrameOverlaps. The pass is
not journaled: it depends only on the final tables and the truth files, so a resumed run
computes the same calibration as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import itertools
from pathlib import Path
from typing import Any

import numpy as np

from .._frames.truth import truth_objects
from .._report.calibration_section import render_section
from .._shared.errors import ComparisonError, FrameReadError
from .._shared.threads import usable_cores
from ..calibration import Calibration, calibrate
from ..io import read_pairs
from ..tables import FrameOverlaps, overlap_frames
from . import parameters
from .journal import chunk_identities

#: The files a calibration adds to the output folder.
CALIBRATION_FILES = tuple(
    f"calibration_{name}.csv" for name in ("curves", "summary", "steps", "missed")
) + ("calibration-pr.png",)


def _truth_tables(settings, inputs, source, truth, numbers, objects_of, ignore) -> FrameOverlaps:
    """The tables of ``source``'s frames (through ``objects_of``) against ``truth``'s."""

    threads = settings.threads or usable_cores()
    pairs = read_pairs(source, truth, numbers, threads=threads, window=8 * threads)
    with contextlib.closing(pairs):
        left, right = itertools.tee(pairs)
        frames = (objects_of(number, frame) for number, frame, _ in left)
        truth_frames, ignore_truth = truth_objects(
            (frame for _, _, frame in right),
            settings.truth_foreground or None,
            settings.ignore_truth,
        )
        return overlap_frames(
            frames,
            truth_frames,
            ignore_a=ignore,
            ignore_b=ignore_truth,
            mask=inputs.mask,
            threads=settings.threads,
        )


def calibration_of(settings, inputs, tables, consistency) -> Calibration | None:
    """The calibration of the comparison's consistency, or None without ``truth``."""
    if settings.truth is None:
        return None
    numbers = [int(number) for number in tables.numbers]
    position = {number: k for k, number in enumerate(numbers)}
    objects = parameters.objects_of_a(settings)

    def objects_of_a(number: int, raw: np.ndarray) -> np.ndarray:
        return objects.replay(raw, *tables.mapping(position[number]))

    try:
        fo_a = _truth_tables(
            settings,
            inputs,
            inputs.source_a,
            inputs.truth,
            numbers,
            objects_of_a,
            objects.ignore_labels,
        )
        fo_b = None
        if settings.truth_b is not None:
            fo_b = _truth_tables(
                settings,
                inputs,
                inputs.source_b,
                inputs.truth_b,
                numbers,
                lambda number, frame: frame,
                list(settings.ignore_b),
            )
    except (FrameReadError, ValueError, TypeError) as error:
        raise ComparisonError(f"reading the truth: {error}") from None
    return calibrate(
        consistency,
        fo_a,
        truth_b=fo_b,
        failure_below=settings.failure_below,
        truth_foreground=settings.truth_foreground or None,
        ignore_truth=settings.ignore_truth,
        background_truth=0,
        threads=settings.threads,
    )


def write_calibration(calibration: Calibration, folder: Path) -> tuple[list[str], str]:
    """Write the calibration's CSVs and figure into ``folder``; its names and report section."""
    calibration.write_csv(folder)
    section = render_section(calibration, folder)
    return list(CALIBRATION_FILES), section


def described(settings, inputs) -> dict[str, Any]:
    """What the calibration depends on beyond the tables and the truth's values in memory (for
    the output folder's final key): the truth files' identities and the options."""

    truth_b = inputs.truth_b if inputs.truth_b is not None else inputs.truth
    (files,) = chunk_identities(inputs.truth, truth_b, [inputs.numbers])
    return dict(
        with_truth_b=settings.truth_b is not None,
        files=files,
        truth_foreground=list(settings.truth_foreground),
        ignore_truth=list(settings.ignore_truth),
        failure_below=settings.failure_below,
    )
