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

import concurrent.futures
import ctypes
import io
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._report.calibration_section import render_section
from ._report.crops import TILE, StripWriter, overlay_crop
from ._report.page import STATUS_SCRIPT, render_html, row_of  # noqa: F401  (see __all__)
from ._shared.files import atomic_path, write_bytes_atomically
from ._shared.threads import usable_cores
from .plot import CurveCanvas

# What a user calls; the page's parts (render_html, STATUS_SCRIPT) stay importable from here
# for the tests but belong to segconsist._report.
__all__ = ["write_outputs", "worst_frames", "overlay_crop", "render_section"]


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
        table with a ``category`` column), ``summary`` and ``review``.
    read_frames : callable
        ``read_frames(numbers)`` yields ``(number, a, b)`` for those frame numbers, ascending:
        the label frames of A (objects as compared) and B, with every pixel the table did not
        count set to background, for the crops.
    threshold, min_frames : float, int
        The good-stretch test the analysis used (drawn in the figures).
    review_crops, crops_per_stretch : int
        Crops are drawn for the ``review_crops`` longest critical stretches, ``crops_per_stretch``
        worst frames each, and every frame of each of them for the frame-by-frame review.
    object_figures : int
        At most this many per-object figures (the objects present in most frames first).
    background_b : int
        B's "no segment" label.
    info : dict
        About the run, for the report: title, a, b, command, version, frames, notes, ...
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
    """
    import pandas as pd

    folder = Path(folder)
    written: list[str] = []
    consistency = analysis.consistency
    table = analysis.table
    review = analysis.review

    # Which objects get a figure: all of them, or the longest-lived when there are very many.
    counts = table["object"].value_counts()
    by_presence = sorted(counts.index, key=lambda obj: (-int(counts[obj]), int(obj)))
    drawn_objects = sorted(int(obj) for obj in by_presence[: max(0, object_figures)])

    rows_by_object = {int(obj): rows for obj, rows in table.groupby("object", sort=False)}
    crops: dict[int, list[dict[str, Any]]] = {}
    by_frame: dict[int, list[tuple[int, bool, str, dict[str, Any]]]] = {}
    strips: dict[int, tuple[int, StripWriter, Any, dict[int, int | None]]] = {}
    strip_frames: dict[int, list[int]] = {}
    for k in range(min(review_crops, len(review))):
        stretch = row_of(review, k)
        obj = int(stretch["object"])
        rows = rows_by_object[obj]
        frames = rows["frame"]
        inside = rows[(frames >= stretch["first_frame"]) & (frames <= stretch["last_frame"])]
        numbers = inside["frame"].to_numpy()
        values = inside["max_consistency"].to_numpy()
        entries = crops.setdefault(k, [])
        for number in worst_frames(numbers, values, crops_per_stretch):
            for kind, all_segments in (("best", False), ("segments", True)):
                name = f"crops/{_object_name(obj)}_frame-{number:06d}_{kind}.png"
                entry = {"frame": number, "kind": kind, "file": name}
                entries.append(entry)
                by_frame.setdefault(number, []).append((obj, all_segments, name, entry))
        if numbers.size:
            best = {
                int(n): (None if pd.isna(s) else int(s))
                for n, s in zip(numbers.tolist(), inside["best_segment"].tolist())
            }
            writer = StripWriter(numbers.tolist(), background_b=background_b)
            strips[k] = (obj, writer, inside, best)
            for number in numbers.tolist():
                strip_frames.setdefault(int(number), []).append(k)

    curve_jobs = [(obj, f"figures/{_object_name(obj)}.png") for obj in drawn_objects]
    if curve_jobs:
        (folder / "figures").mkdir(exist_ok=True)
    if by_frame:
        (folder / "crops").mkdir(exist_ok=True)

    n_crops = sum(len(drawn) for drawn in by_frame.values())
    n_tiles = sum(len(ks) for ks in strip_frames.values())
    total = len(curve_jobs) + n_crops + n_tiles + 5  # 4 tables and the page
    if progress is not None:
        bar = progress(total)
    else:
        bar = _NoBar()

    def save_table(name: str, writer: Callable[[Path], None]) -> None:
        with atomic_path(folder / name) as tmp:
            writer(tmp)
        written.append(name)
        bar.update(1)

    encoded: dict[int, dict[str, Any]] = {}
    no_video: list[int] = []
    try:
        with _CurvePainter(
            consistency,
            threshold=threshold,
            min_frames=min_frames,
            workers=workers,
            jobs=len(curve_jobs),
        ) as painter:
            for obj, name in curve_jobs:
                painter.submit((str(folder / name), obj), bar)
            # While the workers draw: the tables, then the crops.
            save_table("table.parquet", lambda tmp: table.to_parquet(tmp, index=False))
            save_table("table.csv", lambda tmp: table.to_csv(tmp, index=False))
            save_table(
                "summary.csv", lambda tmp: analysis.summary.to_csv(tmp, index_label="object")
            )
            drawn: dict[str, dict[str, Any]] = {}
            remaining = {k: len(strip[1].frames) for k, strip in strips.items()}
            wanted = sorted(set(by_frame) | set(strip_frames))
            for number, a, b in read_frames(wanted):
                frame_video = None if video is None else video.read(number)
                if video is not None and frame_video is None:
                    no_video.append(int(number))
                for obj, all_segments, name, entry in by_frame.get(number, []):
                    if name not in drawn:
                        picture, about = overlay_crop(
                            a,
                            b,
                            obj,
                            background_b=background_b,
                            all_segments=all_segments,
                            video=frame_video,
                        )
                        about["no_video"] = video is not None and frame_video is None
                        _save_png(folder / name, picture)
                        drawn[name] = about
                    entry.update(drawn[name])
                    bar.update(1)
                for k in strip_frames.get(number, []):
                    obj, writer, _, best = strips[k]
                    writer.add(number, a, b, obj, frame_video, best[int(number)])
                    remaining[k] -= 1
                    if not remaining[k]:  # the stretch is complete: encode it, free the tiles
                        encoded[k] = _finish_strip(writer, strips[k][2], no_video)
                        writer.image = None
                    bar.update(1)
        extents = painter.extents
        written += [name for _, name in curve_jobs]
        written += list(drawn)
        figures = dict(curve_jobs)
        for k, strip in encoded.items():
            strip["extent"] = extents.get(strips[k][0])

        review_out = review.copy()
        review_out["crop_frames"] = [
            " ".join(str(frame) for frame in dict.fromkeys(e["frame"] for e in crops.get(k, [])))
            for k in range(len(review))
        ]
        save_table("review.csv", lambda tmp: review_out.to_csv(tmp, index_label="rank"))

        page = render_html(
            analysis=analysis,
            info=dict(info, no_video=sorted(set(no_video))),
            figures=figures,
            crops=crops,
            folder=folder,
            threshold=threshold,
            min_frames=min_frames,
            strips=encoded,
            sections=sections,
        )
        write_bytes_atomically(folder / "report.html", page.encode("utf-8"))
        written.append("report.html")
        bar.update(1)
    finally:
        bar.close()
    return written


def _finish_strip(writer: StripWriter, rows: Any, no_video: list[int]) -> dict[str, Any]:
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
    return {
        "frames": [int(n) for n in writer.frames],
        "captions": captions,
        "columns": writer.columns,
        "tile": list(TILE),
        "jpeg": writer.encode(),
        "start": int(np.argmin(values)) if values.size else 0,
    }


# ----------------------------------------------------------------------------------------------
# The consistency curves: one reused matplotlib canvas per process; several processes when
# there are enough curves for the pool to pay

_worker_canvas: Any = None
#: Fewer curves than this are drawn here: forking workers would cost more than it saves.
POOL_MIN_CURVES = 12


def _start_worker(
    consistency: Any,
    threshold: float,
    min_frames: int,
    in_process: bool = False,
    parent: int | None = None,
) -> None:
    global _worker_canvas

    _worker_canvas = CurveCanvas(consistency, threshold=threshold, min_frames=min_frames)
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


def _draw_curve(job: tuple[str, int]) -> tuple[int, dict[str, float]]:
    path, obj = job
    extent = _worker_canvas.draw(obj)
    with atomic_path(Path(path), durable=False) as tmp:
        _worker_canvas.save(tmp)
    return obj, extent


def _warm_up_matplotlib() -> None:
    """Import matplotlib and load its font here, once, rather than in every forked worker."""

    from matplotlib.figure import Figure

    figure = Figure(figsize=(1, 1), dpi=20)
    figure.add_subplot().set_title("warm")
    figure.savefig(io.BytesIO(), format="png")


class _CurvePainter:
    """Draws curves in a pool of forked processes (a few jobs in flight), or here.

    At most ``workers`` processes, never more than the usable cores or the ``jobs`` to draw,
    and a pool only for ``POOL_MIN_CURVES`` curves or more; else the curves are drawn in this
    process.
    """

    def __init__(
        self, consistency: Any, *, threshold: float, min_frames: int, workers: int, jobs: int
    ):

        self.pool = None
        self.pending: dict[Any, Any] = {}
        self.extents: dict[int, dict[str, float]] = {}
        self.setup = (consistency, threshold, min_frames)
        self.started = False
        workers = min(workers, usable_cores(), jobs)
        use_pool = workers > 1 and jobs >= POOL_MIN_CURVES
        if use_pool and "fork" in multiprocessing.get_all_start_methods():
            _warm_up_matplotlib()
            # fork: the workers start at once, with the modules already imported
            self.pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=workers,
                mp_context=multiprocessing.get_context("fork"),
                initializer=_start_worker,
                initargs=(*self.setup, False, os.getpid()),
            )

    def _collect(self, future: Any) -> None:
        obj, extent = future.result()
        self.extents[obj] = extent
        self.pending.pop(future).update(1)

    def submit(self, job: tuple[str, int], bar: Any) -> None:
        if self.pool is None:
            if not self.started:
                _start_worker(*self.setup, in_process=True)
                self.started = True
            obj, extent = _draw_curve(job)
            self.extents[obj] = extent
            bar.update(1)
            return
        self.pending[self.pool.submit(_draw_curve, job)] = bar
        # Keep submitting without waiting: the caller draws crops meanwhile. The futures are
        # collected as they finish.
        for future in [f for f in self.pending if f.done()]:
            self._collect(future)

    def __enter__(self) -> _CurvePainter:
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


def _save_png(path: Path, picture: np.ndarray) -> None:
    from PIL import Image

    with atomic_path(path, durable=False) as tmp:
        Image.fromarray(picture).save(tmp, format="PNG", compress_level=1)
