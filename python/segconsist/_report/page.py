"""The report's page: one self-contained HTML document (see :mod:`segconsist.report`).

Figures and crops are embedded as base64 images. The page works without JavaScript; a short
inline script adds the frame-by-frame review of each critical stretch (a slider, and the arrow
keys, step through every frame: its crop, and a cursor on the object's curve) and records in
``<body data-images>`` whether every image decoded, for automated checks.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .crops import (
    BACKGROUND_SEGMENT,
    BEST,
    INTERSECTION,
    OBJECT,
    OTHER,
    SWATCHES,
)

__all__ = [
    "CRITICAL",
    "Crop",
    "Strip",
    "Stretch",
    "render_html",
    "render_article",
    "STATUS_SCRIPT",
    "VIEWER_SCRIPT",
    "plural",
]

#: The ``kind`` of the stretches of :meth:`Consistency.review_list` in ``review.csv``.
CRITICAL = "critical"


@dataclass
class Strip:
    """The frame-by-frame review of one stretch: its tiles as one JPEG, shown a tile at a time.

    ``frames`` and ``captions`` per tile, ``columns`` tiles per row of the image, ``tile``
    (width, height), ``start`` the position shown first and ``extent`` the curve's axes
    (from :meth:`CurveCanvas.draw`, for the cursor).
    """

    frames: list[int]
    captions: list[str]
    columns: int
    tile: list[int]
    jpeg: bytes
    start: int
    extent: dict[str, float] | None = None


@dataclass
class Crop:
    """The crops of one frame of a stretch.

    ``panels`` maps ``"best"`` (and ``"segments"`` when two or more segments overlap the
    object) to what :func:`segconsist.report.overlay_crop` found, with the PNG's ``file``.
    """

    frame: int
    panels: dict[str, dict[str, Any]]
    no_video: bool = False


@dataclass
class Stretch:
    """One row of the review list that the page shows in full, with what was drawn of it."""

    rank: int  # from 1, as review.csv counts
    kind: str
    object: int
    first_frame: int
    last_frame: int
    n_frames: int
    mean_consistency: float
    min_consistency: float
    mean_best_union: float
    rows: Any  # the table's rows of the stretch
    best: dict[int, int | None]  # frame -> the table's best segment
    crop_frames: list[int]
    crops: list[Crop] = field(default_factory=list)
    stepped: bool = True  # gets a frame-by-frame strip (within the report's strip_frames)
    strip: Strip | None = None

    @property
    def n_tiles(self) -> int:
        """The tiles of its frame-by-frame strip: one a frame, none when it is not stepped."""
        return len(self.rows) if self.stepped else 0

    @classmethod
    def of_row(cls, row: dict[str, Any], **drawn: Any) -> Stretch:
        """The stretch of one row of the review list (a dict of column -> value)."""
        return cls(
            kind=str(row.get("kind", CRITICAL)),
            object=int(row["object"]),
            first_frame=int(row["first_frame"]),
            last_frame=int(row["last_frame"]),
            n_frames=int(row["n_frames"]),
            mean_consistency=float(row["mean_consistency"]),
            min_consistency=float(row["min_consistency"]),
            mean_best_union=float(row.get("mean_best_union", np.nan)),
            **drawn,
        )


def plural(count: int, one: str, many: str | None = None) -> str:
    """``1 frame``, ``2 frames``: the count and the word in the right number."""
    return f"{count} {one if count == 1 else (many or one + 's')}"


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
.why { margin: 0.3em 0 0.6em 1.2em; padding: 0; color: #333; font-size: 0.93em; }
.viewer { display: flex; flex-wrap: wrap; gap: 1em; align-items: flex-start; outline: none; }
.curvebox { position: relative; width: 800px; max-width: 100%; }
.curvebox img { width: 100%; }
.cursor { position: absolute; width: 0; margin-left: -1px; border-left: 3px solid #e67e00;
          box-shadow: 0 0 0 1px rgba(255, 255, 255, 0.8); pointer-events: none; }
.cursor::before { content: ""; position: absolute; top: -10px; left: -8px;
                  border: 6px solid transparent; border-top: 9px solid #e67e00; }
.step { width: 192px; }
.tile { width: 192px; height: 144px; border: 1px solid #ccc; background-color: #808080;
        background-repeat: no-repeat; }
.step input { width: 192px; margin: 0.4em 0 0.2em; }
.shown { font-size: 0.85em; color: #333; min-height: 3.4em; }
.legend { display: flex; flex-wrap: wrap; gap: 0.15em 0.9em; margin: 0.3em 0 0; padding: 0;
          font-size: 0.9em; color: #333; }
.legend li { list-style: none; }
.swatch { display: inline-block; width: 0.9em; height: 0.9em; margin-right: 0.3em;
          border: 1px solid #555; vertical-align: -0.1em; }
.frame .panels { display: flex; gap: 4px; }
.frame { max-width: 530px; }
"""

