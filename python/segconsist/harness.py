"""The comparison job: two segmentations of the same frames in, the consistency test out.

:func:`compare` reads two sequences of label frames (anything :func:`segconsist.io.open_frames`
reads: folders of PNG/TIFF, multi-page TIFF, .npy/.npz stacks, zarr arrays, arrays in memory,
or tracker output as MOT boxes or polygons), pairs them by frame number, counts the contingency
table of every pair, and runs the consistency analysis of the whole sequence (see
``docs/method.md``). With ``out`` it also writes the tables, figures and the report, and keeps a
journal of finished chunks of frames so that an interrupted run resumes where it stopped
(:mod:`segconsist._job.journal`); everything that spans frames is computed from all the chunks at
the end, so a resumed run writes exactly what an uninterrupted one would. The ``segconsist
compare`` command is this function behind argparse.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import report
from ._core import __version__
from ._job.calibrating import calibration_of, write_calibration
from ._job.inputs import Inputs, final_key, open_inputs, table_key
from ._job.journal import (
    OutputFolder,
    StoredTables,
    chunk_identities,
    chunks_of,
    now,
)
from ._job.parameters import objects_of_a
from ._job.scoring import score_chunks, workers
from ._job.settings import CHUNK_FRAMES, Settings, check, is_path, python_call, replaced, shown
from ._report.page import plural
from ._shared.arrays import held_labels, is_any
from ._shared.errors import ComparisonError, FrameReadError
from .analysis import MIN_FRAMES, THRESHOLD, consistency_from_overlaps
from .io import read_frames, read_pairs
from .objects import LINK_MIN_IOU

__all__ = ["Comparison", "ComparisonError", "Interrupted", "compare"]


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM in the command) during :func:`compare`: the finished chunks are kept.

    A ``KeyboardInterrupt``, so that it stops a caller as Ctrl-C does; its message says how
    many frames the output folder keeps and that calling again resumes.
    """


# ----------------------------------------------------------------------------------------------
# Messages and progress


def say(message: str, *, quiet: bool = False) -> None:
    """A progress message on standard error, as the command prints it."""
    if not quiet:
        print(f"segconsist: {message}", file=sys.stderr, flush=True)


def _bar_width() -> dict[str, Any]:
    """tqdm's width options: follow the terminal, or 100 columns where it reports none."""
    try:
        columns = os.get_terminal_size(sys.stderr.fileno()).columns
    except (OSError, ValueError, AttributeError):
        columns = 0
    return {"dynamic_ncols": True} if columns > 0 else {"ncols": 100, "nrows": 24}


def _in_notebook() -> bool:
    shell = sys.modules.get("IPython")
    ipython = getattr(shell, "get_ipython", lambda: None)() if shell else None
    return ipython is not None and "IPKernelApp" in getattr(ipython, "config", {})


class _CallbackBar:
    """The bar's interface over a ``progress(done, total)`` callable."""

    def __init__(self, callback: Callable[[int, int], Any], total: int, initial: int):
        self.callback, self.total, self.done = callback, total, initial
        callback(initial, total)

    def update(self, count: int) -> None:
        self.done += count
        self.callback(self.done, self.total)

    def close(self) -> None:
        pass


def _progress(total: int, initial: int, progress: Any, *, unit="frame", desc="comparing"):
    if callable(progress) and not isinstance(progress, bool):
        return _CallbackBar(progress, total, initial)
    options: dict[str, Any] = dict(total=total, initial=initial, unit=unit, desc=desc)
    if progress is None and _in_notebook():
        try:
            from tqdm.notebook import tqdm as notebook_bar

            return notebook_bar(**options)
        except ImportError:  # no ipywidgets: the text bar
            progress = True
    try:
        from tqdm import tqdm
    except ImportError:  # no bar without tqdm (segconsist[cli]), unless one was asked for
        if progress:
            raise
        return _CallbackBar(lambda done, total: None, total, initial)
    # disable=None: tqdm shows the bar only on a terminal
    disable = {None: None, True: False, False: True}[progress]
    return tqdm(disable=disable, file=sys.stderr, smoothing=0.1, **options, **_bar_width())


# ----------------------------------------------------------------------------------------------
# Computing the per-frame tables: segconsist._job.scoring


# ----------------------------------------------------------------------------------------------
# The analysis of the whole sequence


@dataclass
class Analysis:
    consistency: Any
    table: Any  # the per-(frame, object) table with categories
    summary: Any
    review: Any
    calibration: Any = None  # against ground truth, with truth=
    patterns: Any = None  # Consistency.patterns: stretches outside the critical ones


