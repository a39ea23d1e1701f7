"""The report as a person reads it, in headless Chromium: every legend and note at least 11 px,
no colour with two meanings among the legends' swatches, each frame's crop once per stretch,
and the slider's cursor clear of the axis at the first frame (issue 23)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")
pytest.importorskip("PIL")

from scenes import split_object  # noqa: E402
from segconsist import cli  # noqa: E402

BROWSER = next(
    (shutil.which(name) for name in ("chromium", "chromium-browser") if shutil.which(name)), None
)
pytestmark = [
    pytest.mark.skipif(BROWSER is None, reason="needs Chromium: apt-get install chromium"),
]

# Run after the page's own script: measure what a reader sees and note it in the DOM.
_MEASURE = """
<script>
window.addEventListener("load", function () {
  var small = [];
  document.querySelectorAll(".legend li, .note, figcaption, .shown").forEach(function (e) {
    var size = parseFloat(getComputedStyle(e).fontSize);
    if (size < 11) { small.push(e.className + " " + size + ": " + e.textContent.slice(0, 40)); }
  });
  var swatches = [];
  document.querySelectorAll(".legend li").forEach(function (li) {
    var swatch = li.querySelector(".swatch");
    swatches.push([getComputedStyle(swatch).backgroundColor, li.textContent.trim()]);
  });
  var frames = [];
  document.querySelectorAll("article").forEach(function (article) {
    var shown = [];
    article.querySelectorAll("figure.frame").forEach(function (f) {
      shown.push(f.getAttribute("data-frame"));
    });
    frames.push(shown);
  });
  var viewer = document.querySelector(".viewer[data-steps]");
  var slider = viewer.querySelector("input[type=range]");
  var extent = JSON.parse(viewer.getAttribute("data-steps")).extent;
  var box = viewer.querySelector(".curvebox").getBoundingClientRect();
  function clearance(position) {  // pixels between the cursor and the nearer side of the axes
    slider.value = String(position);
    slider.dispatchEvent(new Event("input", {bubbles: true}));
    var cursor = viewer.querySelector(".cursor").getBoundingClientRect();
    return Math.min(cursor.left - (box.left + extent.left * box.width),
                    box.left + extent.right * box.width - cursor.right);
  }
  var seen = {small: small, swatches: swatches, frames: frames,
              cursor: [clearance(0), clearance(parseInt(slider.max, 10))]};
  document.body.setAttribute("data-seen", JSON.stringify(seen));
});
</script>
"""


def scene(folder: Path):
    """:func:`scenes.split_object` with object 2 lost in frames 0-3 (a critical stretch at the
    object's first frame) and the rest of B one stationary segment, many times an object."""
    a, b = split_object(background_b=4, lost=range(4))
    np.save(folder / "a.npy", a)
    np.save(folder / "b.npy", b)


@pytest.mark.slow
def test_legends_are_legible_colours_unambiguous_and_frames_shown_once(tmp_path):
    scene(tmp_path)
    out = tmp_path / "out"
    args = ["compare", str(tmp_path / "a.npy"), str(tmp_path / "b.npy"), "--out", str(out)]
    assert cli.main([*args, "--quiet"]) == 0
    html = (out / "report.html").read_text()
    assert 'data-kind="critical"' in html and 'data-kind="over-segmented"' in html
    page = out / "measured.html"
    page.write_text(html.replace("</body>", _MEASURE + "</body>"))
    command = [
        BROWSER,
        "--headless=new",
        "--disable-gpu",
        "--no-sandbox",
        "--no-first-run",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--virtual-time-budget=10000",
        "--window-size=1280,2000",
        "--dump-dom",
        page.resolve().as_uri(),
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    match = re.search(r'data-seen="([^"]*)"', done.stdout)
    assert match, done.stdout[:1000]
    seen = json.loads(match.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert seen["small"] == []
    meaning_of: dict[str, set[str]] = {}
    colour_of: dict[str, set[str]] = {}
    for colour, meaning in seen["swatches"]:
        meaning_of.setdefault(colour, set()).add(meaning)
        colour_of.setdefault(meaning, set()).add(colour)
    assert len(meaning_of) >= 4  # object, best segment, intersection, others, background-like
    assert all(len(m) == 1 for m in meaning_of.values()), meaning_of
    assert all(len(c) == 1 for c in colour_of.values()), colour_of
    assert all(len(frames) == len(set(frames)) for frames in seen["frames"]), seen["frames"]
    assert any(frames for frames in seen["frames"])
    # at the first and the last frame of the stretch the cursor stays clear of the axes' frame
    assert min(seen["cursor"]) >= 2, seen["cursor"]
