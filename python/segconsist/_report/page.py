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
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["render_html", "STATUS_SCRIPT", "VIEWER_SCRIPT", "plural", "row_of"]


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
.cursor { position: absolute; width: 0; border-left: 2px solid #e67e00; pointer-events: none; }
.step { width: 192px; }
.tile { width: 192px; height: 144px; border: 1px solid #ccc; background-color: #808080;
        background-repeat: no-repeat; }
.step input { width: 192px; margin: 0.4em 0 0.2em; }
.shown { font-size: 0.85em; color: #333; min-height: 3.4em; }
.legend span { display: inline-block; width: 0.8em; height: 0.8em; margin: 0 0.25em 0 0.6em;
               border: 1px solid #555; vertical-align: -0.1em; }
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


def row_of(frame: Any, k: int) -> dict[str, Any]:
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
        s = row_of(review, k)
        out.append(
            f"<tr><td>{k + 1}</td><td>{_e(s['object'])}</td><td>{_e(s['first_frame'])}</td>"
            f"<td>{_e(s['last_frame'])}</td><td>{_e(s['n_frames'])}</td>"
            f"<td>{s['mean_consistency']:.2f}</td><td>{s['min_consistency']:.2f}</td></tr>"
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
            "segment far larger than it, typically the stationary one (the object stopped, "
            "or moves too little, far away, to leave it)."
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
            "one segment covers the object but spills past it into homogeneous background "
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


_LEGEND = (
    '<span style="background:#00cc00"></span>object (A)'
    '<span style="background:#e60000"></span>best segment (B)'
    '<span style="background:#004dff"></span>both'
)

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


def _viewer(obj: int, curve: str | None, strip: dict[str, Any] | None, k: int) -> str:
    """The frame-by-frame review of stretch ``k``: the curve with a cursor, a tile, a slider."""
    if strip is None:
        return f'<figure class="curve">{curve}</figure>' if curve else ""
    frames = strip["frames"]
    data = {
        "frames": frames,
        "captions": strip["captions"],
        "columns": strip["columns"],
        "tile": strip["tile"],
        "extent": strip.get("extent"),
    }
    start = int(strip["start"])
    image = base64.b64encode(strip["jpeg"]).decode("ascii")
    box = ""
    if curve:
        box = f'<div class="curvebox">{curve}<div class="cursor"></div></div>'
    return (
        f'<div class="viewer" tabindex="0" id="viewer-{k + 1}" '
        f'data-steps="{_e(json.dumps(data))}">{box}'
        '<div class="step">'
        f'<div class="tile" role="img" aria-label="object {obj}, one frame at a time" '
        f"style=\"background-image:url('data:image/jpeg;base64,{image}')\"></div>"
        f'<input type="range" min="0" max="{len(frames) - 1}" value="{start}" step="1" '
        f'aria-label="frame of the stretch">'
        f'<div class="shown">{_e(strip["captions"][start])}</div>'
        f'<div class="legend note">{_LEGEND}</div>'
        '<p class="note">Every frame of the stretch: drag the slider or use the arrow keys '
        "(the cursor on the curve follows).</p></div></div>"
    )


def _crop_caption(entry: dict[str, Any]) -> str:
    if entry["kind"] == "best":
        iou = entry.get("iou", 0.0)
        shown = f"{iou:.3f}" if 0 < iou < 0.01 else f"{iou:.2f}"
        what = (
            "no segment"
            if entry.get("best_segment") is None
            else f"best segment {entry['best_segment']}, IoU {shown}"
        )
    else:
        what = plural(int(entry.get("n_segments", 0)), "overlapping segment")
        if entry.get("largest_segment") is not None:
            what += f" ({entry['largest_segment']}, large and background-like, in ochre)"
    if entry.get("no_video"):
        what += "; no video frame"
    return what


def render_html(
    *,
    analysis: Any,
    info: dict[str, Any],
    figures: dict[int, str],
    crops: dict[int, list[dict[str, Any]]],
    folder: Path,
    threshold: float,
    min_frames: int,
    strips: dict[int, dict[str, Any]] | None = None,
    sections: Sequence[str] = (),
) -> str:
    """The report as one HTML document (figures read from ``folder`` and embedded).

    Parameters
    ----------
    analysis, info : object, dict
        As for :func:`segconsist.report.write_outputs`.
    figures : dict
        Object -> its curve's PNG, relative to ``folder``.
    crops : dict
        Review rank -> the crops drawn for that stretch (``frame``, ``kind``, ``file``, and
        what :func:`segconsist.report.overlay_crop` found).
    folder : Path
    threshold, min_frames : float, int
    strips : dict, optional
        Review rank -> the frame-by-frame review of that stretch: ``frames``, ``captions``,
        ``columns``, ``tile`` (width, height), ``jpeg`` (the tiles), ``start`` (the position
        shown first) and ``extent`` (the curve's axes, from :meth:`CurveCanvas.draw`).
    sections : sequence of str
        More HTML, inserted after the summary (e.g. a calibration section).
    """
    strips = strips or {}
    summary, review, table = analysis.summary, analysis.review, analysis.table
    objects = [obj for obj in summary.index if not isinstance(obj, str)]
    n_steps = summary.attrs.get("n_steps", int(len(table)))
    good = summary.loc["total"]["good"]
    good_text = f"{100.0 * good / n_steps:.1f} %" if n_steps else "–"
    only_a, only_b = info.get("only_a", []), info.get("only_b", [])

    # An object's curve is linked from the table to its longest reviewed stretch.
    curve_at: dict[int, int] = {}
    for k in sorted(crops):
        curve_at.setdefault(int(review["object"].iloc[k]), k)
    anchors = {obj: f"stretch-{k + 1}" for obj, k in curve_at.items()}
    for obj in figures:
        anchors.setdefault(obj, f"object-{obj}")
    curves: dict[int, str] = {}

    def curve_image(obj: int) -> str | None:
        if obj not in figures:
            return None
        if obj not in curves:
            curves[obj] = _image(folder, figures[obj], f"object {obj}")
        return curves[obj]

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
        f"<li><b>{len(objects)}</b>{'object' if len(objects) == 1 else 'objects'} in A</li>",
        f"<li><b>{_e(n_steps)}</b>potential tracking {'step' if n_steps == 1 else 'steps'}</li>",
        f"<li><b>{good_text}</b>good (A)</li>",
        f"<li><b>{len(review)}</b>critical {'stretch' if len(review) == 1 else 'stretches'}</li>",
        "</ul>",
        f"<p>A step (a frame of an object) is good when the object's best-matching segment has "
        f"a consistency (IoU) above {threshold:g} in at least {min_frames} consecutive frames. "
        f"Every other step belongs to a critical stretch, listed below longest first.</p>",
    ]
    if only_a or only_b:
        parts.append(
            f'<p class="note">Skipped: {plural(len(only_a), "frame")} only in A, '
            f"{len(only_b)} only in B (see the end of the report).</p>"
        )
    parts.append(_category_table(summary))
    parts.extend(sections)

    parts.append('<h2 id="review">Review list</h2>')
    video = info.get("options", {}).get("video")
    over = "over the video frame" if video else "on grey"
    parts.append(
        "<p>The critical stretches: runs of consecutive frames in which an object is present but "
        f"not in a good stretch, longest first. Crops ({over}): A's object in "
        '<span style="color:#0a0">green</span>, its best segment of B in '
        '<span style="color:#d00">red</span>, their intersection in '
        '<span style="color:#04f">blue</span>, outlines over the fills; beside it, every '
        "segment that overlaps the object, a large background-like one in ochre. Curves: the "
        "best segment (solid black); the unions of segments only where they rise above it; "
        "below, the union of the best two (which often includes the stationary segment, hence "
        "lower); green shading marks good stretches.</p>"
    )
    if not objects:
        parts.append("<p>A has no objects in these frames: there is nothing to review.</p>")
    elif not len(review):
        parts.append("<p>No critical stretches: the two segmentations agree everywhere.</p>")
    rows_by_object = {int(obj): rows for obj, rows in table.groupby("object", sort=False)}
    for k in sorted(crops):
        s = row_of(review, k)
        obj = int(s["object"])
        first, last = int(s["first_frame"]), int(s["last_frame"])
        rows = rows_by_object.get(obj, table.iloc[:0])
        rows = rows[(rows["frame"] >= first) & (rows["frame"] <= last)]
        parts.append(f'<article id="stretch-{k + 1}">')
        parts.append(
            f"<h3>{k + 1}. Object {obj}: frames {first}–{last} "
            f"({plural(int(s['n_frames']), 'frame')})</h3>"
        )
        parts.append(
            f"<p>Mean consistency {s['mean_consistency']:.2f}, lowest {s['min_consistency']:.2f}; "
            f"{_e(_stretch_story(rows))}.</p>"
        )
        found = _patterns(rows)
        if found:
            parts.append('<ul class="why">' + "".join(f"<li>{t}</li>" for t in found) + "</ul>")
        parts.append(_viewer(obj, curve_image(obj), strips.get(k), k))
        parts.append('<div class="crops">')
        for entry in crops[k]:
            what = _crop_caption(entry)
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
        more = len(review) - len(crops)
        parts.append(
            f"<details><summary>{more} more critical {'stretch' if more == 1 else 'stretches'}"
            f"{capped}</summary>"
        )
        parts.append(_stretch_table(review, len(crops), limit))
        parts.append("</details>")

    parts.append('<h2 id="objects">Objects</h2>')
    parts.append(
        "<p>The paper's Table 1 per object: first and last frame, why its track "
        "ended, its potential tracking steps and their categories.</p>"
    )
    parts.append(
        f"<details open><summary>Table 1, {plural(len(objects), 'object')}</summary>"
        f"{_object_table(summary, anchors)}</details>"
    )
    rest = [obj for obj in sorted(figures) if obj not in curve_at]
    if rest:
        parts.append(
            f"<details><summary>Curves of the {plural(len(rest), 'other object')}</summary>"
        )
        for obj in rest:
            parts.append(
                f'<figure class="curve" id="object-{obj}">'
                f"{_image(folder, figures[obj], f'object {obj}')}</figure>"
            )
        parts.append("</details>")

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
    no_video = info.get("no_video", [])
    if no_video:
        shown = ", ".join(str(n) for n in no_video[:200])
        parts.append(
            f'<p class="note">No video frame for {plural(len(no_video), "frame")} drawn '
            f"(drawn on grey): {shown}{', …' if len(no_video) > 200 else ''}</p>"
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
    parts.append(f"<script>{VIEWER_SCRIPT}{STATUS_SCRIPT}</script>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
