"""The calibration's figure and its section of the report (see :mod:`segconsist.calibrate`).

:func:`plot_precision_recall` draws the precision-recall curves of a
:class:`~segconsist.calibrate.Calibration`; :func:`render_section` is the HTML section the report
shows after its summary. Both only read the calibration's tables.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: How each consistency column is named and drawn.
STYLES = {
    "max_consistency": ("best segment", "-"),
    "consistency_k2": ("best two", "--"),
    "consistency_best_prefix": ("best prefix", ":"),
    "consistency_best_union": ("exact best union", "-."),
}


def plot_precision_recall(calibration: Any, path=None, *, min_frames=None, ax=None):
    """Precision against recall of the flag, one line per consistency column.

    Each line runs over the thresholds at one run length: ``min_frames`` (default: the calibrated
    best's). The calibrated best operating point is marked with a star, the paper's 0.33 over 5
    frames (on the best segment) with a square.

    Parameters
    ----------
    calibration : Calibration
    path : str or path, optional
        Where to save the figure (PNG at 150 dpi).
    min_frames : int, optional
        The run length of the lines.
    ax : matplotlib Axes, optional
        Draw into these axes instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    try:
        from matplotlib.figure import Figure
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the calibration figure needs matplotlib: pip install 'segconsist[plot]'"
        ) from error
    best = calibration.best
    if min_frames is None:
        min_frames = best.min_frames if best else calibration.settings["min_frames"][0]
    if ax is None:
        fig = Figure(figsize=(5.5, 4.5))
        ax = fig.subplots()
    else:
        fig = ax.figure
    curves = calibration.curves
    for column in calibration.settings["columns"]:
        rows = curves[(curves["column"] == column) & (curves["min_frames"] == min_frames)]
        label, style = STYLES[column]
        ap = calibration.average_precision(column, min_frames)
        ax.plot(rows["recall"], rows["precision"], style, label=f"{label} (AP {ap:.2f})")
    paper = calibration.paper.get("max_consistency")
    if paper is not None:
        ax.plot(
            [paper.recall],
            [paper.precision],
            "s",
            color="black",
            mfc="none",
            label=f"paper: 0.33 over 5 frames (F1 {paper.f1:.2f})",
        )
    if best is not None:
        ax.plot(
            [best.recall],
            [best.precision],
            "*",
            color="crimson",
            markersize=12,
            label=f"best: {STYLES[best.column][0]} > {best.threshold:.2f} over "
            f"{best.min_frames} (F1 {best.f1:.2f})",
        )
    failures = calibration.n_failures
    if calibration.n_scored:
        base = failures / calibration.n_scored
        ax.axhline(base, color="grey", lw=0.8, ls=":", label=f"flags at random ({base:.2f})")
    _fit_axes(ax)
    ax.set_xlabel("recall (failures flagged)")
    ax.set_ylabel("precision (flags that are failures)")
    ax.set_title(f"flag vs truth IoU < {calibration.failure_below:g}, runs of {min_frames}")
    ax.legend(loc="lower left", fontsize=7)
    if path is not None:
        fig.savefig(path, dpi=150, bbox_inches="tight", format="png")
    return fig


def _fit_axes(ax) -> None:
    """Limits that hold every line and marker drawn, with a margin, inside [0, 1.02]."""
    xs, ys = [], []
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=np.float64)
        y = np.asarray(line.get_ydata(), dtype=np.float64)
        if line.get_transform() is ax.transData:  # not the horizontal line across the axes
            xs.append(x[np.isfinite(x)])
        ys.append(y[np.isfinite(y)])
    xs = np.concatenate(xs) if xs else np.zeros(0)
    ys = np.concatenate(ys) if ys else np.zeros(0)
    for values, set_limits in ((xs, ax.set_xlim), (ys, ax.set_ylim)):
        if not values.size:
            set_limits(0, 1.02)
            continue
        low, high = float(values.min()), float(values.max())
        margin = max(0.02, 0.06 * (high - low))
        set_limits(max(0.0, low - margin), min(1.02, high + margin))


def _cell(value):
    if isinstance(value, (float, np.floating)):
        return "–" if np.isnan(value) else f"{value:.3f}"
    return html.escape(str(value))


def _html_table(header, rows):
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _answer(points) -> str:
    """The three questions answered in words, at each operating point."""
    said = []
    for name, p in points:
        flags = p.tp + p.fp
        runs = "in single frames" if p.min_frames == 1 else f"over {p.min_frames} frames"
        said.append(
            f"<b>{html.escape(name)}</b> ({html.escape(STYLES[p.column][0])} above "
            f"{p.threshold:.3g} {runs}): the flag finds {p.tp} of the "
            f"{p.tp + p.fn} failures (recall {_cell(p.recall)}), and {p.fp} of its {flags} "
            f"flags are false alarms (precision {_cell(p.precision)})"
        )
    return f'<p class="answer">{"; ".join(said)}.</p>'


@dataclass
class _Point:
    """An operating point as the section names it."""

    name: str
    point: Any


