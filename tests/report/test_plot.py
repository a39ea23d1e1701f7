"""The figures render off-screen to real PNG files of the documented pixel size."""

from __future__ import annotations

import io

import numpy as np
import pytest

pytest.importorskip("pandas")
matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

import matplotlib.image  # noqa: E402

from segconsist.analysis import consistency  # noqa: E402
from segconsist.plot import plot_overlay, plot_series  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def read_png(path):
    with open(path, "rb") as handle:
        assert handle.read(8) == PNG_SIGNATURE
    return matplotlib.image.imread(path)


@pytest.fixture(scope="module")
def scene():
    """30 frames of 40 x 60: object 5 drives right; B covers it with a margin, split in two
    segments in odd frames; object 5 is absent in frames 12-14; object 8 stands still."""
    n = 30
    a = np.zeros((n, 40, 60), np.uint16)
    b = np.ones((n, 40, 60), np.uint16)  # 1: the stationary background segment
    b[:, :3] = 0
    for t in range(n):
        x = 5 + t
        if not 12 <= t <= 14:
            a[t, 15:25, x : x + 12] = 5
        b[t, 13:27, x - 2 : x + 14] = 2
        if t % 2:
            b[t, 13:27, x + 6 : x + 14] = 3
        a[t, 30:36, 40:50] = 8
    image = np.linspace(0, 255, 40 * 60).reshape(40, 60)
    return image, a, b, consistency(a, b)


def test_plot_series_png(scene, tmp_path):
    _, _, _, c = scene
    path = tmp_path / "series.png"
    fig = plot_series(c, 5, path=path)
    pixels = read_png(path)
    assert pixels.shape[:2] == (420, 800)
    ax = fig.axes[0]
    # one curve (best segment) with a gap where the object is absent
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == "best segment"]
    y = line.get_ydata()
    assert np.isnan(y).sum() == 1 and np.count_nonzero(~np.isnan(y)) == 27
    assert ax.get_title() == "object 5"
    # the good stretches are shaded
    assert len(ax.patches) == len(c.good_stretches().query("object == 5"))


def test_plot_series_weak_curves_into_given_axes(scene, tmp_path):
    from matplotlib.figure import Figure

    _, _, _, c = scene
    fig = Figure(figsize=(5, 2), dpi=80)
    ax = fig.add_subplot()
    returned = plot_series(c, 5, weak=True, ax=ax, path=tmp_path / "weak.png")
    assert returned is fig
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    styles = {label: line.get_linestyle() for label, line in lines.items()}
    assert styles["best segment"] == "-" and styles["best two"] == "--"
    assert styles["best union of the k best"] == ":"
    assert styles["best union (exact)"] == "-."
    assert read_png(tmp_path / "weak.png").shape[:2] == (160, 400)
    # the unions are drawn only where they differ from the best segment
    best = np.asarray(lines["best segment"].get_ydata(), dtype=float)
    union = np.asarray(lines["best union (exact)"].get_ydata(), dtype=float)
    shown = ~np.isnan(union)
    assert shown.any() and (~shown & ~np.isnan(best)).any()
    assert (np.abs(union[shown] - best[shown]) > 0.01).all()


@pytest.mark.slow
def test_weak_figure_two_panels_and_a_reused_canvas(scene, tmp_path):
    from segconsist.plot import BEST_TWO_NOTE, CurveCanvas

    _, _, _, c = scene
    fig = plot_series(c, 5, weak=True, path=tmp_path / "fresh.png")
    main, lower = fig.axes[:2]
    assert {ln.get_label() for ln in lower.get_lines()} >= {"best two"}
    assert any(BEST_TWO_NOTE == " ".join(text.get_text().split()) for text in fig.texts)
    # the returned figure draws its curves anew (savefig skips animated artists)
    fig.savefig(tmp_path / "again.png", format="png", dpi=fig.dpi)
    again = read_png(tmp_path / "again.png")[..., :3]
    assert np.abs(again - read_png(tmp_path / "fresh.png")[..., :3]).mean() < 0.01
    # a canvas reused for another object first draws the same picture as a fresh one
    canvas = CurveCanvas(c)
    canvas.draw(8)
    canvas.save(tmp_path / "other.png")
    extent = canvas.draw(5)
    canvas.save(tmp_path / "reused.png")
    fresh, reused = read_png(tmp_path / "fresh.png"), read_png(tmp_path / "reused.png")
    assert fresh.shape[:2] == reused.shape[:2] == (420, 800)
    assert np.array_equal(fresh, reused)
    assert not np.array_equal(read_png(tmp_path / "other.png"), reused)
    # the extents place frame numbers on the image: the plot's edges are its x limits
    assert (extent["first"], extent["last"]) == main.get_xlim()
    assert 0 < extent["left"] < extent["right"] < 1 and 0 < extent["top"] < extent["bottom"] < 1