def _analyse(settings: Settings, inputs: Inputs, tables: StoredTables) -> Analysis:

    result = consistency_from_overlaps(
        tables.frame_overlaps,
        background_a=objects_of_a(settings).background_label,
        background_b=settings.background_b,
        frame_numbers=tables.numbers,
        frame_shape=inputs.shape,
        border_touch=tables.touching,
    )
    options = dict(threshold=settings.threshold, min_frames=settings.min_frames)
    try:
        classes = result.classify(inputs.speeds, **options)
    except (ValueError, TypeError) as error:
        if inputs.speeds is None:
            raise
        where = f"--speeds {settings.speeds}" if is_path(settings.speeds) else "speeds"
        raise ComparisonError(f"{where}: {error}") from None
    table = result.table.copy()
    table["category"] = classes["category"].to_numpy()
    if inputs.speeds is not None:
        table["speed"] = classes["speed"].to_numpy()
    table["area_dropped"] = classes["area_dropped"].to_numpy()
    summary = result.summary(inputs.speeds, **options)
    review = result.review_list(**options)
    patterns = result.patterns(**options)
    calibration = calibration_of(settings, inputs, tables, result)
    return Analysis(result, table, summary, review, calibration, patterns)


class FrameReader:
    """Reads frames again (for the crops): A's objects as compared, and B."""

    def __init__(self, settings: Settings, inputs: Inputs, tables: StoredTables):
        self.inputs = inputs
        self.threads = settings.threads
        self.objects = objects_of_a(settings)
        self.tables = tables
        self.position = {int(n): k for k, n in enumerate(tables.numbers)}
        self.ignore_b = np.array(settings.ignore_b, dtype=np.int64)
        self.background_b = settings.background_b
        self.outside = None if inputs.mask is None else ~np.asarray(inputs.mask, dtype=bool)

    #: Frames decoded by one call: a folder of PNG or TIFF frames is decoded as one stack (in
    #: Rust, on ``threads``), at about half the CPU of decoding the same files one by one.
    READ_CHUNK = 32

    def __call__(self, numbers: Sequence[int]):
        """Yield (number, A's objects, B) as the table saw them: uncounted pixels blanked."""

        numbers = sorted({int(number) for number in numbers})  # ascending, as promised
        source_a, source_b = self.inputs.source_a, self.inputs.source_b
        if any(source.decode_items(numbers[:1]) is None for source in (source_a, source_b)):
            # not files the Rust decoder reads as a stack (tracker output, arrays, Pillow)
            pairs = read_pairs(source_a, source_b, numbers, threads=self.threads)
            with contextlib.closing(pairs):
                for number, raw_a, frame_b in pairs:
                    yield (number,) + self._as_compared(number, raw_a, frame_b)
            return
        for start in range(0, len(numbers), self.READ_CHUNK):
            part = numbers[start : start + self.READ_CHUNK]
            stack_a = read_frames(source_a, frames=part, threads=self.threads)
            stack_b = read_frames(source_b, frames=part, threads=self.threads)
            for k, number in enumerate(part):  # read_frames keeps the number order
                yield (number,) + self._as_compared(number, stack_a[k], stack_b[k])

    def _as_compared(self, number: int, raw_a: np.ndarray, frame_b: np.ndarray):
        keys, ids = self.tables.mapping(self.position[number])
        objects = self.objects.replay(raw_a, keys, ids)
        uncounted = self._uncounted(objects, frame_b)
        if uncounted is None:  # most comparisons: nothing to blank, and no copy of either
            return objects, frame_b
        # Blank what the table did not count, so that the crop's |B_j| is the table's: in place
        # in A's objects when replaying made them (the components and link modes), never in
        # the frames as read (a source may hand out arrays it keeps).
        if np.may_share_memory(objects, raw_a):
            objects = np.where(uncounted, self.objects.background_label, objects)
        else:
            objects[uncounted] = self.objects.background_label
        frame_b = np.where(uncounted, self.background_b, frame_b)
        return objects, frame_b

    def _uncounted(self, objects: np.ndarray, frame_b: np.ndarray) -> np.ndarray | None:
        """Where the table counted nothing (outside the mask, ignored in A or B), or None
        when it counted every pixel."""
        uncounted = None if self.outside is None else self.outside.copy()
        for values, labels in ((objects, self.objects.ignore_labels), (frame_b, self.ignore_b)):
            held = held_labels(values, labels)
            if held:
                ignored = is_any(values, held)
                uncounted = ignored if uncounted is None else uncounted | ignored
        if uncounted is None or not uncounted.any():
            return None
        return uncounted


