"""``report.html`` in a real browser: it renders, logs nothing, every figure decodes, not blank.

Runs Debian's ``chromium`` headless (``.ci/run`` installs it when missing). The report carries a
four-line inline script that writes into ``<body data-images>`` whether every image decoded
(``naturalWidth > 0``); ``--dump-dom`` shows that attribute, and ``--enable-logging=stderr``
prints every console message (errors, failed loads, uncaught exceptions) as a ``CONSOLE`` line.
A control page with a broken image and a console error checks that both checks can fail.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")
pytest.importorskip("tqdm")
PIL = pytest.importorskip("PIL")
from PIL import Image  # noqa: E402

from segconsist import cli, report  # noqa: E402

BROWSER = next(
    (shutil.which(name) for name in ("chromium", "chromium-browser") if shutil.which(name)), None
)
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        BROWSER is None,
        reason="browser tests need Chromium, and neither chromium nor chromium-browser is on "
        "PATH: apt-get install chromium (as .ci/run does)",
    ),
]


def chromium(tmp_path: Path, page: Path, *arguments: str) -> subprocess.CompletedProcess:
    profile = tmp_path / f"profile-{len(list(tmp_path.glob('profile-*')))}"
    command = [
        BROWSER,
        "--headless=new",
        "--disable-gpu",
        "--no-sandbox",
        "--no-first-run",
        "--disable-extensions",
        f"--user-data-dir={profile}",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=10000",
        *arguments,
        page.resolve().as_uri(),
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=180)


def console_lines(stderr: str):
    return [line for line in stderr.splitlines() if "CONSOLE" in line]


def image_status(dom: str) -> str:
    match = re.search(r'<body[^>]*data-images="([^"]*)"', dom)
    assert match, dom[:500]
    return match.group(1)


@pytest.fixture(scope="module")
def report_page(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("report")
    rng = np.random.default_rng(3)
    (folder / "a").mkdir()
    (folder / "b").mkdir()
    for k in range(14):
        a = np.zeros((40, 56), np.uint16)
        a[8:20, 4 + 2 * k : 16 + 2 * k] = 1
        a[24:34, 30:42] = 2
        b = np.ones((40, 56), np.uint16)
        b[6:22, 2 + 2 * k : 18 + 2 * k] = 7 + int(rng.integers(0, 2))
        if k % 3:
            b[14:22, 2 + 2 * k : 18 + 2 * k] = 9  # over-segmented
        Image.fromarray(a).save(folder / "a" / f"f{k:04d}.png")
        Image.fromarray(b).save(folder / "b" / f"f{k:04d}.png")
    out = folder / "out"
    status = cli.main(
        [
            "compare",
            str(folder / "a"),
            str(folder / "b"),
            "--out",
            str(out),
            "--quiet",
            "--review-crops",
            "3",
        ]
    )
    assert status == 0
    return out / "report.html"


def test_report_renders_every_figure_without_console_messages(tmp_path, report_page):
    html = report_page.read_text()
    n_images = html.count("<img ")
    assert n_images >= 4
    done = chromium(tmp_path, report_page, "--dump-dom")
    assert done.returncode == 0, done.stderr[-2000:]
    assert image_status(done.stdout) == f"ok {n_images} of {n_images}"
    assert console_lines(done.stderr) == []


def test_report_screenshot_is_not_blank(tmp_path, report_page):
    shot = tmp_path / "report.png"
    done = chromium(
        tmp_path,
        report_page,
        f"--screenshot={shot}",
        "--window-size=1280,2400",
        "--hide-scrollbars",
    )
    assert done.returncode == 0 and shot.is_file(), done.stderr[-2000:]
    pixels = np.asarray(Image.open(shot).convert("RGB")).astype(np.float64)
    assert pixels.shape[:2] == (2400, 1280)
    assert pixels.std() > 20  # text, tables and figures, not an empty page
    dark = (pixels.max(axis=2) < 80).mean()
    colourful = (pixels.max(axis=2) - pixels.min(axis=2) > 80).mean()
    assert dark > 0.002 and colourful > 0.002  # black text, and the coloured figures
    # the figures lie below the summary: the lower half of the page is not empty either
    assert pixels[1200:].std() > 10


# Run after the page's own script: move the first viewer's slider as a user would (set its value,
# fire "input"), then press the arrow key on the viewer, and note what the page showed each time.
_STEP_SCRIPT = """
<script>
window.addEventListener("load", function () {
  var viewer = document.querySelector(".viewer[data-steps]");
  var slider = viewer.querySelector("input[type=range]");
  var seen = [];
  function note() {
    seen.push([viewer.getAttribute("data-frame"),
               viewer.querySelector(".shown").textContent,
               viewer.querySelector(".cursor").style.left,
               viewer.querySelector(".tile").style.backgroundPosition].join("|"));
  }
  note();
  slider.value = String(parseInt(slider.max, 10));
  slider.dispatchEvent(new Event("input", {bubbles: true}));
  note();
  viewer.dispatchEvent(new KeyboardEvent("keydown", {key: "ArrowLeft", bubbles: true}));
  note();
  document.body.setAttribute("data-steps-seen", seen.join(";;"));
});
</script>
"""


def test_stepping_through_a_stretch_moves_the_frame_and_the_cursor(tmp_path, report_page):
    html = report_page.read_text()
    assert html.count('class="viewer"') >= 1 and "data:image/jpeg;base64," in html
    page = report_page.with_name("stepped.html")
    page.write_text(html.replace("</body>", _STEP_SCRIPT + "</body>"))
    done = chromium(tmp_path, page, "--dump-dom")
    assert done.returncode == 0, done.stderr[-2000:]
    assert console_lines(done.stderr) == []
    match = re.search(r'data-steps-seen="([^"]*)"', done.stdout)
    assert match, done.stdout[:1000]
    seen = [step.split("|") for step in match.group(1).split(";;")]
    assert len(seen) == 3
    (frame0, text0, left0, tile0), (frame1, text1, left1, tile1), (frame2, _, left2, _) = seen
    # the slider moved to the stretch's last frame: another frame, caption, cursor and tile
    assert frame1 != frame0 and text1.startswith(f"frame {frame1}:") and text0 != text1
    assert left0.endswith("%") and left1.endswith("%")
    assert float(left1[:-1]) > float(left0[:-1]) or int(frame1) < int(frame0)
    assert tile1 != tile0
    # the arrow key steps back one frame, and the cursor with it
    assert int(frame2) < int(frame1) and float(left2[:-1]) < float(left1[:-1])


def test_the_checks_catch_a_broken_page(tmp_path):
    page = tmp_path / "broken.html"
    page.write_text(
        '<!DOCTYPE html><html><body data-images="pending"><p>broken</p>'
        '<img src="data:image/png;base64,iVBORw0KGgoAAAAN"><img src="missing.png">'
        f'<script>console.error("something failed");{report.STATUS_SCRIPT}</script>'
        "</body></html>"
    )
    done = chromium(tmp_path, page, "--dump-dom")
    assert image_status(done.stdout) == "broken 2 of 2"
    assert any("something failed" in line for line in console_lines(done.stderr))
