"""The output of a comparison: tables, figures, crops and one self-contained ``report.html``.

The report opens with the summary (the paper's Table 1 in total) and the review list: the
critical stretches, longest first, each with its object's consistency curve and overlay crops of
its worst frames, so that a person can skip the consistent majority of the sequence. Figures are
embedded as base64 PNG; the page loads nothing else and needs no JavaScript (one short inline
script only records, in an attribute of ``<body>``, whether every figure decoded, for automated
checks).

Every file is written under a temporary name and renamed into place (:func:`atomic_path`), so
an interruption never leaves a half-written file under its final name.
"""

from __future__ import annotations

import base64
import contextlib
import html
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .plot import GREEN, best_segment, blend

__all__ = [
    "atomic_path",
    "write_bytes_atomically",
    "write_outputs",
    "worst_frames",
    "overlay_crop",
    "render_html",
]


# ----------------------------------------------------------------------------------------------
# Writing files


@contextlib.contextmanager
def atomic_path(path: Path, *, durable: bool = True) -> Iterator[Path]:
    """Yield a temporary name next to ``path`` (``name.tmp-<pid>``); rename it on success.

    A crashed or interrupted process leaves ``path`` with either the old or the new content,
    never a part of it. With ``durable`` the data is also flushed to disk before the rename, so
    that this holds after a power cut too (for the journal and the tables; figures, which are
    cheap to draw again, skip it). On an exception (Ctrl-C included) the temporary file is
    removed.
    """
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        try:
            yield tmp
            if durable:
                with open(tmp, "rb+") as handle:
                    os.fsync(handle.fileno())
            os.replace(tmp, path)
        except OSError as error:
            if error.filename is not None or error.errno is None:
                raise
            # a failed write (disk full) names no file: name the one being written
            raise OSError(error.errno, error.strerror, str(path)) from error
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through :func:`atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


# ----------------------------------------------------------------------------------------------
# Choosing what to draw


def worst_frames(frames: np.ndarray, values: np.ndarray, count: int) -> list[int]:
    """The ``count`` frames of a stretch with the lowest consistency, spread over the stretch.

    Lowest value first; among equal values the frame nearest the middle of the stretch. Frames
    are taken at least ``len // (count + 1)`` apart while that is possible, so that a stretch
    of zeros gives frames from its whole length rather than a run of neighbours.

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


def _progress(total: int, what: str, quiet: bool):
    import sys

    from tqdm import tqdm

    width: dict[str, Any] = {"ncols": 100, "nrows": 24}  # where the terminal reports no size
    try:
        if os.get_terminal_size(sys.stderr.fileno()).columns:
            width = {"dynamic_ncols": True}
    except (OSError, ValueError, AttributeError):
        pass
    return tqdm(
        total=total,
        unit="figure",
        desc=what,
        disable=True if quiet else None,
        leave=False,
        file=sys.stderr,
        **width,
    )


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
        ``read_frames(numbers)`` yields ``(number, a, b)`` for those frame numbers: the label
        frames of A (objects as compared) and B, with every pixel the table did not count set
        to background, for the crops.
    threshold, min_frames : float, int
        The good-stretch test the analysis used (drawn in the figures).
    review_crops, crops_per_stretch : int
        Crops are drawn for the ``review_crops`` longest critical stretches, ``crops_per_stretch``
        worst frames each.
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
        No progress bar.

    Returns
    -------
    list of str
        The files written, relative to ``folder``.
    """
    folder = Path(folder)
    written: list[str] = []
    consistency = analysis.consistency

    def save_table(name: str, writer: Callable[[Path], None]) -> None:
        with atomic_path(folder / name) as tmp:
            writer(tmp)
        written.append(name)

    table = analysis.table

    # Which objects get a figure: all of them, or the longest-lived when there are very many.
    counts = table["object"].value_counts()
    by_presence = sorted(counts.index, key=lambda obj: (-int(counts[obj]), int(obj)))
    drawn_objects = sorted(int(obj) for obj in by_presence[: max(0, object_figures)])

    review = analysis.review
    crop_plan: list[tuple[int, list[int]]] = []
    rows_by_object = {int(obj): rows for obj, rows in table.groupby("object", sort=False)}
    for k in range(min(review_crops, len(review))):
        stretch = _row(review, k)
        obj = int(stretch["object"])
        rows = rows_by_object[obj]
        frames = rows["frame"]
        within = (frames >= stretch["first_frame"]) & (frames <= stretch["last_frame"])
        inside = rows[within]
        crop_plan.append(
            (
                k,
                worst_frames(
                    inside["frame"].to_numpy(),
                    inside["max_consistency"].to_numpy(),
                    crops_per_stretch,
                ),
            )
        )

    curve_jobs = [(obj, f"figures/{_object_name(obj)}.png") for obj in drawn_objects]
    crops: dict[int, list[dict[str, Any]]] = {}
    by_frame: dict[int, list[tuple[int, bool, str, dict[str, Any]]]] = {}
    for k, frames in crop_plan:
        obj = int(review["object"].iloc[k])
        entries = crops.setdefault(k, [])
        for number in frames:
            for kind, all_segments in (("best", False), ("segments", True)):
                name = f"crops/{_object_name(obj)}_frame-{number:06d}_{kind}.png"
                entry = {"frame": number, "kind": kind, "file": name}
                entries.append(entry)
                by_frame.setdefault(number, []).append((obj, all_segments, name, entry))
    if curve_jobs:
        (folder / "figures").mkdir(exist_ok=True)
    if by_frame:
        (folder / "crops").mkdir(exist_ok=True)

    total = len(curve_jobs) + sum(len(drawn) for drawn in by_frame.values())
    bar = _progress(total, "figures", quiet)
    try:
        with _CurvePainter(consistency, workers=workers, jobs=len(curve_jobs)) as painter:
            for obj, name in curve_jobs:
                painter.submit((str(folder / name), obj, threshold, min_frames), bar)
            # While the workers draw: the tables, then the crops.
            save_table("table.parquet", lambda tmp: table.to_parquet(tmp, index=False))
            save_table("table.csv", lambda tmp: table.to_csv(tmp, index=False))
            save_table(
                "summary.csv", lambda tmp: analysis.summary.to_csv(tmp, index_label="object")
            )
            # Crops are quick to draw here while the curves are drawn in worker processes; the
            # frames they need are decoded again, on the reader's threads.
            drawn: dict[str, dict[str, Any]] = {}
            for number, a, b in read_frames(sorted(by_frame)):
                for obj, all_segments, name, entry in by_frame[number]:
                    if name not in drawn:
                        picture, about = overlay_crop(
                            a, b, obj, background_b=background_b, all_segments=all_segments
                        )
                        _save_png(folder / name, picture)
                        drawn[name] = about
                    entry.update(drawn[name])
                    bar.update(1)
    finally:
        bar.close()
    written += [name for _, name in curve_jobs]
    written += list(drawn)
    figures = dict(curve_jobs)

    review_out = review.copy()
    review_out["crop_frames"] = [
        " ".join(str(frame) for frame in dict.fromkeys(e["frame"] for e in crops.get(k, [])))
        for k in range(len(review))
    ]
    save_table("review.csv", lambda tmp: review_out.to_csv(tmp, index_label="rank"))

    page = render_html(
        analysis=analysis,
        info=info,
        figures=figures,
        crops=crops,
        folder=folder,
        threshold=threshold,
        min_frames=min_frames,
    )
    write_bytes_atomically(folder / "report.html", page.encode("utf-8"))
    written.append("report.html")
    return written


# ----------------------------------------------------------------------------------------------
# The consistency curves: matplotlib, in worker processes when there are several cores

_worker_consistency: Any = None


def _start_worker(consistency: Any, in_process: bool = False, parent: int | None = None) -> None:
    global _worker_consistency
    _worker_consistency = consistency
    if not in_process:
        import signal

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
    import signal

    if parent is None:
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        watched = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux
        watched = False
    if os.getppid() != parent:  # the parent died before the watch began
        os._exit(1)
    if watched:
        return
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="segconsist-parent-watch", daemon=True).start()


def _draw_curve(job: tuple[str, int, float, int]) -> None:
    from .plot import plot_series

    path, obj, threshold, min_frames = job
    with atomic_path(Path(path), durable=False) as tmp:
        plot_series(
            _worker_consistency,
            obj,
            threshold=threshold,
            min_frames=min_frames,
            weak=True,
            path=tmp,
        )


def _warm_up_matplotlib() -> None:
    """Import matplotlib and load its font here, once, rather than in every forked worker."""
    import io

    from matplotlib.figure import Figure

    figure = Figure(figsize=(1, 1), dpi=20)
    figure.add_subplot().set_title("warm")
    figure.savefig(io.BytesIO(), format="png")


class _CurvePainter:
    """Draws curves in a pool of forked processes (a few jobs in flight), or here.

    At most ``workers`` processes, never more than the usable cores or the ``jobs`` to draw;
    with one, the curves are drawn in this process.
    """

    def __init__(self, consistency: Any, *, workers: int, jobs: int):
        import multiprocessing

        from .overlap import usable_cores

        self.consistency = consistency
        self.pool = None
        self.pending: dict[Any, Any] = {}
        workers = min(workers, usable_cores(), jobs)
        if workers > 1 and "fork" in multiprocessing.get_all_start_methods():
            import concurrent.futures

            _warm_up_matplotlib()
            # fork: the workers start at once, with the modules already imported
            self.pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=workers,
                mp_context=multiprocessing.get_context("fork"),
                initializer=_start_worker,
                initargs=(consistency, False, os.getpid()),
            )
        else:
            _start_worker(consistency, in_process=True)

    def submit(self, job: tuple[str, int, float, int], bar: Any) -> None:
        if self.pool is None:
            _draw_curve(job)
            bar.update(1)
            return
        self.pending[self.pool.submit(_draw_curve, job)] = bar
        # Keep submitting without waiting: the caller draws crops meanwhile. The futures are
        # collected as they finish.
        for future in [f for f in self.pending if f.done()]:
            future.result()
            self.pending.pop(future).update(1)

    def __enter__(self) -> _CurvePainter:
        return self

    def __exit__(self, *exc_info: Any) -> None:
        if self.pool is None:
            return
        try:
            if exc_info[0] is None:
                import concurrent.futures

                for future in concurrent.futures.as_completed(list(self.pending)):
                    future.result()
                    self.pending.pop(future).update(1)
        finally:
            self.pool.shutdown(wait=True, cancel_futures=True)


# ----------------------------------------------------------------------------------------------
# Overlay crops, drawn with numpy and Pillow


def overlay_crop(
    a: np.ndarray,
    b: np.ndarray,
    obj: int,
    *,
    background_b: int = 0,
    all_segments: bool = False,
    margin: int = 16,
    width: int = 260,
) -> tuple[np.ndarray, dict[str, Any]]:
    """A crop around one object of A with B's segments, as an RGB image for the report.

    The picture of :func:`segconsist.plot.plot_overlay` (which see) drawn without matplotlib:
    on grey, A_i green, its best segment red and their intersection blue; or, with
    ``all_segments``, every segment overlapping A_i in its own colour and A_i's outline green.
    Enlarged by a whole factor (nearest neighbour) to about ``width`` pixels.

    Returns
    -------
    picture : ndarray of uint8, (H, W, 3)
    about : dict
        ``best_segment`` (or None), ``iou`` and ``n_segments`` (overlapping segments), with the
        same rules as the table: IoU over every pixel of the frames given, ties to the lowest id.
    """
    inside = a == obj
    rows, cols = np.flatnonzero(inside.any(axis=1)), np.flatnonzero(inside.any(axis=0))
    if rows.size == 0:
        raise ValueError(f"object {obj} is not in this frame")
    r0, r1 = max(0, rows[0] - margin), min(a.shape[0], rows[-1] + margin + 1)
    c0, c1 = max(0, cols[0] - margin), min(a.shape[1], cols[-1] + margin + 1)
    segments, best, best_iou = best_segment(inside, b, background_b=background_b)
    best = None if best is None else int(best)

    obj_crop = inside[r0:r1, c0:c1]
    seg_crop = b[r0:r1, c0:c1]
    picture = np.full(obj_crop.shape + (3,), 0.5)
    blend(picture, obj_crop, seg_crop, segments, best, all_segments=all_segments)
    scale = int(min(8, max(1, round(width / max(obj_crop.shape[1], 1)))))
    picture = (picture * 255 + 0.5).astype(np.uint8)
    picture = np.repeat(np.repeat(picture, scale, axis=0), scale, axis=1)
    if all_segments:
        # the object's outline: its pixels with a neighbour outside, drawn at the enlarged size
        big = np.repeat(np.repeat(obj_crop, scale, axis=0), scale, axis=1)
        padded = np.pad(big, 1)
        edge = big & ~(padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:])
        picture[edge] = (GREEN * 255 + 0.5).astype(np.uint8)
    about = {"best_segment": best, "iou": best_iou, "n_segments": int(segments.size)}
    return picture, about


def _save_png(path: Path, picture: np.ndarray) -> None:
    from PIL import Image

    with atomic_path(path, durable=False) as tmp:
        Image.fromarray(picture).save(tmp, format="PNG", compress_level=1)


# ----------------------------------------------------------------------------------------------
# The page

_CATEGORY_TEXT = {
    "good": ("A", "good", "consistency above the threshold for enough consecutive frames"),
    "standing": ("B", "standing", "too slow to expect motion segments (needs speeds)"),
    "stopping_starting": ("C", "stopping/starting", "slow and changing speed (needs speeds)"),
    "segmentation_problem": (
        "D",
        "segmentation problem",
        "moving and fully visible, yet no good segment",
    ),
    "other": (
        "E",
        "other",
        "touches the border or the mask's edge, or lost a large part of "
        "its area (occlusion, leaving the view)",
    ),
}

_STYLE = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: #1d1d1f;
       margin: 0 auto; max-width: 1180px; padding: 1.2em 1.6em 4em; background: #fff; }
h1 { font-size: 1.55em; margin: 0.2em 0 0.1em; }
h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ddd; padding-bottom: 0.2em; }
h3 { font-size: 1.05em; margin: 0 0 0.3em; }
.sub { color: #555; margin: 0 0 1em; }
code, .mono { font-family: ui-monospace, SFMono-Regular, Menlo, Consolas, monospace;
              font-size: 0.9em; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-variant-numeric: tabular-nums; }
th, td { padding: 0.18em 0.7em; border-bottom: 1px solid #e5e5e5; text-align: right; }
th { background: #f5f5f7; font-weight: 600; }
td.l, th.l { text-align: left; }
.keys { display: flex; flex-wrap: wrap; gap: 0.8em; margin: 0.8em 0; padding: 0; }
.keys li { list-style: none; background: #f5f5f7; border-radius: 6px; padding: 0.5em 0.9em; }
.keys b { display: block; font-size: 1.35em; }
article { border: 1px solid #ddd; border-radius: 8px; padding: 0.8em 1em; margin: 1em 0; }
article p { margin: 0.2em 0 0.6em; color: #444; }
.crops { display: flex; flex-wrap: wrap; gap: 0.6em; }
figure { margin: 0; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid #eee; }
.crops img { width: 260px; }
figcaption { font-size: 0.85em; color: #555; }
.curve img { width: 800px; }
details { margin: 0.6em 0; }
summary { cursor: pointer; font-weight: 600; }
.note { color: #555; font-size: 0.92em; }
"""

# Only for automated checks (the report needs no script): note in <body data-images> whether
# every figure decoded.
_STATUS_SCRIPT = """
window.addEventListener("load", function () {
  var images = document.images, broken = 0;
  for (var i = 0; i < images.length; i++) {
    if (!images[i].complete || images[i].naturalWidth === 0) { broken += 1; }
  }
  document.body.setAttribute("data-images",
    (broken ? "broken " + broken : "ok " + images.length) + " of " + images.length);
});
"""


def _row(frame: Any, k: int) -> dict[str, Any]:
    """Row ``k`` with each column's own type (``iloc`` would make the ints floats)."""
    return {name: frame[name].iloc[k] for name in frame.columns}


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _image(folder: Path, name: str, alt: str) -> str:
    data = base64.b64encode((folder / name).read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{_e(alt)}">'


def _number(value: Any, digits: int = 1) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if np.isnan(value) else f"{value:.{digits}f}"
    return _e(value)


def _category_table(summary: Any) -> str:
    total = summary.loc["total"]
    percent = summary.loc["percent"]
    without = summary.loc["percent without standing"]
    rows = []
    for name, (letter, label, meaning) in _CATEGORY_TEXT.items():
        rows.append(
            f'<tr><td class="l">{letter}</td><td class="l">{_e(label)}</td>'
            f"<td>{_number(total[name])}</td><td>{_number(percent[name])}</td>"
            f'<td>{_number(without[name])}</td><td class="l note">{_e(meaning)}</td></tr>'
        )
    return (
        '<table><tr><th></th><th class="l">category</th><th>steps</th><th>%</th>'
        '<th>% without standing</th><th class="l">meaning</th></tr>'
        + "".join(rows)
        + f'<tr><td></td><td class="l"><b>all</b></td><td><b>{_number(total["n_frames"])}</b>'
        f"</td><td>100.0</td><td>{_number(without['n_frames'])}</td><td></td></tr></table>"
    )


def _object_table(summary: Any, anchors: dict[int, str]) -> str:
    columns = [
        "first_frame",
        "last_frame",
        "ended",
        "n_frames",
        "good",
        "standing",
        "stopping_starting",
        "segmentation_problem",
        "other",
    ]
    heads = ["object", "first", "last", "ended", "steps", "A", "B", "C", "D", "E"]
    out = [
        "<table><tr>"
        + "".join(f'<th class="{"l" if h in ("object", "ended") else ""}">{h}</th>' for h in heads)
        + "</tr>"
    ]
    for obj in summary.index:
        if isinstance(obj, str):
            continue
        row = summary.loc[obj]
        link = anchors.get(int(obj))
        name = f'<a href="#{link}">{_e(obj)}</a>' if link else _e(obj)
        cells = "".join(
            f'<td class="{"l" if c == "ended" else ""}">{_number(row[c])}</td>' for c in columns
        )
        out.append(f'<tr><td class="l">{name}</td>{cells}</tr>')
    out.append("</table>")
    return "".join(out)


def _stretch_table(review: Any, start: int, limit: int) -> str:
    out = [
        "<table><tr><th>rank</th><th>object</th><th>first</th><th>last</th><th>frames</th>"
        "<th>mean</th><th>min</th></tr>"
    ]
    for k in range(start, min(len(review), limit)):
        s = _row(review, k)
        out.append(
            f"<tr><td>{k + 1}</td><td>{_e(s['object'])}</td><td>{_e(s['first_frame'])}</td>"
            f"<td>{_e(s['last_frame'])}</td><td>{_e(s['n_frames'])}</td>"
            f"<td>{s['mean_consistency']:.2f}</td><td>{s['min_consistency']:.2f}</td></tr>"
        )
    out.append("</table>")
    return "".join(out)


def _stretch_story(table: Any, obj: int, first: int, last: int) -> str:
    """One sentence on what the categories of a stretch are."""
    rows = table[(table["object"] == obj) & (table["frame"] >= first) & (table["frame"] <= last)]
    counts = rows["category"].value_counts()
    parts = [
        f"{int(counts[name])} {_CATEGORY_TEXT[name][1]}"
        for name in _CATEGORY_TEXT
        if name in counts and counts[name]
    ]
    zero = int((rows["max_consistency"] == 0).sum())
    union = rows["consistency_best_union"].mean() if len(rows) else float("nan")
    text = "; ".join(parts)
    if zero:
        text += f"; consistency 0 in {zero} frames"
    if len(rows) and not np.isnan(union):
        text += f"; the best union of segments reaches {union:.2f} on average"
    return text


def render_html(
    *,
    analysis: Any,
    info: dict[str, Any],
    figures: dict[int, str],
    crops: dict[int, list[dict[str, Any]]],
    folder: Path,
    threshold: float,
    min_frames: int,
) -> str:
    """The report as one HTML document (figures read from ``folder`` and embedded)."""
    summary, review, table = analysis.summary, analysis.review, analysis.table
    objects = [obj for obj in summary.index if not isinstance(obj, str)]
    n_steps = summary.attrs.get("n_steps", int(len(table)))
    good = summary.loc["total"]["good"]
    good_text = f"{100.0 * good / n_steps:.1f} %" if n_steps else "–"
    only_a, only_b = info.get("only_a", []), info.get("only_b", [])

    # Each object's curve is embedded once: with its longest reviewed stretch, else at the end.
    curve_at: dict[int, int] = {}
    for k in sorted(crops):
        curve_at.setdefault(int(review["object"].iloc[k]), k)
    anchors = {obj: f"stretch-{k + 1}" for obj, k in curve_at.items()}
    for obj in figures:
        anchors.setdefault(obj, f"object-{obj}")

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(info.get('title', 'segconsist report'))}</title>",
        f"<style>{_STYLE}</style></head>",
        '<body data-images="pending">',
        f"<h1>{_e(info.get('title', 'segconsist report'))}</h1>",
        f'<p class="sub">A: <code>{_e(info.get("a"))}</code> &nbsp;·&nbsp; B: '
        f"<code>{_e(info.get('b'))}</code> &nbsp;·&nbsp; frames {_e(info.get('first_frame'))}–"
        f"{_e(info.get('last_frame'))} &nbsp;·&nbsp; segconsist {_e(info.get('version'))}</p>",
        '<h2 id="summary">Summary</h2>',
        '<ul class="keys">',
        f"<li><b>{_e(info.get('n_frames'))}</b>frames compared</li>",
        f"<li><b>{len(objects)}</b>objects in A</li>",
        f"<li><b>{_e(n_steps)}</b>potential tracking steps</li>",
        f"<li><b>{good_text}</b>good (A)</li>",
        f"<li><b>{len(review)}</b>critical stretches</li>",
        "</ul>",
        f"<p>A step (a frame of an object) is good when the object's best-matching segment has "
        f"a consistency (IoU) above {threshold:g} in at least {min_frames} consecutive frames. "
        f"Every other step belongs to a critical stretch, listed below longest first.</p>",
    ]
    if only_a or only_b:
        parts.append(
            f'<p class="note">Skipped: {len(only_a)} frames only in A, {len(only_b)} only in B '
            "(see the end of the report).</p>"
        )
    parts.append(_category_table(summary))

    parts.append('<h2 id="review">Review list</h2>')
    parts.append(
        "<p>The critical stretches: runs of consecutive frames in which an object is present but "
        "not in a good stretch, longest first. Crops of the worst frames: left, A's object in "
        '<span style="color:#0a0">green</span>, its best segment of B in '
        '<span style="color:#d00">red</span>, their intersection in '
        '<span style="color:#04f">blue</span>; right, every segment that overlaps the object, '
        "with the object outlined in green. Curves: best segment (solid black), best two "
        "(dashed), best union of the k best (dotted), exact best union (dash-dot); green "
        "shading marks good stretches.</p>"
    )
    if not objects:
        parts.append("<p>A has no objects in these frames: there is nothing to review.</p>")
    elif not len(review):
        parts.append("<p>No critical stretches: the two segmentations agree everywhere.</p>")
    for k in sorted(crops):
        s = _row(review, k)
        obj = int(s["object"])
        first, last = int(s["first_frame"]), int(s["last_frame"])
        parts.append(f'<article id="stretch-{k + 1}">')
        parts.append(
            f"<h3>{k + 1}. Object {obj}: frames {first}–{last} ({int(s['n_frames'])} frames)</h3>"
        )
        parts.append(
            f"<p>Mean consistency {s['mean_consistency']:.2f}, lowest {s['min_consistency']:.2f}; "
            f"{_e(_stretch_story(table, obj, first, last))}.</p>"
        )
        if curve_at.get(obj) == k and obj in figures:
            parts.append(
                f'<figure class="curve">{_image(folder, figures[obj], f"object {obj}")}</figure>'
            )
        elif obj in curve_at:
            parts.append(
                f'<p class="note">Curve: see <a href="#stretch-{curve_at[obj] + 1}">'
                f"stretch {curve_at[obj] + 1}</a>.</p>"
            )
        parts.append('<div class="crops">')
        for entry in crops[k]:
            if entry["kind"] == "best":
                iou = entry.get("iou", 0.0)
                shown = f"{iou:.3f}" if 0 < iou < 0.01 else f"{iou:.2f}"
                what = (
                    "no segment"
                    if entry.get("best_segment") is None
                    else f"best segment {entry['best_segment']}, IoU {shown}"
                )
            else:
                what = f"{entry.get('n_segments', 0)} overlapping segments"
            alt = "object {}, frame {}: {}".format(obj, entry["frame"], what)
            parts.append(
                f"<figure>{_image(folder, entry['file'], alt)}"
                f"<figcaption>frame {entry['frame']}: {_e(what)}</figcaption></figure>"
            )
        parts.append("</div></article>")
    if len(review) > len(crops):
        limit = 500
        capped = ""
        if len(review) > limit:
            capped = f" (the first {limit - len(crops)} shown; all in review.csv)"
        parts.append(
            f"<details><summary>{len(review) - len(crops)} more critical stretches{capped}"
            "</summary>"
        )
        parts.append(_stretch_table(review, len(crops), limit))
        parts.append("</details>")

    parts.append('<h2 id="objects">Objects</h2>')
    parts.append(
        "<p>The paper's Table 1 per object: first and last frame, why its track "
        "ended, its potential tracking steps and their categories.</p>"
    )
    parts.append(
        f"<details open><summary>Table 1, {len(objects)} objects</summary>"
        f"{_object_table(summary, anchors)}</details>"
    )
    rest = [obj for obj in sorted(figures) if obj not in curve_at]
    if rest:
        parts.append(f"<details><summary>Curves of the {len(rest)} other objects</summary>")
        for obj in rest:
            parts.append(
                f'<figure class="curve" id="object-{obj}">'
                f"{_image(folder, figures[obj], f'object {obj}')}</figure>"
            )
        parts.append("</details>")

    parts.append('<h2 id="reading">Reading the curves</h2>')
    parts.append(
        "<ul>"
        "<li><b>Low, oscillating values</b> while the object is partly occluded or turning: B "
        "over-segments it, and the best union of segments (dotted, dash-dot) lies well above the "
        "best single segment.</li>"
        "<li><b>Values around 0.5</b> even when both work: B's segment spills past the object "
        "into homogeneous background; the value drifts down as the object shrinks with "
        "distance.</li>"
        "<li><b>Near zero</b> when the object stops (its pixels fall into the large stationary "
        "segment), or <b>zero</b> when B loses it (full occlusion, leaving the view).</li>"
        "</ul>"
    )

    parts.append('<h2 id="run">About this run</h2>')
    for note in info.get("notes", []):
        parts.append(f"<p>{_e(note)}</p>")
    parts.append(f"<p>Command: <code>{_e(info.get('command', ''))}</code></p>")
    options = info.get("options", {})
    if options:
        parts.append(
            "<table>"
            + "".join(
                f'<tr><td class="l">{_e(k)}</td><td class="l"><code>{_e(v)}</code></td></tr>'
                for k, v in options.items()
            )
            + "</table>"
        )
    height, width = info.get("frame_shape", (0, 0))
    parts.append(
        f"<p>Frames of {width}×{height} pixels. Started {_e(info.get('created'))}, "
        f"finished {_e(info.get('finished'))}.</p>"
    )
    for side, numbers in (("A", only_a), ("B", only_b)):
        if numbers:
            shown = ", ".join(str(n) for n in numbers[:200])
            more = f", … ({len(numbers)} in all)" if len(numbers) > 200 else ""
            parts.append(f'<p class="note">Frames only in {side}, skipped: {shown}{more}</p>')
    parts.append(
        '<p class="note">Files next to this report: table.parquet and table.csv (one row per '
        "frame and object), summary.csv (Table 1), review.csv (every critical stretch), "
        "figures/ and crops/ (the PNGs above).</p>"
    )
    parts.append(f"<script>{_STATUS_SCRIPT}</script>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
