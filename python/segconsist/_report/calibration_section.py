"""The calibration's section of the report (see :mod:`segconsist.calibration`).

:func:`render_section` is the HTML section the report shows after its summary, with the
figure of :func:`segconsist.calibration.plot_precision_recall`; it only reads the calibration's
tables.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.files import atomic_path
from ..calibration import STYLES, plot_precision_recall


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
