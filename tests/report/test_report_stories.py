"""What the report says: patterns outside the critical stretches, words from the data, and
reused output folders (issue 23)."""

from __future__ import annotations

import re

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")
pytest.importorskip("PIL")

import segconsist  # noqa: E402
from scenes import split_object  # noqa: E402
from segconsist import ComparisonError, cli  # noqa: E402
from segconsist.plot import CurveCanvas  # noqa: E402


def split_scene(folder):
    """:func:`scenes.split_object` saved as .npy stacks."""
    a, b = split_object()
    folder.mkdir(parents=True, exist_ok=True)
    np.save(folder / "a.npy", a)
    np.save(folder / "b.npy", b)
    return folder / "a.npy", folder / "b.npy"


@pytest.fixture(scope="module")
def split_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("split")
    a, b = split_scene(folder)
    out = folder / "out"
    assert cli.main(["compare", str(a), str(b), "--out", str(out), "--quiet"]) == 0
    return a, b, out


@pytest.mark.slow
def test_the_over_segmentation_is_in_review_csv_with_its_kind_and_rank(split_run):
    _, _, out = split_run
    review = pd.read_csv(out / "review.csv")
    assert review["rank"].tolist() == list(range(1, len(review) + 1))  # from 1, as the page
    assert review["kind"].tolist() == ["over-segmented"]
    row = review.iloc[0]
    assert (row["object"], row["first_frame"], row["last_frame"]) == (1, 15, 24)
    assert row["mean_consistency"] == pytest.approx(0.45, abs=0.005)
    assert row["mean_best_union"] == pytest.approx(0.818, abs=0.005)
    # the columns review.csv always had keep their place; the new ones come after
    assert list(review.columns[:8]) == [
        "rank",
        "object",
        "first_frame",
        "last_frame",
        "n_frames",
        "mean_consistency",
        "min_consistency",
        "crop_frames",
    ]
    assert len(str(row["crop_frames"]).split()) == 2


def test_the_report_names_the_over_segmentation_and_the_threshold(split_run):
    _, _, out = split_run
    page = (out / "report.html").read_text()
    text = re.sub(r"<[^>]+>", "", page)
    assert "No critical stretches: every step is good" in text
    assert "above 0.33 in at least 5 consecutive frames" in text
    assert "but B shows 1 over-segmented stretch (below)" in text
    assert "agree everywhere" not in text
    assert "1over-segmented stretch" in text  # the summary's key: the count and the words
    article = re.search(
        r'<article id="stretch-1" data-kind="over-segmented">.*?</article>', page, re.S
    )
    assert article is not None
    body = article.group(0)
    assert "Object 1: frames 15–24 (10 frames), over-segmented" in body
    assert 'class="viewer"' in body and body.count('<figure class="frame"') == 2
    assert "The unions lie well above the best segment" in body


def test_the_command_says_what_else_was_seen(split_run, capsys):
    a, b, out = split_run
    assert cli.main(["compare", str(a), str(b), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "no critical stretches: every step is good (best segment above 0.33" in printed
    assert "1 over-segmented stretch outside the critical ones; object 1, frames 15–24" in (printed)


def test_words_come_from_the_data(split_run):
    _, _, out = split_run
    text = re.sub(r"<[^>]+>", "", (out / "report.html").read_text())
    assert "stationary" not in text  # nothing in this data is stationary
    assert not re.search(r"\b1 (critical stretches|frames|objects|steps)\b", text)
    # object 2 has no reviewed stretch: its curve is among the other objects' (and only it)
    assert "Curves of the 1 other object" in text


@pytest.mark.slow
def test_a_rerun_that_would_draw_less_is_refused_without_force(split_run, capsys):
    a, b, out = split_run
    before = (out / "report.html").read_bytes()
    with pytest.raises(ComparisonError, match="would lose.*--force"):
        segconsist.compare(a, b, out, figures=False, progress=False)
    assert (out / "report.html").read_bytes() == before  # untouched
    code = cli.main(["compare", str(a), str(b), "--out", str(out), "--review-crops", "0"])
    assert code != 0 and "review crops 40 (now 0)" in capsys.readouterr().err
    # a new title only relabels it: said, and written again
    c = segconsist.compare(a, b, out, title="renamed", progress=None)
    err = capsys.readouterr().err
    assert "its report drawn with other options (title)" in err
    assert "<title>renamed</title>" in (out / "report.html").read_text()
    # with force, the poorer report replaces it
    segconsist.compare(a, b, out, title="renamed", figures=False, force=True, progress=False)
    assert (
        not list(out.glob("crops/*.png")) and "over-segmented" in (out / "review.csv").read_text()
    )
    assert c.patterns["kind"].tolist() == ["over-segmented"]
    # and the richer one may come back without force
    segconsist.compare(a, b, out, title="renamed", progress=False)
    assert list(out.glob("crops/*.png"))


def test_the_curve_legend_names_only_the_curves_drawn(split_run):
    a, b, _ = split_run
    c = segconsist.consistency(np.load(a), np.load(b))
    canvas = CurveCanvas(c)

    def labels():
        return [t.get_text() for t in canvas._shown_legend.get_texts()]

    canvas.draw(2)  # one segment in every frame: no union rises above it
    assert labels() == ["threshold 0.33", "best segment"]
    canvas.draw(1)  # split in frames 15-24: the unions are drawn
    assert "best union, where higher" in labels()


def test_the_precision_recall_axes_fit_the_curves():
    from matplotlib.figure import Figure

    from segconsist.calibration import _fit_axes

    ax = Figure().subplots()
    ax.plot([0.1, 0.5, 0.9], [0.97, 0.9, 0.82])
    ax.axhline(0.8)  # the flags at random: its height counts, its width does not
    _fit_axes(ax)
    low, high = ax.get_ylim()
    assert 0.7 < low < 0.8 and 0.97 < high <= 1.02
    left, right = ax.get_xlim()
    assert 0.0 <= left < 0.1 and 0.9 < right <= 1.02