def _figure(calibration: Any, folder: Path, figure: str) -> str:
    """The precision-recall figure, written into ``folder`` and embedded."""
    from .report import atomic_path

    with atomic_path(folder / figure, durable=False) as tmp:
        plot_precision_recall(calibration, tmp)
    picture = base64.b64encode((folder / figure).read_bytes()).decode("ascii")
    return (
        f'<img src="data:image/png;base64,{picture}" '
        'alt="precision-recall of the consistency flag">'
    )


def _per_column(calibration: Any) -> str:
    """Per consistency column: its AP and best point at its best run length, and the paper's."""
    summary = calibration.summary
    rows = []
    for column in calibration.settings["columns"]:
        mine = summary[summary["column"] == column]
        top = (
            mine.iloc[int(np.nanargmax(mine["best_f1"].to_numpy()))]
            if mine["best_f1"].notna().any()
            else mine.iloc[0]
        )
        paper = calibration.paper[column]
        rows.append(
            [
                STYLES[column][0],
                float(top["average_precision"]),
                float(top["best_threshold"]),
                int(top["min_frames"]),
                float(top["best_precision"]),
                float(top["best_recall"]),
                float(top["best_f1"]),
                paper.precision,
                paper.recall,
                paper.f1,
            ]
        )
    header = [
        "column",
        "AP (at its best min frames)",
        "best threshold",
        "min frames",
        "precision",
        "recall",
        "F1",
        "paper precision",
        "paper recall",
        "paper F1",
    ]
    return "<h3>Per consistency column</h3>" + _html_table(header, rows)


def _points(calibration: Any) -> list[_Point]:
    points = [_Point("calibrated best", calibration.best)] if calibration.best else []
    paper = calibration.paper.get("max_consistency") or next(iter(calibration.paper.values()))
    return points + [_Point("paper 0.33 / 5", paper)]


def _confusion(points: list[_Point]) -> str:
    header = [
        "point",
        "column",
        "threshold",
        "min frames",
        "flagged failures (tp)",
        "false alarms (fp)",
        "missed failures (fn)",
        "quiet and right (tn)",
        "precision",
        "recall",
        "F1",
    ]
    rows = [
        [
            each.name,
            STYLES[p.column][0],
            p.threshold,
            p.min_frames,
            p.tp,
            p.fp,
            p.fn,
            p.tn,
            p.precision,
            p.recall,
            p.f1,
        ]
        for each in points
        for p in [each.point]
    ]
    return "<h3>Operating points</h3>" + _html_table(header, rows)


def _review(calibration: Any, review_rows: int) -> str:
    """The first stretches of the review list under the calibrated point, with failures."""
    best = calibration.best
    if best is None:
        return ""
    review = calibration.review_list().head(review_rows)
    header = [
        "object",
        "first frame",
        "last frame",
        "frames",
        "mean consistency",
        "failures / scored",
    ]
    rows = [
        [
            r.object,
            r.first_frame,
            r.last_frame,
            r.n_frames,
            r.mean_consistency,
            f"{r.n_failures} / {r.n_scored}",
        ]
        for r in review.itertuples()
    ]
    return (
        f"<h3>Review list under the calibrated point ({html.escape(best.describe())})</h3>"
        + _html_table(header, rows)
    )


def render_section(calibration: Any, folder, *, figure="calibration-pr.png", review_rows=20) -> str:
    """The report's calibration section as an HTML fragment; writes its figure into ``folder``.

    The fragment (one ``<section>``) holds the precision-recall figure, the average precision and
    best operating point per column, the confusion counts of the calibrated best and of the
    paper's 0.33 over 5 frames, and the first ``review_rows`` stretches of the review list under
    the calibrated point with their failure counts. The figure is embedded in the fragment (the
    report stays one self-contained file) and also kept in ``folder`` as ``figure``.

    Parameters
    ----------
    calibration : Calibration
    folder : str or Path
        Where the figure is written (made if missing).
    figure : str, default "calibration-pr.png"
        The figure's file name.
    review_rows : int, default 20
        How many stretches of the calibrated review list to show.

    Returns
    -------
    str
        The HTML fragment.

    Examples
    --------
    >>> render_section(calibration, "out")  # doctest: +SKIP
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cal = calibration
    points = _points(cal)
    missed = len(cal.missed)
    missed_words = (
        f"{missed} truth object is matched by no object of A and has"
        if missed == 1
        else f"{missed} truth objects are matched by no object of A and have"
    )
    parts = [
        '<section class="calibration">',
        "<h2>Does low consistency find the failures?</h2>",
        f"<p>{cal.n_scored} tracking steps scored against ground truth; {cal.n_failures} are "
        f"failures (truth IoU below {cal.failure_below:g}"
        f"{' for A or for B' if cal.settings['with_truth_b'] else ' for A'}). "
        f"{missed_words} no step to flag.</p>",
        _answer([(each.name, each.point) for each in points]),
        _figure(cal, folder, figure),
        _per_column(cal),
        _confusion(points),
        _review(cal, review_rows),
        "</section>",
    ]
    return "\n".join(part for part in parts if part)