# For automated checks: note in <body data-images> whether every figure decoded.
STATUS_SCRIPT = """
window.addEventListener("load", function () {
  var images = document.images, broken = 0;
  for (var i = 0; i < images.length; i++) {
    if (!images[i].complete || images[i].naturalWidth === 0) { broken += 1; }
  }
  document.body.setAttribute("data-images",
    (broken ? "broken " + broken : "ok " + images.length) + " of " + images.length);
});
"""


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


class _Pictures:
    """The page's PNGs as ``<img>`` elements: encoded already (by the drawing workers, as they
    drew them), else read from ``folder`` and encoded here."""

    def __init__(self, folder: Path, encoded: dict[str, str] | None = None):
        self.folder = folder
        self.encoded = encoded or {}

    def __call__(self, name: str, alt: str) -> str:
        data = self.encoded.get(name)
        if data is None:
            data = base64.b64encode((self.folder / name).read_bytes()).decode("ascii")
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


def _stretch_table(listed: Any, ranks: Sequence[int]) -> str:
    """The stretches of ``listed`` at these ranks (from 1) as a table."""
    out = [
        "<table><tr><th>rank</th><th>object</th><th>first</th><th>last</th><th>frames</th>"
        "<th>mean</th><th>min</th><th>best union</th></tr>"
    ]
    # the rows at once (row_of, a lookup a column, cost seconds for a thousand rows)
    rows = listed.iloc[[rank - 1 for rank in ranks]].to_dict("records")
    for rank, s in zip(ranks, rows):
        union = s.get("mean_best_union", np.nan)
        out.append(
            f"<tr><td>{rank}</td><td>{_e(s['object'])}</td><td>{_e(s['first_frame'])}</td>"
            f"<td>{_e(s['last_frame'])}</td><td>{_e(s['n_frames'])}</td>"
            f"<td>{s['mean_consistency']:.2f}</td><td>{s['min_consistency']:.2f}</td>"
            f"<td>{_number(float(union), 2)}</td></tr>"
        )
    out.append("</table>")
    return "".join(out)


# What a curve looks like in a stretch, and what it means (docs/method.md, "Reading the curves").
def _patterns(rows: Any) -> list[str]:
    """The explanations whose pattern the stretch's rows show, most telling first."""
    best = rows["max_consistency"].to_numpy(dtype=np.float64)
    union = rows["consistency_best_union"].to_numpy(dtype=np.float64)
    if not best.size:
        return []
    found = []
    gain = union - best
    split = int((gain > 0.1).sum())
    if split >= max(2, 0.25 * best.size):
        found.append(
            f"<b>The unions lie well above the best segment</b> in {plural(split, 'frame')}: B "
            "over-segments the object (typically while it is partly occluded or turning), "
            "and the weak test recovers part of the agreement."
        )
    near_zero = int(((best > 0) & (best < 0.05)).sum())
    if near_zero >= max(2, 0.25 * best.size):
        found.append(
            f"<b>Near zero</b> in {plural(near_zero, 'frame')}: the object's best match is a "
            "segment far larger than it (in a motion segmentation, typically the stationary "
            "one: the object stopped, or moves too little to leave it)."
        )
    zero = int((best == 0).sum())
    if zero:
        found.append(
            f"<b>Zero</b> in {plural(zero, 'frame')}: no segment of B overlaps the object (B "
            "lost it: full occlusion, leaving the view, or a region B leaves unsegmented)."
        )
    middle = (best >= 0.35) & (best <= 0.65) & (gain < 0.05)
    if middle.sum() >= max(2, 0.5 * best.size):
        found.append(
            f"<b>Around 0.5</b> in {plural(int(middle.sum()), 'frame')}, unions adding nothing: "
            "one segment covers the object but spills past it into the background "
            "(or covers only a part of it); the value drifts as the object's size changes."
        )
    return found