def _run_info(settings: Settings, inputs: Inputs, created: str | None) -> dict[str, Any]:

    numbers = inputs.numbers
    shown_a, shown_b = (shown(settings.a), shown(settings.b))
    info = {
        "title": settings.title or f"segconsist: {shown_a} against {shown_b}",
        "a": shown_a,
        "b": shown_b,
        "command": settings.command,
        "version": __version__,
        "n_frames": int(len(numbers)),
        "first_frame": int(numbers[0]),
        "last_frame": int(numbers[-1]),
        "frame_shape": tuple(inputs.shape),
        "only_a": [int(n) for n in inputs.only_a],
        "only_b": [int(n) for n in inputs.only_b],
        "threshold": settings.threshold,
        "min_frames": settings.min_frames,
        "speeds": None if settings.speeds is None else shown(settings.speeds),
        "notes": list(settings.notes),
        "created": created,
        "finished": now(),
        "options": {
            "objects of A": settings.mode,
            "ignore A": list(settings.ignore_a),
            "ignore B": list(settings.ignore_b),
            "background A": settings.background_a,
            "background B": settings.background_b,
            "foreground A": list(settings.foreground_a),
            "min size": settings.min_size,
            "mask": None if settings.mask is None else shown(settings.mask),
            "video": None if settings.video is None else shown(settings.video),
        },
    }
    if settings.truth is not None:
        info["options"].update(truth=shown(settings.truth), failure_below=settings.failure_below)
    return info


def _write_report(
    settings: Settings,
    inputs: Inputs,
    tables: StoredTables,
    analysis: Analysis,
    path: Path,
    created: str | None,
) -> list[str]:

    say("writing tables, figures and the report", quiet=settings.quiet)
    path.mkdir(parents=True, exist_ok=True)
    figures = settings.figures
    calibration, sections = [], []
    if analysis.calibration is not None:
        calibration, section = write_calibration(analysis.calibration, path)
        sections.append(section)
    return calibration + report.write_outputs(
        path,
        analysis=analysis,
        read_frames=FrameReader(settings, inputs, tables),
        threshold=settings.threshold,
        min_frames=settings.min_frames,
        review_crops=settings.review_crops if figures else 0,
        crops_per_stretch=settings.crops_per_stretch,
        strip_frames=settings.strip_frames,
        object_figures=settings.object_figures if figures else 0,
        background_b=settings.background_b,
        video=inputs.video,
        info=_run_info(settings, inputs, created),
        workers=workers(settings.threads),
        quiet=settings.quiet,
        sections=sections,
        progress=lambda total: _progress(total, 0, settings.progress, unit="item", desc="writing"),
    )


def report_options(settings: Settings) -> dict[str, Any]:
    """What the report draws besides the tables: stored in the manifest, to compare a rerun's."""
    figures = bool(settings.figures)
    return {
        "video": None if settings.video is None else str(Path(settings.video).resolve()),
        "figures": figures,
        "review_crops": int(settings.review_crops) if figures else 0,
        "crops_per_stretch": int(settings.crops_per_stretch) if figures else 0,
        "strip_frames": int(settings.strip_frames) if figures else 0,
        "object_figures": int(settings.object_figures) if figures else 0,
        "truth": None if settings.truth is None else shown(settings.truth),
        "title": settings.title,
        "notes": list(settings.notes),
    }


