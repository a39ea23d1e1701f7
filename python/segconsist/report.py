"""The output of a comparison: tables, figures, crops and one self-contained ``report.html``.

The report opens with the summary (the paper's Table 1 in total) and the review list: the
critical stretches, longest first, each with its object's consistency curve and overlay crops of
its worst frames (over the video, with ``video=``), and a slider that steps through every frame
of the stretch, so that a person can skip the consistent majority of the sequence. Figures are
embedded as base64 images; the page loads nothing else (see :mod:`segconsist._report.page`).

Every file is written under a temporary name and renamed into place
(``segconsist._shared.files``), so an interruption never leaves a half-written file under its
final name.
"""

from __future__ import annotations

import base64
import concurrent.futures
import ctypes
import io
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._report.calibration_section import render_section
from ._report.crops import TILE, StripWriter, overlay_crop, strip_tile
from ._report.page import (  # noqa: F401  (render_html, STATUS_SCRIPT: see __all__)
    CRITICAL,
    STATUS_SCRIPT,
    Crop,
    Stretch,
    Strip,
    render_article,
    render_html,
)
from ._shared.files import atomic_path, write_bytes_atomically
from ._shared.threads import usable_cores
from .plot import CurveCanvas

# What a user calls; the page's parts (render_html, STATUS_SCRIPT) stay importable from here
# for the tests but belong to segconsist._report.
__all__ = ["write_outputs", "listed_stretches", "worst_frames", "overlay_crop", "render_section"]


# ----------------------------------------------------------------------------------------------
# Choosing what to draw