def _stretch_story(rows: Any) -> str:
    """One sentence on what the categories of a stretch are."""
    counts = rows["category"].value_counts()
    parts = [
        f"{_CATEGORY_TEXT[name][1]}: {plural(int(counts[name]), 'frame')}"
        for name in _CATEGORY_TEXT
        if name in counts and counts[name]
    ]
    union = rows["consistency_best_union"].mean() if len(rows) else float("nan")
    text = "; ".join(parts)
    if len(rows) and not np.isnan(union):
        text += f"; the best union of segments reaches {union:.2f} on average"
    return text


def _hex(colour: Any) -> str:
    r, g, b = (int(float(v) * 255 + 0.5) for v in colour)
    return f"#{r:02x}{g:02x}{b:02x}"


def _legend(meanings: Sequence[str]) -> str:
    """A legend in the page's text: a swatch and the words for each meaning drawn."""
    items = "".join(
        f'<li><span class="swatch" style="background:{_hex(SWATCHES[m])}"></span>{_e(m)}</li>'
        for m in meanings
    )
    return f'<ul class="legend">{items}</ul>'


VIEWER_SCRIPT = """
function segconsistViewer(viewer) {
  var data = JSON.parse(viewer.getAttribute("data-steps"));
  var slider = viewer.querySelector("input[type=range]");
  var tile = viewer.querySelector(".tile");
  var shown = viewer.querySelector(".shown");
  var cursor = viewer.querySelector(".cursor");
  function show(k) {
    k = Math.max(0, Math.min(data.frames.length - 1, k));
    slider.value = k;
    var column = k % data.columns, row = Math.floor(k / data.columns);
    var x0 = -column * data.tile[0], y0 = -row * data.tile[1];
    tile.style.backgroundPosition = x0 + "px " + y0 + "px";
    shown.textContent = data.captions[k];
    var e = data.extent, frame = data.frames[k];
    if (cursor && e) {
      var x = e.left + (frame - e.first) / (e.last - e.first) * (e.right - e.left);
      cursor.style.left = (100 * x).toFixed(3) + "%";
      cursor.style.top = (100 * e.top).toFixed(3) + "%";
      cursor.style.height = (100 * (e.bottom - e.top)).toFixed(3) + "%";
    }
    viewer.setAttribute("data-frame", frame);
  }
  slider.addEventListener("input", function () { show(parseInt(slider.value, 10)); });
  viewer.addEventListener("keydown", function (event) {
    if (event.target === slider) { return; }  // the slider steps itself
    var step = {ArrowRight: 1, ArrowLeft: -1}[event.key];
    if (step) { show(parseInt(slider.value, 10) + step); event.preventDefault(); }
  });
  show(parseInt(slider.value, 10));
}
var viewers = document.querySelectorAll(".viewer[data-steps]");
for (var v = 0; v < viewers.length; v++) { segconsistViewer(viewers[v]); }
"""


def _viewer(stretch: Stretch, curve: str | None) -> str:
    """The frame-by-frame review of a stretch: the curve with a cursor, a tile, a slider."""
    strip = stretch.strip
    if strip is None:
        figure = f'<figure class="curve">{curve}</figure>' if curve else ""
        if not stretch.stepped:
            figure += (
                '<p class="note">Not stepped through frame by frame: the review\'s strips '
                "were full (see the note at the top of the review list); its worst frames "
                "are below.</p>"
            )
        return figure
    data = {
        "frames": strip.frames,
        "captions": strip.captions,
        "columns": strip.columns,
        "tile": strip.tile,
        "extent": strip.extent,
    }
    image = base64.b64encode(strip.jpeg).decode("ascii")
    box = ""
    if curve:
        box = f'<div class="curvebox">{curve}<div class="cursor"></div></div>'
    drawn = [OBJECT]
    if any(m is not None for m in stretch.best.values()):  # some frame has a best segment
        drawn += [BEST, INTERSECTION]
    return (
        f'<div class="viewer" tabindex="0" id="viewer-{stretch.rank}" '
        f'data-steps="{_e(json.dumps(data))}">{box}'
        '<div class="step">'
        f'<div class="tile" role="img" aria-label="object {stretch.object}, one frame at a '
        f'time" style="background-image:url(\'data:image/jpeg;base64,{image}\')"></div>'
        f'<input type="range" min="0" max="{len(strip.frames) - 1}" value="{strip.start}" '
        'step="1" aria-label="frame of the stretch">'
        f'<div class="shown">{_e(strip.captions[strip.start])}</div>'
        f"{_legend(drawn)}"
        '<p class="note">Every frame of the stretch: drag the slider or use the arrow keys '
        "(the cursor on the curve follows).</p></div></div>"
    )