def _lost(before: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """What a report drawn with ``now`` would lack that the one drawn with ``before`` has."""
    lost = []
    if before.get("video") and now["video"] != before["video"]:
        lost.append(f"the video frames under the crops ({before['video']})")
    if before.get("truth") and not now["truth"]:
        lost.append("the calibration section")
    for name in ("review_crops", "crops_per_stretch", "strip_frames", "object_figures"):
        if int(before.get(name, 0)) > now[name]:
            lost.append(f"{name.replace('_', ' ')} {before[name]} (now {now[name]})")
    return lost


def check_report_options(folder: OutputFolder, settings: Settings) -> None:
    """Say how a rerun's report differs from the one in the folder; refuse a poorer one.

    A report drawn with more (the video, crops, curves, a calibration) is never silently
    replaced by one drawn with less: that needs ``force``. Other changes (title, notes, more
    pictures) are said, and the report is rewritten.
    """
    before = folder.manifest.get("report_options")
    if not settings.report or before is None:  # nothing to rewrite, or an older manifest
        return
    now = report_options(settings)
    changed = sorted(name for name in now if before.get(name) != now[name])
    if not changed:
        return
    lost = _lost(before, now)
    if lost and not settings.force:
        raise ComparisonError(
            f"--out {settings.out}: holds this comparison with a report drawn with more than "
            f"this call would draw: it would lose {'; '.join(lost)}. Give the same options, "
            "pass --force (force=True) to replace it, or choose another folder"
        )
    say(
        f"{settings.out} holds this comparison, its report drawn with other options "
        f"({', '.join(changed)}): writing the report again",
        quiet=settings.quiet,
    )


def _finish(settings, inputs, folder: OutputFolder, tables, analysis, final: str) -> list[str]:
    """Write the outputs into the journal's folder and record them in the manifest."""
    manifest = folder.manifest
    manifest["complete"] = False
    manifest["final_key"] = None
    folder.save()
    previous_outputs = set(manifest.get("outputs", []))
    created = manifest.get("created")
    written = _write_report(settings, inputs, tables, analysis, folder.path, created)
    for name in sorted(previous_outputs - set(written)):
        with contextlib.suppress(OSError):
            (folder.path / name).unlink()
    manifest["outputs"] = sorted(written)
    manifest["report_options"] = report_options(settings)
    manifest["complete"] = True
    manifest["final_key"] = final
    manifest["finished"] = now()
    folder.save()
    return written


# ----------------------------------------------------------------------------------------------
# The result


@dataclass
class Comparison:
    """What :func:`compare` found, and what it wrote.

    Attributes
    ----------
    consistency : Consistency
        The per-(frame, object) analysis; its methods give stretches, Table 1 and curves.
    table : pandas.DataFrame
        ``consistency.table`` with each row's category (and speed, when speeds were given).
    summary : pandas.DataFrame
        Table 1: per object and in total (as ``summary.csv``).
    review : pandas.DataFrame
        The critical stretches, longest first (the rows of ``review.csv`` of kind
        ``critical``).
    frames : ndarray of int64
        The frame numbers compared (in both A and B); ``only_a``/``only_b`` those skipped.
    only_a, only_b : ndarray of int64
        Frame numbers found on one side only.
    frame_shape : (int, int)
        The frames' (height, width).
    settings : Settings
        Every option the comparison ran with.
    out : Path or None
        The output folder, None for a comparison in memory.
    paths : list of Path
        The files the comparison (or the last :meth:`report`) wrote, tables and report
        included; empty in memory.
    calibration : Calibration or None
        With ``truth``: the flag scored against the ground truth (:func:`segconsist.calibrate`).
    patterns : pandas.DataFrame or None
        The over-segmented and spill-over stretches outside the critical ones
        (:meth:`Consistency.patterns`; the other rows of ``review.csv``).
    """

    consistency: Any
    table: Any
    summary: Any
    review: Any
    frames: np.ndarray
    only_a: np.ndarray
    only_b: np.ndarray
    frame_shape: tuple[int, int]
    settings: Settings
    out: Path | None
    paths: list[Path]
    _inputs: Inputs = field(repr=False)
    _tables: StoredTables = field(repr=False)
    calibration: Any = None
    patterns: Any = None

    def __repr__(self) -> str:
        where = "in memory" if self.out is None else f"in {self.out}"
        return (
            f"Comparison({len(self.frames)} frames, {self.consistency.objects.size} objects, "
            f"{plural(len(self.review), 'critical stretch', 'critical stretches')}, {where})"
        )

    def report(self, out: str | os.PathLike | None = None, *, figures: bool | None = None):
        """Write (again) the tables, figures, crops and ``report.html``.

        Parameters
        ----------
        out : str or Path, optional
            Where to write; default the comparison's own folder (whose manifest then lists
            the new files). A comparison made in memory needs one.
        figures : bool, optional
            Draw the per-object figures and crops (default: as the comparison did).

        Returns
        -------
        list of Path
            The files written.
        """
        settings = self.settings
        if figures is not None:
            settings = replaced(settings, figures=bool(figures))
        target = Path(out) if out is not None else self.out
        if target is None:
            raise ComparisonError("this comparison was made in memory: pass report(out=DIR)")
        analysis = Analysis(
            self.consistency,
            self.table,
            self.summary,
            self.review,
            self.calibration,
            self.patterns,
        )
        if self.out is not None and target.resolve() == Path(self.out).resolve():
            folder = OutputFolder(target)
            folder.check(table_key(settings, self._inputs)[0], restart=False, force=False)
            folder.lock()
            try:
                folder.refuse_writing("write the report")
                key = final_key(settings, self._inputs)
                written = _finish(settings, self._inputs, folder, self._tables, analysis, key)
            finally:
                folder.unlock()
        else:
            written = _write_report(settings, self._inputs, self._tables, analysis, target, None)
        self.paths = [target / name for name in written]
        return list(self.paths)


# ----------------------------------------------------------------------------------------------
# The job


def _announce(settings: Settings, inputs: Inputs) -> None:
    numbers = inputs.numbers
    say(
        f"{len(numbers)} frames to compare ({numbers[0]}–{numbers[-1]}), "
        f"{inputs.shape[1]}x{inputs.shape[0]} pixels",
        quiet=settings.quiet,
    )
    for side, skipped in (("A", inputs.only_a), ("B", inputs.only_b)):
        if len(skipped):
            shown = ", ".join(str(int(n)) for n in skipped[:10])
            more = f", ... ({len(skipped)} in all)" if len(skipped) > 10 else ""
            print(
                f"segconsist: warning: {len(skipped)} frames are only in {side} and are "
                f"skipped: {shown}{more}",
                file=sys.stderr,
            )


def _in_memory(settings: Settings, inputs: Inputs) -> StoredTables:
    chunks = chunks_of(inputs.numbers, settings.chunk_frames)
    scored: list[dict[str, np.ndarray]] = []
    bar = _progress(len(inputs.numbers), 0, settings.progress)
    try:
        score_chunks(
            settings,
            inputs,
            chunks,
            range(len(chunks)),
            bar,
            lambda index, arrays: scored.append(arrays),
        )
    except FrameReadError as error:
        raise ComparisonError(str(error)) from None
    finally:
        bar.close()
    return StoredTables.from_chunks(scored)


def _in_folder(settings: Settings, inputs: Inputs) -> tuple[StoredTables, Analysis, list[str]]:
    """The journaled run: returns the tables, the analysis and the files it wrote."""
    key, described = table_key(settings, inputs)
    final = final_key(settings, inputs)
    folder = OutputFolder(settings.out)
    action = folder.check(key, restart=settings.restart, force=settings.force)
    if action == "resume":
        check_report_options(folder, settings)
    _announce(settings, inputs)
    folder.lock()
    try:
        return _journaled(settings, inputs, folder, action, key, described, final)
    except OSError as error:
        if error.errno not in _WRITE_ERRNOS:
            raise
        raise ComparisonError(
            f"{error.filename or settings.out}: cannot write ({error.strerror}); the finished "
            "chunks are kept: make room (or make the folder writable) and run the same "
            "command again to resume"
        ) from None
    finally:
        folder.unlock()


#: A write that failed for want of room or permission: the user can act on these.
_WRITE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)


