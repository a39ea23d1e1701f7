"""The report's crops and page: outlines over fills, legends, crops over the video, the
frame-by-frame review, plurals and explanations only where their pattern is found."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")
pytest.importorskip("PIL")
from PIL import Image  # noqa: E402

import segconsist  # noqa: E402
from segconsist import cli, report  # noqa: E402
from segconsist._report.crops import TILE  # noqa: E402

GREEN_OUTLINE = (0, 242, 0)
RED_OUTLINE = (255, 26, 26)


def colour_count(picture, colour):
    return int(np.all(picture == np.array(colour, np.uint8), axis=2).sum())


def test_a_segment_inside_the_object_still_shows_red_and_every_crop_has_a_legend():
    a = np.zeros((80, 80), np.uint16)
    a[10:30, 10:30] = 1
    b = np.ones((80, 80), np.uint16)  # 1: the large stationary segment, 15 times the object
    b[14:26, 14:26] = 2  # inside the object: the intersection is all of it
    picture, about = report.overlay_crop(a, b, 1, margin=4, width=112)
    assert about["best_segment"] == 2 and about["n_segments"] == 2
    scale = 112 // 28
    assert colour_count(picture, RED_OUTLINE) > 0  # the best segment's outline
    assert colour_count(picture, GREEN_OUTLINE) > 0
    crop_rows = 28 * scale
    assert picture.shape[0] > crop_rows  # the legend band below the crop
    band = picture[crop_rows:]
    assert (band == 255).all(axis=2).mean() > 0.5 and (band < 100).any()  # white, with text

    plain, _ = report.overlay_crop(a, b, 1, margin=4, width=112, legend=False)
    assert plain.shape[0] == crop_rows
    segments, about = report.overlay_crop(a, b, 1, margin=4, width=112, all_segments=True)
    assert about["largest_segment"] == 1  # the stationary segment, named in the legend
    small = b[:40, :40].copy()  # segment 1 is now 3.6 times the object: not background-like
    _, about = report.overlay_crop(a[:40, :40], small, 1, all_segments=True)
    assert about["largest_segment"] is None
    ochre = np.array([0.85, 0.72, 0.35])
    assert segments.shape[0] > crop_rows
    # the largest segment is painted in its own colour (ochre over grey)
    expected = (0.4 * 0.5 + 0.6 * ochre) * 255
    near = np.all(np.abs(segments[:crop_rows].astype(float) - expected) <= 1, axis=2)
    assert near.sum() > 0  # within 1 of it: Pillow's blend rounds down


def test_the_crop_is_drawn_over_the_video_frame():
    a = np.zeros((40, 40), np.uint16)
    a[10:30, 10:30] = 1
    b = np.zeros((40, 40), np.uint16)
    video = np.zeros((40, 40, 3), np.uint8)
    video[..., 2] = 200  # a blue frame
    picture, _ = report.overlay_crop(a, b, 1, margin=4, width=28, video=video, legend=False)
    # outside the object (no segment there): the darkened video frame, not grey
    corner = picture[0, 0]
    assert corner[2] > 150 and corner[0] < 30
    grey, _ = report.overlay_crop(a, b, 1, margin=4, width=28, legend=False)
    assert tuple(grey[0, 0]) == (128, 128, 128)
    with pytest.raises(ValueError, match="not in this frame"):
        report.overlay_crop(a, b, 7)


def scene(folder, n=14):
    """Object 1 drives right; B covers it in even frames only, else a segment inside it."""
    (folder / "a").mkdir(parents=True)
    (folder / "b").mkdir()
    (folder / "video").mkdir()
    for k in range(n):
        a = np.zeros((40, 56), np.uint16)
        a[8:20, 4 + 2 * k : 16 + 2 * k] = 1
        b = np.ones((40, 56), np.uint16)
        if k % 2:
            b[10:16, 6 + 2 * k : 12 + 2 * k] = 5
        else:
            b[6:22, 2 + 2 * k : 18 + 2 * k] = 7
        Image.fromarray(a).save(folder / "a" / f"gt{100 + k:04d}.png")
        Image.fromarray(b).save(folder / "b" / f"seg{100 + k:04d}.png")
        if k != 3:  # frame 103 has no video frame
            frame = np.zeros((40, 56, 3), np.uint8)
            frame[..., 2] = 40 + 10 * k
            suffix = ".jpg" if k % 3 else ".webp"
            Image.fromarray(frame).save(folder / "video" / f"in{100 + k:06d}{suffix}")
    return folder / "a", folder / "b", folder / "video"


@pytest.mark.slow
def test_compare_draws_over_the_video_and_steps_through_every_frame(tmp_path):
    a, b, video = scene(tmp_path)
    out = tmp_path / "out"
    c = segconsist.compare(
        a,
        b,
        out,
        video=video,
        threshold=0.9,
        review_crops=1,
        crops_per_stretch=2,
        progress=False,
    )
    assert len(c.review) >= 1
    page = (out / "report.html").read_text()
    assert "over the video frame" in page
    # the one critical stretch: every frame of it in the strip, in order, with its caption
    match = re.search(r'data-steps="([^"]*)"', page)
    steps = json.loads(match.group(1).replace("&quot;", '"').replace("&#x27;", "'"))
    first, last = int(c.review["first_frame"].iloc[0]), int(c.review["last_frame"].iloc[0])
    assert steps["frames"] == list(range(first, last + 1))
    assert len(steps["captions"]) == len(steps["frames"])
    assert all(t.startswith(f"frame {n}:") for n, t in zip(steps["frames"], steps["captions"]))
    assert any("no video frame" in t for t in steps["captions"]) == (first <= 103 <= last)
    extent = steps["extent"]
    assert extent["first"] < first and extent["last"] > last
    strip = re.search(r"data:image/jpeg;base64,([A-Za-z0-9+/=]+)", page).group(1)
    from io import BytesIO

    image = Image.open(BytesIO(base64.b64decode(strip)))
    columns = steps["columns"]
    rows = -(-len(steps["frames"]) // columns)
    assert image.size == (columns * TILE[0], rows * TILE[1])
    # the crops of the worst frames are drawn over the video (blue frames), not on grey
    crops = sorted((out / "crops").glob("*_best.png"))
    assert crops
    pixels = np.asarray(Image.open(crops[0]).convert("RGB"))
    assert (pixels[..., 2].astype(int) - pixels[..., 0] > 20).any()
    # the missing video frame is named in the report (it is in the stretch's strip)
    if first <= 103 <= last:
        assert "No video frame for 1 frame drawn" in page


@pytest.mark.slow
@pytest.mark.parametrize("review_crops", [2, 0])
def test_the_page_drawn_in_pieces_by_the_pool_is_the_one_drawn_here(
    tmp_path, monkeypatch, review_crops
):
    # The pool draws the review in pieces of a few frames, out of order, while this process
    # draws the curves (with no pieces, the workers draw them); the strips, crops and articles
    # are put together as they come back. Nothing of the page may depend on that: it must be
    # the page drawn in this process, in one pass.
    a, b, video = scene(tmp_path)
    options = dict(video=video, threshold=0.9, review_crops=review_crops, crops_per_stretch=3)
    c = segconsist.compare(a, b, tmp_path / "here", threads=1, progress=False, **options)
    monkeypatch.setattr(report, "POOL_MIN_CURVES", 1)
    monkeypatch.setattr(report, "POOL_MIN_TILES", 1)
    monkeypatch.setattr(report, "PIECE_FRAMES", 3)  # a stretch's strip spans several pieces
    c.settings.threads = 2
    c.report(tmp_path / "pool")

    def page(folder):
        text = (tmp_path / folder / "report.html").read_text()
        return re.sub(r"Started [^<]*finished [^<]*\.", "", text)

    if review_crops:
        assert "data-steps" in page("here") and "no video frame" in page("here")
    assert page("pool") == page("here")
    for picture in sorted((tmp_path / "here" / "crops").glob("*.png")):
        assert (tmp_path / "pool" / "crops" / picture.name).read_bytes() == picture.read_bytes()


def test_video_errors_name_the_folder_or_the_file(tmp_path):
    a, b, video = scene(tmp_path)
    with pytest.raises(segconsist.ComparisonError, match="no such folder"):
        segconsist.compare(a, b, video=tmp_path / "nowhere", progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(segconsist.ComparisonError, match="no numbered JPEG, PNG or WebP"):
        segconsist.compare(a, b, video=tmp_path / "empty", progress=False)
    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(video / "in000100.jpg")
    (video / "in000100.webp").unlink()
    with pytest.raises(segconsist.ComparisonError, match=r"in000100.jpg \(frame 100\): 10x10"):
        segconsist.compare(a, b, video=video, progress=False)
    Image.fromarray(np.zeros((40, 56, 3), np.uint8)).save(video / "other000101.png")
    with pytest.raises(segconsist.ComparisonError, match="both name frame 101"):
        segconsist.compare(a, b, video=video, progress=False)
    with pytest.raises(TypeError, match="video="):
        segconsist.compare(a, b, video=3, progress=False)


@pytest.mark.slow
def test_the_command_takes_video(tmp_path):
    a, b, video = scene(tmp_path)
    out = tmp_path / "out"
    argv = ["compare", str(a), str(b), "--out", str(out), "--quiet", "--video", str(video)]
    assert cli.main(argv + ["--review-crops", "1"]) == 0
    manifest = json.loads((out / "segconsist-run.json").read_text())
    assert "--video" in json.dumps(manifest)
    assert "over the video frame" in (out / "report.html").read_text()


@pytest.mark.slow
def test_plurals_and_explanations_only_where_found(tmp_path):
    a, b, _ = scene(tmp_path)
    out = tmp_path / "out"
    c = segconsist.compare(a, b, out, threshold=0.9, review_crops=5, progress=False)
    page = (out / "report.html").read_text()
    assert not re.search(r"\b1 (frames|stretches|objects|steps)\b", page)
    # the count of critical stretches is said with the right number, whichever it is
    n = len(c.review)
    assert n > 0, "the scene at threshold 0.9 must have critical stretches to count"
    noun = "critical stretch" if n == 1 else "critical stretches"
    assert re.search(rf"\b{n} {noun}\b|<b>{n}</b>\s*{noun}\b", page), (n, noun)
    assert "Reading the curves" not in page  # no generic text: each explanation at its stretch
    zero = (c.table["max_consistency"] == 0).any()
    assert ("<b>Zero</b>" in page) == bool(zero)
    # in odd frames the best segment lies inside the object (IoU 0.25), in even ones it
    # covers it with a margin: no frame is near zero, so that explanation is left out
    assert "<b>Near zero</b>" not in page


def test_render_html_takes_extra_sections(tmp_path):
    a, b, _ = scene(tmp_path)
    c = segconsist.compare(a, b, progress=False, figures=False)
    out = tmp_path / "plain"
    c.report(out)
    analysis = type("Analysis", (), {})()
    analysis.summary, analysis.review, analysis.table = c.summary, c.review, c.table
    page = report.render_html(
        analysis=analysis,
        info={"title": "t"},
        figures={},
        folder=out,
        threshold=0.33,
        min_frames=5,
        sections=['<h2 id="calibration">Calibration</h2>'],
    )
    assert page.index('id="summary"') < page.index('id="calibration"') < page.index('id="review"')


@pytest.mark.slow
def test_progress_counts_the_writing_step(tmp_path):
    a, b, _ = scene(tmp_path)
    calls = []
    segconsist.compare(
        a,
        b,
        tmp_path / "out",
        threshold=0.9,
        review_crops=1,
        progress=lambda d, t: calls.append((d, t)),
    )
    # the frames, then the figures, crops and files of the report, each up to its total
    totals = [t for _, t in calls]
    assert len(set(totals)) >= 2
    last_total = totals[-1]
    assert calls[-1] == (last_total, last_total) and last_total > 5


def test_the_strips_hold_strip_frames_in_the_pages_order():
    """Stretches of 6, 5, 3 and 2 frames within 9: the first fits, the second not, the third
    and the fourth (after it) neither and yes: each takes its strip while its frames fit."""
    lengths = (6, 5, 3, 2)
    table, rows, first = [], [], 0
    for obj, length in enumerate(lengths, start=1):
        for frame in range(first, first + length):
            table.append(dict(object=obj, frame=frame, best_segment=2, max_consistency=0.1))
        rows.append(
            dict(
                object=obj,
                first_frame=first,
                last_frame=first + length - 1,
                n_frames=length,
                mean_consistency=0.1,
                min_consistency=0.1,
                mean_best_union=0.1,
                kind="critical",
            )
        )
        first += length
    planned = report._plan_stretches(
        pd.DataFrame(rows),
        pd.DataFrame(table),
        review_crops=10,
        crops_per_stretch=1,
        strip_frames=9,
    )
    assert [s.stepped for s in planned] == [True, False, True, False]
    assert [s.n_tiles for s in planned] == [6, 0, 3, 0]
    # every stretch shown in full keeps its worst frames
    assert all(len(s.crop_frames) == 1 for s in planned)


@pytest.mark.slow
def test_a_stretch_past_strip_frames_shows_its_curve_and_crops_and_the_page_says_why(tmp_path):
    a, b, _ = scene(tmp_path)
    out = tmp_path / "out"
    options = dict(threshold=0.9, review_crops=1, crops_per_stretch=2, progress=False)
    c = segconsist.compare(a, b, out, strip_frames=0, **options)
    assert len(c.review) >= 1
    page = (out / "report.html").read_text()
    assert "data-steps=" not in page  # no frame-by-frame strip
    assert "Not stepped through frame by frame" in page
    assert "holds at most 0 frames in all" in page and "(ranked 1)" in page
    assert page.count('<figure class="frame"') == 2  # the worst frames, still drawn
    # the command's flag, the same: a strip once the stretch fits
    argv = ["compare", str(a), str(b), "--out", str(tmp_path / "cli"), "--quiet"]
    argv += ["--threshold", "0.9", "--review-crops", "1", "--strip-frames", "1000"]
    assert cli.main(argv) == 0
    page = (tmp_path / "cli" / "report.html").read_text()
    assert "data-steps=" in page and "Not stepped through" not in page