def _panel_words(kind: str, about: dict[str, Any]) -> tuple[str, list[str]]:
    """What one panel of a frame's crop shows, and the meanings its legend needs."""
    if kind == "best":
        if about.get("best_segment") is None:
            return "no segment overlaps the object", [OBJECT]
        iou = float(about.get("iou", 0.0))
        shown = f"{iou:.3f}" if 0 < iou < 0.01 else f"{iou:.2f}"
        return f"best segment {about['best_segment']}, IoU {shown}", [OBJECT, BEST, INTERSECTION]
    count = int(about.get("n_segments", 0))
    largest = about.get("largest_segment")
    words = plural(count, "overlapping segment")
    meanings = [OBJECT]
    if count - (largest is not None):
        meanings.append(OTHER)
    if largest is not None:
        words += f" (segment {largest} large and background-like)"
        meanings.append(BACKGROUND_SEGMENT)
    return words, meanings


def _frame_figure(pictures: _Pictures, stretch: Stretch, crop: Crop) -> str:
    """One frame of a stretch: its panels side by side, one caption, one legend."""
    images, words, meanings = [], [], []
    for kind, about in crop.panels.items():
        said, needed = _panel_words(kind, about)
        words.append(said)
        meanings += [m for m in needed if m not in meanings]
        alt = f"object {stretch.object}, frame {crop.frame}: {said}"
        images.append(pictures(about["file"], alt))
    if crop.no_video:
        words.append("no video frame")
    return (
        f'<figure class="frame" data-frame="{crop.frame}"><div class="panels">'
        + "".join(images)
        + f"</div><figcaption>frame {crop.frame}: {_e('; '.join(words))}</figcaption>"
        + _legend(meanings)
        + "</figure>"
    )


class _Curves:
    """Each object's curve image, read and encoded once however often the page shows it."""

    def __init__(self, pictures: _Pictures, figures: dict[int, str]):
        self.pictures = pictures
        self.figures = figures
        self.encoded: dict[int, str] = {}

    def __call__(self, obj: int) -> str | None:
        if obj not in self.figures:
            return None
        if obj not in self.encoded:
            self.encoded[obj] = self.pictures(self.figures[obj], f"object {obj}")
        return self.encoded[obj]


def _article(stretch: Stretch, pictures: _Pictures, curves: _Curves) -> str:
    """One stretch of the review list in full: words, curve and strip, crops."""
    s = stretch
    parts = [
        f'<article id="stretch-{s.rank}" data-kind="{_e(s.kind)}">',
        f"<h3>{s.rank}. Object {s.object}: frames {s.first_frame}–{s.last_frame} "
        f"({plural(s.n_frames, 'frame')}), {_e(s.kind)}</h3>",
        f"<p>Mean consistency {s.mean_consistency:.2f}, lowest {s.min_consistency:.2f}; "
        f"{_e(_stretch_story(s.rows))}.</p>",
    ]
    found = _patterns(s.rows)
    if found:
        parts.append('<ul class="why">' + "".join(f"<li>{t}</li>" for t in found) + "</ul>")
    parts.append(_viewer(s, curves(s.object)))
    parts.append('<div class="crops">')
    crops = sorted(s.crops, key=lambda c: c.frame)
    parts += [_frame_figure(pictures, s, crop) for crop in crops]
    parts.append("</div></article>")
    return "\n".join(parts)


def render_article(
    stretch: Stretch, *, figures: dict[int, str], folder: Path, encoded: dict[str, str]
) -> str:
    """One stretch of the review list in full, as :func:`render_html` places it: rendered
    as soon as its strip, crops and curve are drawn, while the rest is still being drawn.

    Parameters
    ----------
    stretch : Stretch
        With its strip and crops.
    figures, folder, encoded : dict, Path, dict
        As for :func:`render_html`: each object's curve file, where the files are, and the
        base64 of the pictures drawn.

    Returns
    -------
    str
        The article's HTML.
    """
    pictures = _Pictures(folder, encoded)
    return _article(stretch, pictures, _Curves(pictures, figures))


