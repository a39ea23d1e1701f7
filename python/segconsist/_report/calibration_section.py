"""The calibration's figure and its section of the report (see :mod:`segconsist.calibration`).

:func:`plot_precision_recall` draws the precision-recall curves of a
:class:`~segconsist.calibrate.Calibration`; :func:`render_section` is the HTML section the report
shows after its summary. Both only read the calibration's tables.
"""

from __future__ import annotations

import base64
import html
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
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("recall (failures flagged)")
    ax.set_ylabel("precision (flags that are failures)")
    ax.set_title(f"flag vs truth IoU < {calibration.failure_below:g}, runs of {min_frames}")
    ax.legend(loc="lower left", fontsize=7)
    if path is not None:
        fig.savefig(path, dpi=150, bbox_inches="tight", format="png")
    return fig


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
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    from ..report import atomic_path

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