def _journaled(settings, inputs, folder: OutputFolder, action: str, key, described, final):
    """The body of :func:`_in_folder`, with the folder locked (if it can be written)."""
    if action != "resume":
        folder.refuse_writing("start a comparison" if action == "new" else "restart")
    if folder.read_only is None:
        if action == "restart":
            folder.clear()
        folder.remove_stale_temporaries()
    chunks = chunks_of(inputs.numbers, settings.chunk_frames)
    identities = chunk_identities(inputs.source_a, inputs.source_b, chunks)
    manifest = folder.manifest
    done = folder.done_chunks(identities, prefix=settings.link)
    if (
        action == "resume"
        and len(done) == len(chunks)
        and manifest.get("complete")
        and manifest.get("final_key") == final
        and all((folder.path / name).exists() for name in manifest.get("outputs", []))
    ):
        say(
            f"{settings.out} already holds this comparison (pass --restart to compute it again)",
            quiet=settings.quiet,
        )
        tables = folder.load(len(chunks))
        return tables, _analyse(settings, inputs, tables), list(manifest["outputs"])
    folder.refuse_writing(f"finish this comparison ({len(done)} of {len(chunks)} chunks are done)")
    attempt = folder.start(
        key,
        described,
        command=settings.command,
        numbers=inputs.numbers,
        shape=inputs.shape,
        only_a=inputs.only_a,
        only_b=inputs.only_b,
        n_chunks=len(chunks),
    )
    _compute_missing(settings, inputs, folder, attempt, chunks, identities)
    try:
        tables = folder.load(len(chunks))
        analysis = _analyse(settings, inputs, tables)
        if not settings.report:
            return tables, analysis, []
        written = _finish(settings, inputs, folder, tables, analysis, final)
    except KeyboardInterrupt:
        raise Interrupted(
            f"interrupted while writing the report; every frame is computed and kept in "
            f"{settings.out}: run the same command again to write it"
        ) from None
    return tables, analysis, written