#: The longest list of stretches the page shows as a table (all of them are in review.csv).
_TABLE_LIMIT = 500


def _more_table(listed: Any, kind: str, shown: set[int], noun: str) -> str:
    """The stretches of ``kind`` not shown in full, as a table in a fold."""
    ranks = [k + 1 for k, each in enumerate(listed["kind"].tolist()) if each == kind]
    rest = [rank for rank in ranks if rank not in shown]
    if not rest:
        return ""
    capped = ""
    if len(rest) > _TABLE_LIMIT:
        capped = f" (the first {_TABLE_LIMIT} shown; all in review.csv)"
    many = f"more {noun}es"  # every noun here is a kind of stretch
    return (
        f"<details><summary>{plural(len(rest), 'more ' + noun, many)}"
        f"{capped}</summary>{_stretch_table(listed, rest[:_TABLE_LIMIT])}</details>"
    )


#: How the page names each kind of stretch (singular), and what it means.
_KINDS = {
    CRITICAL: ("critical stretch", ""),
    "over-segmented": (
        "over-segmented stretch",
        "good stretches in which the best union of segments lies well above the best segment: "
        "B cuts the object into pieces and the weak test repairs it",
    ),
    "spill-over": (
        "spill-over stretch",
        "long runs of good frames with the best segment near 0.5 and unions adding nothing: one "
        "segment covers the object but reaches well past it",
    ),
}


def _kind_counts(listed: Any) -> dict[str, int]:
    counts = listed["kind"].value_counts()
    return {kind: int(counts.get(kind, 0)) for kind in _KINDS}


def _head(info: dict[str, Any]) -> list[str]:
    title = _e(info.get("title", "segconsist report"))
    return [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{title}</title>",
        f"<style>{_STYLE}</style></head>",
        '<body data-images="pending">',
        f"<h1>{title}</h1>",
        f'<p class="sub">A: <code>{_e(info.get("a"))}</code> &nbsp;·&nbsp; B: '
        f"<code>{_e(info.get('b'))}</code> &nbsp;·&nbsp; frames {_e(info.get('first_frame'))}–"
        f"{_e(info.get('last_frame'))} &nbsp;·&nbsp; segconsist {_e(info.get('version'))}</p>",
    ]


def _summary(analysis: Any, info: dict[str, Any], listed: Any, test: str) -> list[str]:
    summary, table = analysis.summary, analysis.table
    objects = [obj for obj in summary.index if not isinstance(obj, str)]
    n_steps = summary.attrs.get("n_steps", int(len(table)))
    good = summary.loc["total"]["good"]
    good_text = f"{100.0 * good / n_steps:.1f} %" if n_steps else "–"
    keys = [
        (_e(info.get("n_frames")), "frames compared"),
        (len(objects), "object in A" if len(objects) == 1 else "objects in A"),
        (_e(n_steps), "potential tracking step" if n_steps == 1 else "potential tracking steps"),
        (good_text, "good (A)"),
    ]
    for kind, count in _kind_counts(listed).items():
        if count or kind == CRITICAL:
            noun = _KINDS[kind][0]
            keys.append((count, noun if count == 1 else noun + "es"))
    parts = ['<h2 id="summary">Summary</h2>', '<ul class="keys">']
    parts += [f"<li><b>{value}</b>{words}</li>" for value, words in keys]
    parts += [
        "</ul>",
        f"<p>A step (a frame of an object) is good when {test}. Every other step belongs to a "
        "critical stretch, listed below longest first.</p>",
    ]
    only_a, only_b = info.get("only_a", []), info.get("only_b", [])
    if only_a or only_b:
        parts.append(
            f'<p class="note">Skipped: {plural(len(only_a), "frame")} only in A, '
            f"{len(only_b)} only in B (see the end of the report).</p>"
        )
    parts.append(_category_table(summary))
    return parts


