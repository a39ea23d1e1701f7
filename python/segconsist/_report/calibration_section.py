"""The calibration's section of the report (see :mod:`segconsist.calibration`).

:func:`render_section` is the HTML section the report shows after its summary, with the
figure of :func:`segconsist.calibration.plot_precision_recall`; it only reads the calibration's
tables.
"""

from __future__ import annotations

import base64
import html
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
        What :func:`segconsist.calibrate` returned.
    folder : str or path
        Where the figure is written (made if missing).
    figure : str, default "calibration-pr.png"
        The figure's file name.
    review_rows : int, default 20
        How many stretches of the review list to show.

    Returns
    -------
    str
        The ``<section>`` fragment.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_path(folder / figure, durable=False) as tmp:
        plot_precision_recall(calibration, tmp)
    picture = base64.b64encode((folder / figure).read_bytes()).decode("ascii")
    cal = calibration
    best = cal.best
    summary = cal.summary
    per_column = []
    for column in cal.settings["columns"]:
        rows = summary[summary["column"] == column]
        top = (
            rows.iloc[int(np.nanargmax(rows["best_f1"].to_numpy()))]
            if rows["best_f1"].notna().any()
            else rows.iloc[0]
        )
        paper = cal.paper[column]
        per_column.append(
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
    points = [("calibrated best", best)] if best else []
    points.append(
        ("paper 0.33 / 5", cal.paper.get("max_consistency") or next(iter(cal.paper.values())))
    )
    confusion = [
        [
            name,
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
        for name, p in points
    ]
    parts = [
        '<section class="calibration">',
        "<h2>Does low consistency find the failures?</h2>",
        f"<p>{cal.n_scored} tracking steps scored against ground truth; {cal.n_failures} are "
        f"failures (truth IoU below {cal.failure_below:g}"
        f"{' for A or for B' if cal.settings['with_truth_b'] else ' for A'}). "
        f"{len(cal.missed)} truth objects are matched by no object of A and have no step to "
        "flag.</p>",
        _answer(points),
        f'<img src="data:image/png;base64,{picture}" '
        'alt="precision-recall of the consistency flag">',
        "<h3>Per consistency column</h3>",
        _html_table(
            [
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
            ],
            per_column,
        ),
        "<h3>Operating points</h3>",
        _html_table(
            [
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
            ],
            confusion,
        ),
    ]
    if best is not None:
        review = cal.review_list().head(review_rows)
        parts += [
            f"<h3>Review list under the calibrated point ({html.escape(best.describe())})</h3>",
            _html_table(
                [
                    "object",
                    "first frame",
                    "last frame",
                    "frames",
                    "mean consistency",
                    "failures / scored",
                ],
                [
                    [
                        r.object,
                        r.first_frame,
                        r.last_frame,
                        r.n_frames,
                        r.mean_consistency,
                        f"{r.n_failures} / {r.n_scored}",
                    ]
                    for r in review.itertuples()
                ],
            ),
        ]
    parts.append("</section>")
    return "\n".join(parts)