def _compute_missing(settings, inputs, folder: OutputFolder, attempt, chunks, identities) -> None:
    """Score the chunks the journal does not hold, writing each as it ends."""
    done = folder.done_chunks(identities, prefix=settings.link)
    todo = [index for index in range(len(chunks)) if index not in done]

    def kept() -> int:
        entries = folder.done_chunks(identities, prefix=settings.link).values()
        return sum(entry["frames"] for entry in entries)

    if not todo:
        return
    frames_done = sum(len(chunks[index]) for index in done)
    if done:
        say(
            f"resuming: {len(done)} of {len(chunks)} chunks ({frames_done} frames) are done",
            quiet=settings.quiet,
        )
    bar = _progress(len(inputs.numbers), frames_done, settings.progress)
    try:
        score_chunks(
            settings,
            inputs,
            chunks,
            todo,
            bar,
            lambda index, arrays: folder.write_chunk(index, arrays, attempt, identities[index]),
            restore=folder.read_chunk,
        )
    except KeyboardInterrupt:
        raise Interrupted(
            f"interrupted: {kept()} of {len(inputs.numbers)} frames are kept in "
            f"{settings.out}; run the same command again to resume"
        ) from None
    except FrameReadError as error:
        frames = kept()
        note = ""
        if frames:
            note = (
                f" ({frames} frames computed so far are kept in {settings.out}; fix "
                "the input and run the same command again to resume)"
            )
        raise ComparisonError(f"{error}{note}") from None
    finally:
        bar.close()


def run(settings: Settings) -> Comparison:
    """The job for checked settings (what :func:`compare` runs)."""
    check(settings)
    if settings.out is not None:
        settings.out = Path(settings.out)
    if settings.command is None:
        settings.command = python_call(settings)
    inputs = open_inputs(settings)
    if settings.out is None:
        _announce(settings, inputs)
        tables = _in_memory(settings, inputs)
        analysis = _analyse(settings, inputs, tables)
        written: list[str] = []
    else:
        tables, analysis, written = _in_folder(settings, inputs)
    return Comparison(
        consistency=analysis.consistency,
        table=analysis.table,
        summary=analysis.summary,
        review=analysis.review,
        frames=inputs.numbers,
        only_a=inputs.only_a,
        only_b=inputs.only_b,
        frame_shape=inputs.shape,
        settings=settings,
        out=settings.out,
        paths=[settings.out / name for name in written] if settings.out is not None else [],
        _inputs=inputs,
        _tables=tables,
        calibration=analysis.calibration,
        patterns=analysis.patterns,
    )