def _review_intro(info: dict[str, Any]) -> str:
    """What the review list holds and how its pictures are drawn, in the data's terms."""
    over = "over the video frame" if info.get("options", {}).get("video") else "on grey"
    colours = ", ".join(
        f'{words} in <span style="color:{_hex(SWATCHES[m])}">{name}</span>'
        for m, words, name in (
            (OBJECT, "A's object", "green"),
            (BEST, "its best segment of B", "red"),
            (INTERSECTION, "their intersection", "blue"),
        )
    )
    return (
        "<p>The critical stretches: runs of consecutive frames in which an object is present "
        f"but not in a good stretch, longest first. Crops ({over}): {colours}, outlines over "
        "the fills; where two or more segments overlap the object, a second panel shows each "
        "of them (a segment many times the object's size as background-like). Curves: the best "
        "segment (solid black), the unions of segments where they rise above it, the union of "
        "the best two in the lower panel; green shading marks good stretches.</p>"
    )


def _unstepped(stretches: Sequence[Stretch], info: dict[str, Any]) -> str:
    """The note naming the stretches shown without a frame-by-frame strip, and why."""
    ranks = [s.rank for s in stretches if not s.stepped]
    if not ranks:
        return ""
    limit = info.get("strip_frames")
    held = f"at most {plural(int(limit), 'frame')}" if limit is not None else "a limited number"
    listed = ", ".join(str(rank) for rank in ranks)
    one = len(ranks) == 1
    return (
        f'<p class="note">The frame-by-frame review holds {held} in all '
        "(<code>strip_frames</code>): in the order of this page, a stretch is stepped "
        "through when its frames fit in what is left. "
        f"{plural(len(ranks), 'stretch', 'stretches')} shown below (ranked {listed}) "
        f"{'has its' if one else 'have their'} curve and worst frames only.</p>"
    )


def _nothing_critical(objects: Sequence[Any], listed: Any, test: str) -> str:
    """The sentence for a review list without critical stretches: the test, and what else."""
    if not objects:
        return "<p>A has no objects in these frames: there is nothing to review.</p>"
    counts = _kind_counts(listed)
    others = [
        plural(count, _KINDS[kind][0], _KINDS[kind][0] + "es")
        for kind, count in counts.items()
        if kind != CRITICAL and count
    ]
    seen = (
        f"; but B shows {' and '.join(others)} (below)"
        if others
        else "; no over-segmentation or spill-over was seen either"
    )
    return f"<p>No critical stretches: every step is good ({test}){seen}.</p>"


def _review(
    listed: Any,
    stretches: Sequence[Stretch],
    pictures: _Pictures,
    curves: _Curves,
    objects: Sequence[Any],
    test: str,
    info: dict[str, Any],
    articles: dict[int, str],
) -> list[str]:
    shown = {s.rank for s in stretches}

    def article(s: Stretch) -> str:
        done = articles.get(s.rank)
        return done if done is not None else _article(s, pictures, curves)

    parts = ['<h2 id="review">Review list</h2>', _review_intro(info)]
    parts.append(_unstepped(stretches, info))
    if not _kind_counts(listed)[CRITICAL]:
        parts.append(_nothing_critical(objects, listed, test))
    parts += [article(s) for s in stretches if s.kind == CRITICAL]
    parts.append(_more_table(listed, CRITICAL, shown, "critical stretch"))
    for kind, (noun, meaning) in _KINDS.items():
        if kind == CRITICAL or kind not in set(listed["kind"].tolist()):
            continue
        heading = noun[0].upper() + noun[1:] + "es"
        meaning = meaning[0].upper() + meaning[1:]
        parts.append(f'<h3 id="{_e(kind)}">{_e(heading)}</h3><p>{_e(meaning)}.</p>')
        parts += [article(s) for s in stretches if s.kind == kind]
        parts.append(_more_table(listed, kind, shown, noun))
    return parts


def _objects(
    summary: Any, figures: dict[int, str], stretches: Sequence[Stretch], curves: _Curves
) -> list[str]:
    objects = [obj for obj in summary.index if not isinstance(obj, str)]
    curve_at: dict[int, int] = {}  # an object's curve is linked to its first stretch shown
    for s in sorted(stretches, key=lambda s: s.rank):
        curve_at.setdefault(s.object, s.rank)
    anchors = {obj: f"stretch-{rank}" for obj, rank in curve_at.items()}
    for obj in figures:
        anchors.setdefault(obj, f"object-{obj}")
    parts = [
        '<h2 id="objects">Objects</h2>',
        "<p>The paper's Table 1 per object: first and last frame, why its track "
        "ended, its potential tracking steps and their categories.</p>",
        f"<details open><summary>Table 1, {plural(len(objects), 'object')}</summary>"
        f"{_object_table(summary, anchors)}</details>",
    ]
    rest = [obj for obj in sorted(figures) if obj not in curve_at]
    if rest:
        heading = (
            f"Curves of the {plural(len(rest), 'other object')}"
            if curve_at
            else f"Curves of the {plural(len(rest), 'object')}"
        )
        parts.append(f"<details><summary>{heading}</summary>")
        parts += [f'<figure class="curve" id="object-{obj}">{curves(obj)}</figure>' for obj in rest]
        parts.append("</details>")
    return parts