def worst_frames(frames: np.ndarray, values: np.ndarray, count: int) -> list[int]:
    """The ``count`` frames of a stretch with the lowest consistency, spread over the stretch.

    Lowest value first; among equal values the frame nearest the middle of the stretch. Frames
    are taken at least ``len // (count + 1)`` apart while that is possible, so that a stretch
    of zeros gives frames from its whole length rather than a run of neighbours.

    Parameters
    ----------
    frames : ndarray of int
        The frame numbers of the stretch, ascending.
    values : ndarray of float
        The consistency of each of those frames.
    count : int
        How many frames to choose.

    Returns
    -------
    list of int
        Frame numbers, ascending.
    """
    frames = np.asarray(frames)
    values = np.asarray(values, dtype=np.float64)
    if count <= 0 or frames.size == 0:
        return []
    centre = (frames.min() + frames.max()) / 2.0
    order = np.lexsort((frames, np.abs(frames - centre), values))
    spacing = max(1, frames.size // (count + 1))
    chosen: list[int] = []
    for gap in (spacing, 1):
        for index in order:
            frame = int(frames[index])
            if len(chosen) == count:
                break
            if frame not in chosen and all(abs(frame - other) >= gap for other in chosen):
                chosen.append(frame)
    return sorted(chosen)


# ----------------------------------------------------------------------------------------------
# Files of a comparison


class _NoBar:
    def update(self, count: int) -> None:
        pass

    def close(self) -> None:
        pass


def _object_name(object_id: Any) -> str:
    return f"object-{int(object_id):06d}"


def listed_stretches(analysis: Any) -> Any:
    """The rows of ``review.csv``: the critical stretches, then the other patterns.

    Parameters
    ----------
    analysis : Consistency or Comparison
        Anything with the ``review`` and ``table`` of a comparison (and, when found, its
        ``patterns``).

    Returns
    -------
    pandas.DataFrame
        Columns as :meth:`Consistency.review_list`, then ``mean_best_union`` and ``kind``
        (``critical``, or a kind of :meth:`Consistency.patterns`), index from 0.
    """
    import pandas as pd

    critical = analysis.review.copy()
    critical["mean_best_union"] = _mean_best_union(analysis.table, critical)
    critical["kind"] = CRITICAL
    patterns = getattr(analysis, "patterns", None)
    if patterns is None or not len(patterns):
        return critical
    return pd.concat([critical, patterns[list(critical.columns)]], ignore_index=True)


def _mean_best_union(table: Any, stretches: Any) -> np.ndarray:
    """The mean of ``consistency_best_union`` over each stretch's rows."""
    means = np.full(len(stretches), np.nan)
    if not len(stretches):
        return means
    by_object = {
        int(obj): (rows["frame"].to_numpy(), np.cumsum(rows["consistency_best_union"].to_numpy()))
        for obj, rows in table.sort_values(["object", "frame"]).groupby("object", sort=False)
    }
    columns = zip(
        stretches["object"].tolist(),
        stretches["first_frame"].tolist(),
        stretches["last_frame"].tolist(),
    )
    for k, (obj, first, last) in enumerate(columns):
        frames, total = by_object[int(obj)]
        lo = int(np.searchsorted(frames, first, side="left"))
        hi = int(np.searchsorted(frames, last, side="right"))
        if hi > lo:
            means[k] = (total[hi - 1] - (total[lo - 1] if lo else 0.0)) / (hi - lo)
    return means


#: The most frames the frame-by-frame strips of one report hold in all (``strip_frames=``). A
#: tile costs about as much to draw as to decode its frame again, so an uncapped review of
#: long stretches costs many times the comparison itself.
STRIP_FRAMES = 1000


def _plan_stretches(
    listed: Any,
    table: Any,
    *,
    review_crops: int,
    crops_per_stretch: int,
    strip_frames: int = STRIP_FRAMES,
) -> list[Stretch]:
    """The stretches the page shows in full: the longest ``review_crops`` of each kind.

    In the page's order (the critical stretches by rank, then each other kind), a stretch is
    stepped through frame by frame when its frames fit in what is left of ``strip_frames``;
    the others show their curve and their worst frames only."""
    import pandas as pd

    by_object = {}
    for obj, rows in table.groupby("object", sort=False):
        frames = rows["frame"].to_numpy()
        by_object[int(obj)] = (rows, frames, bool(np.all(frames[1:] >= frames[:-1])))
    shown: dict[str, int] = {}
    chosen = []  # positions in listed of the stretches shown in full
    for k, kind in enumerate(listed["kind"].tolist()):
        if shown.get(kind, 0) < review_crops:
            shown[kind] = shown.get(kind, 0) + 1
            chosen.append(k)
    planned = []
    # the rows at once, each value of its column's type (a lookup a column a row is slow)
    for k, row in zip(chosen, listed.iloc[chosen].to_dict("records")):
        rows, frames, ordered = by_object[int(row["object"])]
        first, last = row["first_frame"], row["last_frame"]
        if ordered:  # the table's order: a stretch's rows are a slice of its object's
            lo, hi = np.searchsorted(frames, first, "left"), np.searchsorted(frames, last, "right")
            inside = rows.iloc[lo:hi]
        else:
            inside = rows[(frames >= first) & (frames <= last)]
        numbers = inside["frame"].to_numpy()
        best = {
            int(n): (None if pd.isna(s) else int(s))
            for n, s in zip(numbers.tolist(), inside["best_segment"].tolist())
        }
        worst = worst_frames(numbers, inside["max_consistency"].to_numpy(), crops_per_stretch)
        planned.append(Stretch.of_row(row, rank=k + 1, rows=inside, best=best, crop_frames=worst))
    left = max(0, int(strip_frames))
    for stretch in planned:
        stretch.stepped = len(stretch.rows) <= left
        left -= stretch.n_tiles
    return planned


def write_outputs(
    folder: Path,
    *,
    analysis: Any,
    read_frames: Callable[[Sequence[int]], Iterator[tuple[int, np.ndarray, np.ndarray]]],
    threshold: float,
    min_frames: int,
    review_crops: int,
    crops_per_stretch: int,
    object_figures: int,
    background_b: int,
    info: dict[str, Any],
    strip_frames: int = STRIP_FRAMES,
    workers: int = 1,
    quiet: bool = False,
    video: Any = None,
    progress: Callable[[int], Any] | None = None,
    sections: Sequence[str] = (),
) -> list[str]:
    """Write the tables, figures, crops and report of one comparison into ``folder``.

    Parameters
    ----------
    folder : Path
        The output folder (it exists).
    analysis : object
        With attributes ``consistency`` (:class:`~segconsist.Consistency`), ``table`` (its
        table with a ``category`` column), ``summary``, ``review`` and (optionally)
        ``patterns`` (:meth:`Consistency.patterns`).
    read_frames : callable
        ``read_frames(numbers)`` yields ``(number, a, b)`` for those frame numbers, ascending:
        the label frames of A (objects as compared) and B, with every pixel the table did not
        count set to background, for the crops.
    threshold, min_frames : float, int
        The good-stretch test the analysis used (drawn in the figures).
    review_crops, crops_per_stretch : int
        Crops are drawn for the ``review_crops`` longest critical stretches and as many of
        each other kind, ``crops_per_stretch`` worst frames each, and every frame of each of
        them for the frame-by-frame review, within ``strip_frames``.
    object_figures : int
        At most this many per-object figures (the objects present in most frames first).
    background_b : int
        B's "no segment" label.
    info : dict
        About the run, for the report: title, a, b, command, version, frames, notes, ...
    strip_frames : int, default ``STRIP_FRAMES`` (1000)
        The most frames the frame-by-frame strips hold in all. In the page's order (critical
        stretches by rank, then the other kinds), a stretch shown in full gets its strip
        when its frames fit in what is left; the page says which stretches have none.
    workers : int, default 1
        At most this many processes draw the curves (matplotlib draws in one thread per
        process); never more than the usable cores or the curves to draw.
    quiet : bool, default False
        No progress bar (when ``progress`` is not given).
    video : VideoFrames, optional
        The video frames the crops are drawn over (else grey).
    progress : callable, optional
        ``progress(total)`` returns a bar (``update(n)``, ``close()``) over the figures, crops
        and files written.
    sections : sequence of str
        More HTML for the page, after the summary (see :func:`render_html`).

    Returns
    -------
    list of str
        The files written, relative to ``folder``.

    Examples
    --------
    >>> write_outputs(folder, analysis=analysis, read_frames=reader, ...)  # doctest: +SKIP
    """
    job = _Job(
        folder=Path(folder),
        analysis=analysis,
        frames=_Frames(Path(folder), read_frames, video, background_b),
        threshold=threshold,
        min_frames=min_frames,
        review_crops=review_crops,
        crops_per_stretch=crops_per_stretch,
        strip_frames=strip_frames,
        object_figures=object_figures,
        info=info,
        workers=workers,
        sections=list(sections),
    )
    return _write(job, progress)


@dataclass
class _Job:
    """What :func:`write_outputs` was asked for."""

    folder: Path
    analysis: Any
    frames: _Frames
    threshold: float
    min_frames: int
    review_crops: int
    crops_per_stretch: int
    strip_frames: int
    object_figures: int
    info: dict[str, Any]
    workers: int
    sections: list[str]


def _write(job: _Job, progress: Callable[[int], Any] | None) -> list[str]:
    folder, analysis = job.folder, job.analysis
    listed = listed_stretches(analysis)
    stretches = _plan_stretches(
        listed,
        analysis.table,
        review_crops=job.review_crops,
        crops_per_stretch=job.crops_per_stretch,
        strip_frames=job.strip_frames,
    )
    curve_jobs = _curve_jobs(analysis.table, job.object_figures)
    if curve_jobs:
        (folder / "figures").mkdir(exist_ok=True)
    if any(stretch.crop_frames for stretch in stretches):
        (folder / "crops").mkdir(exist_ok=True)
    n_tiles = sum(stretch.n_tiles for stretch in stretches)
    n_crop_frames = sum(len(stretch.crop_frames) for stretch in stretches)
    bar = progress(len(curve_jobs) + n_crop_frames + n_tiles + 5) if progress else _NoBar()
    setup = (analysis.consistency, job.threshold, job.min_frames, job.frames)
    assembly = _Assembly(stretches, folder=folder, figures=dict(curve_jobs))
    try:
        with _Painter(
            setup, assembly, workers=job.workers, curves=len(curve_jobs), tiles=n_tiles
        ) as painter:
            curves = [
                ((str(folder / name), obj), name)
                for obj, name in _longest_first(curve_jobs, analysis.table)
            ]
            if painter.pool is None:
                # here, the curves first: a stretch's article is rendered once its curve and
                # its pieces are in
                painter.draw_curves(curves, bar)
                painter.submit_stretches(stretches, bar)
                written = _write_tables(folder, analysis, bar)
            else:
                # the workers draw the pieces; here, meanwhile, the tables and the curves
                painter.submit_stretches(stretches, bar)
                written = _write_tables(folder, analysis, bar)
                painter.draw_curves(curves, bar)
        no_video = assembly.finish()
        written += [name for _, name in curve_jobs]
        written += assembly.files
        with atomic_path(folder / "review.csv") as tmp:
            _review_csv(listed, stretches).to_csv(tmp)
        written.append("review.csv")
        bar.update(1)
        page = render_html(
            analysis=analysis,
            info=dict(job.info, no_video=no_video, strip_frames=job.strip_frames),
            figures=dict(curve_jobs),
            folder=folder,
            threshold=job.threshold,
            min_frames=job.min_frames,
            stretches=stretches,
            listed=listed,
            sections=job.sections,
            encoded=assembly.encoded,
            articles=assembly.articles,
        )
        write_bytes_atomically(folder / "report.html", page.encode("utf-8"))
        written.append("report.html")
        bar.update(1)
    finally:
        bar.close()
    return written


def _write_tables(folder: Path, analysis: Any, bar: Any) -> list[str]:
    """``table.parquet``, ``table.csv`` and ``summary.csv``."""
    table, summary = analysis.table, analysis.summary
    writers = {
        "table.parquet": lambda tmp: table.to_parquet(tmp, index=False),
        "table.csv": lambda tmp: table.to_csv(tmp, index=False),
        "summary.csv": lambda tmp: summary.to_csv(tmp, index_label="object"),
    }
    for name, writer in writers.items():
        with atomic_path(folder / name) as tmp:
            writer(tmp)
        bar.update(1)
    return list(writers)


def _curve_jobs(table: Any, object_figures: int) -> list[tuple[int, str]]:
    """(object, file) of each curve to draw: every object, or the longest-lived of many."""
    counts = table["object"].value_counts()
    by_presence = sorted(counts.index, key=lambda obj: (-int(counts[obj]), int(obj)))
    drawn_objects = sorted(int(obj) for obj in by_presence[: max(0, object_figures)])
    return [(obj, f"figures/{_object_name(obj)}.png") for obj in drawn_objects]


def _longest_first(curve_jobs: list[tuple[int, str]], table: Any) -> list[tuple[int, str]]:
    """The curves to draw, the objects present in most frames first."""
    counts = table["object"].value_counts()
    return sorted(curve_jobs, key=lambda job: (-int(counts.get(job[0], 0)), job[0]))


def _review_csv(listed: Any, stretches: Sequence[Stretch]) -> Any:
    """``review.csv``: the listed stretches ranked from 1, with the frames of their crops."""
    import pandas as pd

    crop_frames = {stretch.rank: stretch.crop_frames for stretch in stretches}
    out = listed.copy()
    columns = list(out.columns)
    out["crop_frames"] = [
        " ".join(str(frame) for frame in crop_frames.get(rank, []))
        for rank in range(1, len(out) + 1)
    ]
    # the columns review.csv always had come first; the new ones (kind, ...) after them
    first = [c for c in columns if c not in ("mean_best_union", "kind")] + ["crop_frames"]
    out = out[first + ["mean_best_union", "kind"]]
    out.index = pd.RangeIndex(1, len(out) + 1, name="rank")  # ranked from 1, as on the page
    return out


class _Drawing:
    """Draws one piece of the review: reads its frames once and paints the crops and strip
    tiles of every stretch that has work in them."""

    def __init__(self, folder: Path, *, background_b: int, video: Any):
        self.folder = folder
        self.background_b = background_b
        self.video = video
        self.files: list[str] = []
        self.encoded: dict[str, str] = {}  # file -> its PNG in base64, for the page
        self._about: dict[str, dict[str, Any]] = {}  # what each crop file found

    def draw(self, piece: _Piece, read_frames: Callable[..., Any]) -> _Drawn:
        crops_at: dict[int, list[_Part]] = {}
        tiles_at: dict[int, list[_Part]] = {}
        for part in piece.parts:
            for number in part.crops:
                crops_at.setdefault(number, []).append(part)
            for number in part.tiles:
                tiles_at.setdefault(number, []).append(part)
        drawn = _Drawn(
            tiles={part.rank: {} for part in piece.parts if part.tiles},
            crops={part.rank: [] for part in piece.parts if part.crops},
            files=self.files,
            no_video=[],
            encoded=self.encoded,
        )
        for number, a, b in read_frames(piece.frames):
            frame_video = None if self.video is None else self.video.read(number)
            if self.video is not None and frame_video is None:
                drawn.no_video.append(int(number))
            for part in crops_at.get(number, []):
                crop = self._crop(number, a, b, part.object, frame_video)
                drawn.crops[part.rank].append(crop)
            for part in tiles_at.get(number, []):
                drawn.tiles[part.rank][number] = strip_tile(
                    a,
                    b,
                    part.object,
                    video=frame_video,
                    best=part.tiles[number],
                    background_b=self.background_b,
                )
        return drawn

    def _crop(self, number: int, a: np.ndarray, b: np.ndarray, obj: int, video: Any) -> Crop:
        """The crops of one frame: the best segment, and every segment when there are two."""
        name = f"crops/{_object_name(obj)}_frame-{number:06d}"
        drawn = {}
        for kind, all_segments in (("best", False), ("segments", True)):
            if kind == "segments" and drawn["best"]["n_segments"] < 2:
                break  # with fewer than two segments the best crop shows all there is
            path = f"{name}_{kind}.png"
            if path not in self.files:
                picture, about = overlay_crop(
                    a,
                    b,
                    obj,
                    background_b=self.background_b,
                    all_segments=all_segments,
                    video=video,
                    legend=False,
                )
                self.encoded[path] = _save_png(self.folder / path, picture)
                self.files.append(path)
                self._about[path] = about
            drawn[kind] = dict(self._about[path], file=path)
        no_video = self.video is not None and video is None
        return Crop(frame=int(number), panels=drawn, no_video=no_video)


def _finish_strip(writer: StripWriter, rows: Any, no_video: list[int]) -> Strip:
    """The strip's tiles as JPEG, with a caption per frame and the worst frame to show first."""
    missing = set(no_video)
    captions = []
    for number, value, category in zip(
        rows["frame"].tolist(), rows["max_consistency"].tolist(), rows["category"].tolist()
    ):
        about = writer.about.get(number, {})
        segment = about.get("best_segment")
        match = "no segment" if segment is None else f"best segment {segment}"
        text = f"frame {number}: {match}, consistency {value:.2f} ({category.replace('_', ' ')})"
        if number in missing:
            text += "; no video frame"
        captions.append(text)
    values = rows["max_consistency"].to_numpy()
    return Strip(
        frames=[int(n) for n in writer.frames],
        captions=captions,
        columns=writer.columns,
        tile=list(TILE),
        jpeg=writer.encode(),
        start=int(np.argmin(values)) if values.size else 0,
    )


# ----------------------------------------------------------------------------------------------
# The drawing pool: the stretches' strips and crops, in pieces of frames, in forked processes
# when there is enough to draw for the pool to pay; the curves (one reused matplotlib canvas a
# process) here meanwhile, shared with the workers once their pieces are done


@dataclass
class _Frames:
    """How a worker reads and draws frames: fixed before the pool forks, and inherited (never
    pickled, so ``read_frames`` may hold open files)."""

    folder: Path
    read_frames: Callable[[Sequence[int]], Iterator[tuple[int, np.ndarray, np.ndarray]]]
    video: Any
    background_b: int


@dataclass
class _Part:
    """What one piece of the review draws of one stretch."""

    rank: int
    object: int
    tiles: dict[int, int | None]  # frame -> the table's best segment, a strip tile each
    crops: list[int]  # the stretch's crop frames among the piece's


@dataclass
class _Piece:
    """A run of the frames the review needs, read once, and what each stretch draws of it."""

    frames: list[int]  # ascending
    parts: list[_Part]


@dataclass
class _Drawn:
    """What one piece drew, by the stretches' ranks."""

    tiles: dict[int, dict[int, tuple[np.ndarray | None, dict[str, Any]]]]  # frame -> tile
    crops: dict[int, list[Crop]]
    files: list[str]
    no_video: list[int]
    encoded: dict[str, str]  # file -> base64, for the page


#: The most frames of one piece of the review: a stack the frame reader decodes at once.
PIECE_FRAMES = 32


def _pieces(stretches: Sequence[Stretch], workers: int) -> list[_Piece]:
    """Every frame the stretches' crops and strips need, once, cut into runs of consecutive
    frames: pieces small enough that the workers end together, each frame read by one; the
    longest strips' first."""
    tiles_at: dict[int, list[Stretch]] = {}
    crops_at: dict[int, list[Stretch]] = {}
    for stretch in stretches:
        for number in stretch.crop_frames:
            crops_at.setdefault(int(number), []).append(stretch)
        if stretch.n_tiles:
            for number in stretch.rows["frame"].tolist():
                tiles_at.setdefault(int(number), []).append(stretch)
    numbers = sorted(set(tiles_at) | set(crops_at))
    # at least two pieces a worker when there are frames for them
    size = max(1, min(PIECE_FRAMES, -(-len(numbers) // (2 * max(1, workers)))))
    pieces = []
    for start in range(0, len(numbers), size):
        frames = numbers[start : start + size]
        parts: dict[int, _Part] = {}  # by rank
        for number in frames:
            for stretch in tiles_at.get(number, []):
                _part_of(parts, stretch).tiles[number] = stretch.best[number]
            for stretch in crops_at.get(number, []):
                _part_of(parts, stretch).crops.append(number)
        pieces.append(_Piece(frames, list(parts.values())))
    # The pieces of the longest strips first (in frame order): the last pieces to come back
    # then finish short strips, quick to encode while nothing else is left to draw.
    tiles = {stretch.rank: stretch.n_tiles for stretch in stretches}
    pieces.sort(key=lambda piece: -max((tiles[part.rank] for part in piece.parts), default=0))
    return pieces


def _part_of(parts: dict[int, _Part], stretch: Stretch) -> _Part:
    if stretch.rank not in parts:
        parts[stretch.rank] = _Part(stretch.rank, stretch.object, {}, [])
    return parts[stretch.rank]


class _Assembly:
    """The review put together here as its parts come back from the workers: a strip is
    encoded as soon as its last tile arrives, and a stretch's article rendered as soon as its
    strip, crops and curve are in, while the workers draw on; the page at the end only joins
    what is ready."""

    def __init__(self, stretches: Sequence[Stretch], *, folder: Path, figures: dict[int, str]):
        self.by_rank = {stretch.rank: stretch for stretch in stretches}
        self.folder, self.figures = folder, figures
        self.writers: dict[int, StripWriter] = {}  # made at a strip's first tile, freed at its end
        self.tiles_left = {stretch.rank: stretch.n_tiles for stretch in stretches}
        self.crops_left = {stretch.rank: len(stretch.crop_frames) for stretch in stretches}
        self.extents: dict[int, dict[str, float]] = {}  # object -> its curve's axes
        self.encoded: dict[str, str] = {}  # file -> base64 of every curve and crop drawn
        self.articles: dict[int, str] = {}  # rank -> the stretch's article
        self.for_curve: dict[int, list[int]] = {}  # object -> ranks drawn but for its curve
        self.no_video: set[int] = set()
        self.files: list[str] = []
        for rank in self.by_rank:
            self._if_ready(rank)  # a stretch with nothing to draw waits for its curve only

    def add(self, drawn: _Drawn) -> None:
        """What one piece drew."""
        # a strip's captions name its frames without video: all its pieces' are in by its end
        self.no_video.update(drawn.no_video)
        self.files += drawn.files
        self.encoded.update(drawn.encoded)
        for rank, crops in drawn.crops.items():
            self.by_rank[rank].crops += crops
            self.crops_left[rank] -= len(crops)
        for rank, tiles in drawn.tiles.items():
            stretch = self.by_rank[rank]
            writer = self.writers.get(rank)
            if writer is None:
                frames = stretch.rows["frame"].tolist()
                writer = self.writers[rank] = StripWriter(frames)
            for number, (tile, about) in tiles.items():
                writer.place(number, tile, about)
            self.tiles_left[rank] -= len(tiles)
            if not self.tiles_left[rank]:
                stretch.strip = _finish_strip(writer, stretch.rows, self.no_video)
                del self.writers[rank]
        for rank in set(drawn.crops) | set(drawn.tiles):
            self._if_ready(rank)

    def add_curve(self, obj: int, extent: dict[str, float], name: str, data: str) -> None:
        """An object's curve: its axes (for the cursor) and its PNG ``name`` in base64."""
        self.extents[obj] = extent
        self.encoded[name] = data
        for rank in self.for_curve.pop(obj, []):
            self._render(rank)

    def _if_ready(self, rank: int) -> None:
        if self.tiles_left[rank] or self.crops_left[rank]:
            return
        obj = self.by_rank[rank].object
        if obj in self.figures and obj not in self.extents:
            self.for_curve.setdefault(obj, []).append(rank)
        else:
            self._render(rank)

    def _render(self, rank: int) -> None:
        stretch = self.by_rank[rank]
        if stretch.strip is not None:
            stretch.strip.extent = self.extents.get(stretch.object)
        self.articles[rank] = render_article(
            stretch, figures=self.figures, folder=self.folder, encoded=self.encoded
        )

    def finish(self) -> list[int]:
        """The frames drawn without a video frame (every part is in)."""
        return sorted(self.no_video)


_worker_setup: Any = None  # (consistency, threshold, min_frames, frames)
_worker_canvas: Any = None
#: Fewer curves than this, and fewer tiles than ``POOL_MIN_TILES``, are drawn here: forking
#: workers would cost more than it saves.
POOL_MIN_CURVES = 12
POOL_MIN_TILES = 150


def _start_worker(
    consistency: Any,
    threshold: float,
    min_frames: int,
    frames: _Frames,
    in_process: bool = False,
    parent: int | None = None,
) -> None:
    global _worker_setup, _worker_canvas
    _worker_setup = (consistency, threshold, min_frames, frames)
    _worker_canvas = None  # built by the first curve: a worker may draw only stretches
    if not in_process:
        # Ctrl-C reaches the whole process group: the parent stops the pool; a worker that took
        # it as KeyboardInterrupt would print a traceback. A handler inherited by fork goes too.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _die_with_parent(parent)


def _die_with_parent(parent: int | None) -> None:
    """End this worker when the process that forked it ends, even by SIGKILL.

    A killed parent never shuts its pool down, and a worker waiting for its next job would
    wait forever. Linux kills the worker itself (``PR_SET_PDEATHSIG``); elsewhere a thread
    watches for the worker being handed to another parent.
    """

    if parent is None:
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        watched = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux
        watched = False
    if os.getppid() != parent:  # the parent died before the watch began
        os._exit(1)
    if watched:
        return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="segconsist-parent-watch", daemon=True).start()


def _draw_curve(job: tuple[str, int]) -> tuple[int, dict[str, float], str]:
    """Draw one object's curve into its PNG; returns the object, the curve's axes (for the
    cursor) and the PNG in base64 (for the page)."""
    global _worker_canvas
    if _worker_canvas is None:
        consistency, threshold, min_frames, _ = _worker_setup
        _worker_canvas = CurveCanvas(consistency, threshold=threshold, min_frames=min_frames)
    path, obj = job
    extent = _worker_canvas.draw(obj)
    buffer = io.BytesIO()
    _worker_canvas.save(buffer)
    return obj, extent, _write_picture(Path(path), buffer.getvalue())


def _draw_piece(piece: _Piece) -> _Drawn:
    """Read the frames of one piece of the review once and draw its crops and strip tiles."""
    frames = _worker_setup[3]
    drawing = _Drawing(frames.folder, background_b=frames.background_b, video=frames.video)
    return drawing.draw(piece, frames.read_frames)


class _Painter:
    """Draws the stretches' pieces in a pool of forked processes and the curves here (see
    :meth:`draw_curves`), or everything here.

    At most ``workers`` processes, never more than the usable cores, and a pool only for
    ``POOL_MIN_CURVES`` curves or ``POOL_MIN_TILES`` tiles of strips or more; else everything
    is drawn in this process. What is drawn goes to ``assembly`` as it arrives.
    """

    def __init__(
        self,
        setup: tuple[Any, float, int, _Frames],
        assembly: _Assembly,
        *,
        workers: int,
        curves: int,
        tiles: int,
    ):

        self.pool = None
        self.assembly = assembly
        self.pending: dict[Any, tuple[str, Any, int]] = {}
        self.curve_files: dict[int, str] = {}  # object -> its curve's file, relative
        self.setup = setup
        self.workers = min(workers, usable_cores())
        enough = curves >= POOL_MIN_CURVES or tiles >= POOL_MIN_TILES
        if self.workers > 1 and enough and "fork" in multiprocessing.get_all_start_methods():
            # fork: the workers start at once, with the modules already imported (not
            # matplotlib: this process draws the curves while the workers draw the pieces)
            self.pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("fork"),
                initializer=_start_worker,
                initargs=(*setup, False, os.getpid()),
            )
        # this process draws too (the curves, and everything without a pool)
        _start_worker(*setup, in_process=True)

    def _collect(self, future: Any) -> None:
        kind, bar, count = self.pending.pop(future)
        self._keep(kind, future.result())
        bar.update(count)

    def _keep(self, kind: str, result: Any) -> None:
        if kind == "curve":
            obj, extent, data = result
            self.assembly.add_curve(obj, extent, self.curve_files[obj], data)
        else:
            self.assembly.add(result)

    def _submit(self, kind: str, job: Any, bar: Any, count: int) -> None:
        work = _draw_curve if kind == "curve" else _draw_piece
        if self.pool is None:
            self._keep(kind, work(job))
            bar.update(count)
            return
        self.pending[self.pool.submit(work, job)] = (kind, bar, count)
        # Keep submitting without waiting: the caller writes the tables meanwhile. The futures
        # are collected as they finish.
        self._collect_done()

    def draw_curves(self, curves: Sequence[tuple[tuple[str, int], str]], bar: Any) -> None:
        """Draw the curves ``((path, object), file in the folder)``, longest first: here while
        the workers draw the review's pieces, then shared with the workers once they have
        nothing else to draw.

        Here, because matplotlib is then imported once, by this process, while the workers
        draw; the workers import it only when there are curves left for them.
        """
        left = list(curves)
        for job, name in left:
            self.curve_files[job[1]] = name
        while left and (self.pool is None or self._pieces_pending()):
            self._draw_curve_here(left.pop(0)[0], bar)
        if not left:
            return
        futures = []
        for job, _ in left:
            future = self.pool.submit(_draw_curve, job)
            self.pending[future] = ("curve", bar, 1)
            futures.append((future, job))
        for future, job in futures:  # the workers take them from the front, and so does this
            if future.cancel():
                del self.pending[future]
                self._draw_curve_here(job, bar)
            self._collect_done()

    def _draw_curve_here(self, job: tuple[str, int], bar: Any) -> None:
        self._keep("curve", _draw_curve(job))
        bar.update(1)
        self._collect_done()

    def _pieces_pending(self) -> bool:
        return any(kind == "piece" for kind, _, _ in self.pending.values())

    def _collect_done(self) -> None:
        for future in [f for f in self.pending if f.done()]:
            self._collect(future)

    def submit_stretches(self, stretches: Sequence[Stretch], bar: Any) -> None:
        """Draw the stretches' crops and strips, a piece of their frames at a time."""
        for piece in _pieces(stretches, self.workers if self.pool is not None else 1):
            steps = sum(len(part.tiles) + len(part.crops) for part in piece.parts)
            self._submit("piece", piece, bar, steps)

    def __enter__(self) -> _Painter:
        return self

    def __exit__(self, *exc_info: Any) -> None:
        if self.pool is None:
            return
        try:
            if exc_info[0] is None:
                for future in concurrent.futures.as_completed(list(self.pending)):
                    self._collect(future)
        finally:
            self.pool.shutdown(wait=True, cancel_futures=True)


def _save_png(path: Path, picture: np.ndarray) -> str:
    """Write the picture as a PNG; returns the PNG in base64 (the page's copy, not read back)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(picture).save(buffer, format="PNG", compress_level=1)
    return _write_picture(path, buffer.getvalue())


def _write_picture(path: Path, data: bytes) -> str:
    """Write an encoded picture (not durably: a lost one is drawn again) and return it in
    base64, the page's copy, so that the page never reads the file back."""
    write_bytes_atomically(path, data, durable=False)
    return base64.b64encode(data).decode("ascii")