def compare(
    a: Any,
    b: Any,
    out: str | os.PathLike | None = None,
    *,
    components: bool = False,
    link: bool = False,
    ignore_a: Sequence[int] = (),
    ignore_b: Sequence[int] = (),
    background_a: int = 0,
    background_b: int = 0,
    foreground_a: Sequence[int] = (),
    min_size: int = 0,
    connectivity: int = 2,
    link_min_iou: float = LINK_MIN_IOU,
    link_min_overlap: float = 0.0,
    mask: Any = None,
    frames: slice | tuple[int | None, ...] | None = None,
    strict: bool = False,
    format_a: str | None = None,
    format_b: str | None = None,
    pattern_a: str | None = None,
    pattern_b: str | None = None,
    offset_a: int = 0,
    offset_b: int = 0,
    mot_origin: int = 0,
    mot_min_conf: float | None = None,
    draw_order: str = "file",
    threshold: float = THRESHOLD,
    min_frames: int = MIN_FRAMES,
    speeds: Any = None,
    review_crops: int = 40,
    crops_per_stretch: int = 2,
    strip_frames: int = 1000,
    object_figures: int = 200,
    truth: Any = None,
    truth_b: Any = None,
    truth_foreground: Sequence[int] = (),
    ignore_truth: Sequence[int] = (),
    failure_below: float = 0.5,
    video: str | os.PathLike | None = None,
    report: bool = True,
    figures: bool = True,
    threads: int | None = None,
    scheduler: str | None = None,
    dask: bool = False,
    restart: bool = False,
    force: bool = False,
    progress: bool | Callable[[int, int], Any] | None = None,
    title: str | None = None,
    notes: Sequence[str] = (),
    command: str | None = None,
    chunk_frames: int = CHUNK_FRAMES,
    decoder: str = "auto",
    max_pixels: int | None = None,
) -> Comparison:
    """Compare segmentation A (objects) with segmentation B (segments), frame by frame.

    For every frame and every object of A: its consistency with the best-matching segment of B
    and the weak test over unions of segments; then the good and critical stretches and
    Table 1 (see ``docs/method.md``). The ``segconsist compare`` command is this function; its
    flags are these keywords (``--ignore-a`` is ``ignore_a``).

    Parameters
    ----------
    a, b : str, Path, ndarray, array-like, FrameSource or iterable of frames
        The two segmentations, as :func:`segconsist.io.open_frames` reads them: a folder of
        label images, a multi-page TIFF, a .npy/.npz stack, a zarr array, an array (T, H, W),
        or (for A) tracker output: MOT boxes (.txt/.csv) or polygons (.json), drawn into
        frames of B's size. Frames are paired by number. A list of frames is used as it is;
        any other iterable (a generator yielding a model's masks) is read once into a
        temporary file, so memory does not grow with the number of frames, which need not
        be known in advance; frames of an iterable are numbered 0, 1, ... (plus the offset).
        With ``out``, a run over a generator resumes when it yields the same frames again
        (their digest is in the run's key): it is read whole, the chunks done are kept.
    out : str or Path, optional
        The output folder: tables, figures, crops, ``report.html``, and the journal that lets
        an interrupted call resume (call again with the same arguments). Without it the
        comparison runs in memory and writes nothing.
    components : bool, default False
        A is a foreground mask: its connected components are the objects.
    link : bool, default False
        Give A's objects (its components, or its per-frame labels) persistent ids by best
        overlap with the previous frame.
    ignore_a, ignore_b : sequence of int
        Values whose pixels take part in no count.
    background_a, background_b : int, default 0
        The value that is no object (A) or no segment (B; such pixels still count in an
        object's area but match no segment).
    foreground_a : sequence of int
        With ``components``: the values of A that are foreground (default: every value but the
        background and the ignored ones).
    min_size : int, default 0
        With ``components``/``link``: drop components smaller than this.
    connectivity : {1, 2}, default 2
        Components: 1 for 4-neighbours, 2 for 8-neighbours.
    link_min_iou, link_min_overlap : float, defaults 0.1 and 0
        Linking: the least IoU of a component with the previous object, and the least share
        of the smaller of the two that overlaps.
    mask : str, Path or array, optional
        Region of interest of the frames' shape, non-zero inside (an image or .npy file, or an
        array); pixels outside count nowhere, and its edge is the border of the view.
    frames : slice or (start, stop[, step]), optional
        Only frame numbers ``start <= n < stop`` (either may be None).
    strict : bool, default False
        Fail when a frame is in A or B only, instead of skipping it.
    format_a, format_b : str, optional
        ``"folder"``, ``"tiff"``, ``"npy"``, ``"npz"``, ``"zarr"``, ``"mot"`` or ``"polygons"``
        (default: told from the path).
    pattern_a, pattern_b : str, optional
        Folders: a glob choosing which files are frames.
    offset_a, offset_b : int, default 0
        Added to every frame number of that side.
    mot_origin : {0, 1}, default 0
        MOT boxes: the pixel coordinate of the first row and column.
    mot_min_conf : float, optional
        MOT boxes: skip rows whose confidence is below this.
    draw_order : {"file", "smaller", "bottom"}, default "file"
        MOT boxes and polygons: which object is drawn on top where they overlap.
    threshold : float, default 0.33
        The consistency a frame must exceed to be good.
    min_frames : int, default 5
        The shortest run of good frames that counts as a good stretch.
    speeds : str, Path or pandas.DataFrame, optional
        Columns frame, object, speed (pixels per frame), for the standing and
        stopping/starting categories of Table 1.
    review_crops, crops_per_stretch : int, defaults 40 and 2
        Overlay crops for the ``review_crops`` longest critical stretches,
        ``crops_per_stretch`` worst frames each.
    strip_frames : int, default 1000
        The most frames the report's frame-by-frame review holds in all: in the page's order
        (critical stretches by rank, then the over-segmented and spill-over ones), a stretch
        shown in full is stepped through when its frames fit in what is left; the others show
        their curve and worst frames, and the page says which.
    object_figures : int, default 200
        Draw the curves of at most this many objects, those present in most frames first.
    truth, truth_b : str, Path, array or FrameSource, optional
        Ground truth of A's objects (and of B's segments; usually the same), holding every
        frame compared: score the flag against it (:func:`segconsist.calibrate`) as
        ``Comparison.calibration``, ``calibration_*.csv`` and a report section.
    truth_foreground, ignore_truth : sequence of int
        Truth values cut into connected components, one object each (default: the truth's
        labels are the objects); truth values whose pixels take part in no count.
    failure_below : float, default 0.5
        A step fails when its truth IoU (A's, or B's with ``truth_b``) is below this.
    video : str or Path, optional
        A folder of the original video frames (JPEG, PNG or WebP, paired by the number in the
        file name like label frames): the report's crops are drawn over them. A frame without
        a video frame is drawn on grey, and the report lists such frames.
    report : bool, default True
        With ``out``: write the tables, figures and ``report.html`` (False: only the journal
        and the stored tables; :meth:`Comparison.report` writes the rest later).
    figures : bool, default True
        Draw the per-object figures and the crops (False: tables and report only).
    threads : int, optional
        Threads for decoding frames (default: every usable core).
    scheduler : str, optional
        Count the frames as tasks on the dask.distributed scheduler at this address (needs
        ``segconsist[dask]``; not with ``link``; A and B must be paths the workers can read).
    dask : bool, default False
        Count the frames on a local dask.distributed cluster of ``threads`` processes.
    restart : bool, default False
        Start over instead of resuming, replacing what segconsist wrote in ``out`` before.
    force : bool, default False
        Write into ``out`` even if it holds files segconsist did not write.
    progress : bool or callable, optional
        None: a progress bar on a terminal or in a notebook, and progress messages on standard
        error. False: neither. True: the bar even when standard error is not a terminal. A
        callable is called as ``progress(done, total)`` instead: over the frames, then over
        the figures, crops and files of the report (a new ``total``).
    title : str, optional
        The report's title.
    notes : sequence of str
        Paragraphs the report shows under its title.
    command : str, optional
        The command recorded in the manifest and the report (default: this call).
    chunk_frames : int, default 100
        Frames per stored chunk of the journal.
    decoder : {"auto", "rust", "pillow"}, default "auto"
        Who decodes A's and B's PNG and TIFF files: segconsist's Rust decoder, with Pillow and
        tifffile for what it does not read (``"auto"``), only it (``"rust"``), or Pillow and
        tifffile (``"pillow"``); the results are the same. With the Rust decoder, plain
        labels in files are decoded and counted a chunk at a time without a Python object
        per frame (see :func:`segconsist.io.open_frames`).
    max_pixels : int, optional
        The most pixels a frame file may have, checked on its header before it is decoded
        (default 178,956,970, Pillow's decompression-bomb threshold; see
        :func:`segconsist.io.open_frames`). It changes no result, so a run may resume with
        another value.

    Returns
    -------
    Comparison
        The consistency analysis, the summary and review tables, the files written and the
        settings.

    Raises
    ------
    ComparisonError
        Bad input (a file, a frame, an option that does not apply) or a refused output folder;
        the message is the one the command prints. Unreadable frames are reported through it.
    TypeError
        An option of the wrong type.
    Interrupted
        Ctrl-C while writing into ``out``; the finished chunks are kept.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.zeros((6, 8, 8), np.uint8); a[:, 2:5, 2:5] = 1
    >>> b = a.copy(); b[3] = 0
    >>> c = compare(a, b, progress=False, min_frames=2)
    >>> c.table["max_consistency"].round(2).tolist()
    [1.0, 1.0, 1.0, 0.0, 1.0, 1.0]
    """
    if isinstance(frames, slice):
        frames = (frames.start, frames.stop, frames.step)
    elif frames is not None:
        frames = tuple(frames) + (None,) * (3 - len(tuple(frames)))
    settings = Settings(
        a=a,
        b=b,
        out=None if out is None else Path(out),
        format_a=format_a,
        format_b=format_b,
        pattern_a=pattern_a,
        pattern_b=pattern_b,
        offset_a=offset_a,
        offset_b=offset_b,
        mot_origin=mot_origin,
        mot_min_conf=mot_min_conf,
        draw_order=draw_order,
        ignore_a=tuple(ignore_a),
        ignore_b=tuple(ignore_b),
        background_a=background_a,
        background_b=background_b,
        foreground_a=tuple(foreground_a),
        components=components,
        link=link,
        min_size=min_size,
        connectivity=connectivity,
        link_min_iou=link_min_iou,
        link_min_overlap=link_min_overlap,
        mask=mask,
        frames=frames,
        strict=strict,
        chunk_frames=chunk_frames,
        threshold=threshold,
        min_frames=min_frames,
        speeds=speeds,
        review_crops=review_crops,
        crops_per_stretch=crops_per_stretch,
        strip_frames=strip_frames,
        object_figures=object_figures,
        truth=truth,
        truth_b=truth_b,
        truth_foreground=tuple(truth_foreground),
        ignore_truth=tuple(ignore_truth),
        failure_below=failure_below,
        video=video,
        threads=threads,
        scheduler=scheduler,
        dask=dask,
        restart=restart,
        force=force,
        report=report,
        figures=figures,
        progress=progress,
        command=command,
        title=title,
        notes=list(notes),
        decoder=decoder,
        max_pixels=max_pixels,
    )
    return run(settings)