def _about_run(info: dict[str, Any]) -> list[str]:
    parts = ['<h2 id="run">About this run</h2>']
    parts += [f"<p>{_e(note)}</p>" for note in info.get("notes", [])]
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
    no_video = info.get("no_video", [])
    if no_video:
        shown = ", ".join(str(n) for n in no_video[:200])
        parts.append(
            f'<p class="note">No video frame for {plural(len(no_video), "frame")} drawn '
            f"(drawn on grey): {shown}{', …' if len(no_video) > 200 else ''}</p>"
        )
    for side in ("A", "B"):
        numbers = info.get(f"only_{side.lower()}", [])
        if numbers:
            shown = ", ".join(str(n) for n in numbers[:200])
            more = f", … ({len(numbers)} in all)" if len(numbers) > 200 else ""
            parts.append(f'<p class="note">Frames only in {side}, skipped: {shown}{more}</p>')
    parts.append(
        '<p class="note">Files next to this report: table.parquet and table.csv (one row per '
        "frame and object), summary.csv (Table 1), review.csv (every stretch listed, ranked "
        "as here, with its kind), figures/ and crops/ (the PNGs above).</p>"
    )
    return parts


def render_html(
    *,
    analysis: Any,
    info: dict[str, Any],
    figures: dict[int, str],
    folder: Path,
    threshold: float,
    min_frames: int,
    stretches: Sequence[Stretch] = (),
    listed: Any = None,
    sections: Sequence[str] = (),
    encoded: dict[str, str] | None = None,
    articles: dict[int, str] | None = None,
) -> str:
    """The report as one HTML document (figures read from ``folder`` and embedded).

    Parameters
    ----------
    analysis, info : object, dict
        As for :func:`segconsist.report.write_outputs`.
    figures : dict
        Object -> its curve's PNG, relative to ``folder``.
    folder : Path
        Where the figures and crops are.
    threshold, min_frames : float, int
        The good-stretch test.
    stretches : sequence of Stretch
        The stretches shown in full, with their crops and strips.
    listed : pandas.DataFrame, optional
        Every stretch of the review list with its ``kind``, as ``review.csv`` (default: the
        critical stretches of ``analysis.review``).
    sections : sequence of str
        More HTML, inserted after the summary (e.g. a calibration section).
    encoded : dict, optional
        PNG file (relative to ``folder``) -> its base64 text, for the pictures encoded as
        they were drawn; the others are read from ``folder``.
    articles : dict, optional
        Rank -> the stretch's article, rendered already (:func:`render_article`); the
        others are rendered here.

    Returns
    -------
    str
        The page.

    Examples
    --------
    >>> render_html(analysis=a, info={}, figures={}, folder=out, threshold=0.33, min_frames=5)
    ... # doctest: +SKIP
    """
    if listed is None:
        listed = analysis.review.assign(kind=CRITICAL)
    summary = analysis.summary
    objects = [obj for obj in summary.index if not isinstance(obj, str)]
    pictures = _Pictures(folder, encoded)
    curves = _Curves(pictures, figures)
    test = (
        f"the object's best-matching segment has a consistency (IoU) above {threshold:g} in at "
        f"least {plural(min_frames, 'consecutive frame')}"
    )
    parts = _head(info) + _summary(analysis, info, listed, test)
    parts += list(sections)
    parts += _review(listed, stretches, pictures, curves, objects, test, info, articles or {})
    parts += _objects(summary, figures, stretches, curves)
    parts += _about_run(info)
    parts.append(f"<script>{VIEWER_SCRIPT}{STATUS_SCRIPT}</script>")
    parts.append("</body></html>")
    return "\n".join(part for part in parts if part) + "\n"