def test_plot_series_unknown_object(scene):
    with pytest.raises(KeyError):
        plot_series(scene[3], 99)


def test_plot_overlay_colours_and_size(scene, tmp_path):
    image, a, b, c = scene
    path = tmp_path / "overlay.png"
    fig = plot_overlay(image, a, b, 5, frame=4, path=path)
    pixels = read_png(path)[..., :3]
    assert pixels.shape[:2] == (440, 400)
    # frame 4: the best segment is 2 (it covers the object with a margin): IoU 120/224
    assert "segment 2, IoU 0.54" in fig.axes[0].get_title()
    # the image drawn is the crop: object rows 15-24 and columns 9-20, 16 px more, clipped
    drawn = fig.axes[0].get_images()[0].get_array()
    assert drawn.shape[:2] == (40, 37)
    red = (drawn[..., 0] > 0.5) & (drawn[..., 1] < 0.4) & (drawn[..., 2] < 0.4)
    blue = (drawn[..., 2] > 0.6) & (drawn[..., 0] < 0.4)
    assert blue.sum() == 120 and red.sum() == 224 - 120
    assert (pixels.std(axis=(0, 1)) > 0).all()


def test_plot_overlay_all_segments(scene, tmp_path):
    image, a, b, _ = scene
    path = tmp_path / "all.png"
    fig = plot_overlay(
        image[..., None].repeat(3, axis=2), a[5], b[5], 5, all_segments=True, margin=4, path=path
    )
    assert read_png(path).shape[:2] == (440, 400)
    assert "2 overlapping segments" in fig.axes[0].get_title()  # 2 and 3 split it
    assert fig.axes[0].get_images()[0].get_array().shape[:2] == (18, 20)


def test_plot_overlay_object_without_segment_and_errors(scene):
    _, a, b, _ = scene
    b = b.copy()
    b[:, 30:36, 40:50] = 0
    fig = plot_overlay(None, a, b, 8, frame=0)
    assert "no segment" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="not in this frame"):
        plot_overlay(None, a, b, 5, frame=13)
    with pytest.raises(ValueError, match="frame="):
        plot_overlay(None, a[0], b[0], 5, frame=0)
    with pytest.raises(ValueError, match="frame 30 is not in the stacks"):
        plot_overlay(None, a, b, 5, frame=30)
    with pytest.raises(ValueError, match="one number per frame"):
        plot_overlay(None, a, b, 5, frame=4, frame_numbers=[1, 2])


def test_plot_overlay_frame_is_a_frame_number(scene):
    image, a, b, _ = scene
    numbers = np.arange(100, 130)
    fig = plot_overlay(image, a, b, 5, frame=104, frame_numbers=numbers)
    assert fig.axes[0].get_title().startswith("frame 104, ")
    same = plot_overlay(image, a, b, 5, frame=4)
    assert np.array_equal(
        fig.axes[0].get_images()[0].get_array(), same.axes[0].get_images()[0].get_array()
    )
    with pytest.raises(ValueError, match="frame 4 is not in the stacks .*100–129"):
        plot_overlay(image, a, b, 5, frame=4, frame_numbers=numbers)
    with pytest.raises(ValueError, match="same 2-d shape"):
        plot_overlay(None, a, b, 5)
    with pytest.raises(ValueError, match="image has shape"):
        plot_overlay(np.zeros((3, 3)), a[0], b[0], 5)
    with pytest.raises(TypeError, match="margin"):
        plot_overlay(None, a[0], b[0], 5, margin=2.5)


def test_curve_png_is_the_canvas_exactly(scene, tmp_path):
    """The curves' own PNG writer: what Pillow reads back is the canvas' pixels, bit for bit;
    a picture that is not RGB is refused."""
    from PIL import Image

    from segconsist.plot import CurveCanvas, _png_bytes

    _, _, _, c = scene
    canvas = CurveCanvas(c)
    for obj in (5, 8):
        canvas.draw(obj)
        canvas.save(tmp_path / f"{obj}.png")
        shown = np.asarray(canvas.canvas.buffer_rgba())[..., :3]
        with Image.open(tmp_path / f"{obj}.png") as image:
            assert image.mode == "RGB"
            assert np.array_equal(np.asarray(image), shown)
    picture = np.random.default_rng(0).integers(0, 256, (3, 5, 3), dtype=np.uint8)
    with Image.open(io.BytesIO(_png_bytes(picture))) as image:
        assert np.array_equal(np.asarray(image), picture)
    with pytest.raises(ValueError, match=r"\(H, W, 3\), got shape \(3, 5\)"):
        _png_bytes(picture[..., 0])
