"""segconsist.calibration: the consistency flag scored against ground truth."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import segconsist
from segconsist import cli
from segconsist.calibration import (
    COLUMNS,
    average_precision,
    stretch_consistency,
)
from segconsist.report import render_section

pd = pytest.importorskip("pandas")

REPO = Path(__file__).resolve().parents[2]
HIGHWAY = REPO / "data" / "highway"


def square(stack, t, label, rows, cols):
    stack[t, rows[0] : rows[1], cols[0] : cols[1]] = label


def two_objects(n_frames=10):
    """Object 1 (rows 0-3) and object 2 (rows 6-9) of A, B's segments, and a perfect truth."""
    a = np.zeros((n_frames, 10, 12), np.int32)
    a[:, 0:4, 0:4] = 1
    a[:, 6:10, 6:10] = 2
    b = np.zeros_like(a)
    b[:, 0:4, 0:4] = 5
    b[:, 6:10, 6:10] = 6
    return a, b, a.copy()


def point(cal, column, threshold, min_frames):
    """The curve row of one operating point."""
    rows = cal.curves[
        (cal.curves["column"] == column)
        & (cal.curves["min_frames"] == min_frames)
        & np.isclose(cal.curves["threshold"], threshold)
    ]
    assert len(rows) == 1
    return rows.iloc[0]


# ------------------------------------------------------------------------------ by hand


def test_precision_and_recall_known_by_hand():
    # object 1: B misses it in frames 2, 3 (consistency 0) and A is wrong there too (A's square
    # moved off the truth): two failures the flag finds. Object 2: B misses it in frame 7 but A is
    # right: a false alarm. Frame 5 of object 1: A wrong, B agrees with A: a failure not flagged.
    a, b, truth = two_objects()
    truth[2:4] = 0
    truth[2:4, 0:4, 4:8] = 1  # A's object 1 in frames 2, 3 lies beside the truth: IoU 0
    truth[2:4, 6:10, 6:10] = 2
    b[2:4, 0:4, 0:4] = 0
    b[7, 6:10, 6:10] = 0
    truth[5, 0:4, 0:4] = 0
    truth[5, 0:4, 4:8] = 1
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(c, truth, a=a, match="id", min_frames=(1, 2))
    assert cal.n_scored == 20 and cal.n_failures == 3
    steps = cal.steps.set_index(["frame", "object"])
    assert steps.loc[(2, 1), "truth_iou"] == 0 and steps.loc[(0, 1), "truth_iou"] == 1
    assert set(steps.index[steps["failure"]]) == {(2, 1), (3, 1), (5, 1)}
    row = point(cal, "max_consistency", 0.33, 1)  # flags (2,1), (3,1), (7,2)
    assert (row.tp, row.fp, row.fn, row.tn) == (2, 1, 1, 16)
    assert row.precision == pytest.approx(2 / 3) and row.recall == pytest.approx(2 / 3)
    assert row.f1 == pytest.approx(2 / 3)
    # runs of 2: object 2's frames 8, 9 and 0..6 stay good; object 1's frames 4-9 too (frame 4
    # starts a run of 6). Same flags as for one frame here.
    row2 = point(cal, "max_consistency", 0.33, 2)
    assert (row2.tp, row2.fp, row2.fn, row2.tn) == (2, 1, 1, 16)
    # at 0.33 over 5 frames, runs of 2 are too short: object 1's frames 0, 1 and object 2's
    # frames 8, 9 are flagged as well, all false alarms
    paper = cal.paper["max_consistency"]
    assert (paper.tp, paper.fp, paper.fn, paper.tn) == (2, 5, 1, 12)
    # the review list under the best point counts the failures of each stretch
    review = cal.review_list(cal.paper["max_consistency"])
    by_stretch = {
        (r.object, r.first_frame): (r.n_failures, r.n_scored) for r in review.itertuples()
    }
    assert by_stretch[(1, 0)] == (2, 4) and by_stretch[(2, 7)] == (0, 3)


def test_no_failures():
    a, b, truth = two_objects()
    b[3:5] = 0  # B misses both objects: the flag fires, but A never fails
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(c, truth, a=a)
    assert cal.n_failures == 0 and cal.best is None
    curves = cal.curves
    assert curves["recall"].isna().all()
    flagged = curves["flagged"] > 0
    assert (curves.loc[flagged, "precision"] == 0).all()
    assert curves.loc[~flagged, "precision"].isna().all()
    assert cal.summary["average_precision"].isna().all()
    assert cal.summary["best_f1"].isna().all()


def test_all_failures_objects_missing_from_the_truth():
    a, b, _ = two_objects()
    truth = np.zeros_like(a)  # the truth has none of A's objects: every step fails
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(c, truth, a=a)
    assert cal.n_failures == cal.n_scored == 20
    assert cal.steps["truth_object"].isna().all() and (cal.steps["truth_iou"] == 0).all()
    flagged = cal.curves["flagged"] > 0
    assert (cal.curves.loc[flagged, "precision"] == 1).all()
    np.testing.assert_array_equal(cal.curves["recall"], cal.curves["flagged"] / cal.n_scored)
    assert (cal.summary["average_precision"] == 1).all()
    # flagging everything (threshold 1: nothing is above it) is the best, with recall 1
    assert cal.best.f1 == 1 and cal.best.recall == 1
    assert len(cal.missed) == 0


def test_one_object_missing_from_the_truth():
    a, b, truth = two_objects()
    truth[truth == 2] = 0  # A's object 2 is a false object
    b[:, 6:10, 6:10] = 0  # and B has nothing there, so the flag fires on it
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(c, truth, a=a)
    assert cal.n_failures == 10
    row = point(cal, "max_consistency", 0.33, 5)
    assert (row.tp, row.fp, row.fn, row.tn) == (10, 0, 0, 10)
    assert cal.best.f1 == 1


def test_truth_objects_missing_from_a():
    a, b, truth = two_objects()
    truth[:, 0:3, 9:12] = 9  # a vehicle A never found: no step, so no change to the scores
    truth[4, 8:10, 6:10] = 0  # and only half of object 2 is truth in frame 4: IoU 0.5
    c = segconsist.consistency(a, b)
    with_extra = segconsist.calibrate(c, truth, a=a)
    truth_plain = truth.copy()
    truth_plain[truth_plain == 9] = 0
    plain = segconsist.calibrate(c, truth_plain, a=a)
    pd.testing.assert_frame_equal(with_extra.curves, plain.curves)
    assert with_extra.n_failures == 0  # IoU of object 2 in frame 4 is exactly 0.5
    assert sorted(with_extra.missed["frame"]) == list(range(10))
    assert set(with_extra.missed["truth_object"]) == {9}
    assert (with_extra.missed["best_iou"] == 0).all() and len(plain.missed) == 0


def test_match_by_id_or_by_best_iou():
    a, b, truth = two_objects()
    relabelled = np.where(truth == 1, 40, np.where(truth == 2, 41, 0)).astype(np.int32)
    c = segconsist.consistency(a, b)
    by_id = segconsist.calibrate(c, relabelled, a=a, match="id")
    by_best = segconsist.calibrate(c, relabelled, a=a, match="best")
    assert by_id.n_failures == 20 and by_best.n_failures == 0
    assert set(by_best.steps["truth_object"]) == {40, 41}


def test_truth_b_scores_the_best_segment():
    a, b, truth = two_objects()
    b[3, 0:4, 0:12] = 5  # B's segment spills over the road in frame 3: IoU 16/48 with the truth
    c = segconsist.consistency(a, b)
    only_a = segconsist.calibrate(c, truth, a=a)
    both = segconsist.calibrate(c, truth, a=a, b=b, truth_b=truth)
    assert only_a.n_failures == 0
    steps = both.steps.set_index(["frame", "object"])
    assert steps.loc[(3, 1), "truth_iou_b"] == pytest.approx(16 / 48)
    assert steps.loc[(3, 1), "best_segment"] == 5
    assert list(steps.index[steps["failure"]]) == [(3, 1)]
    # precomputed tables give the same
    fo_a = segconsist.overlap_frames(a, truth)
    fo_b = segconsist.overlap_frames(b, truth)
    same = segconsist.calibrate(c, fo_a, truth_b=fo_b)
    pd.testing.assert_frame_equal(same.steps, both.steps)
    pd.testing.assert_frame_equal(same.curves, both.curves)


def test_ignored_truth_pixels_and_unscored_steps():
    a, b, truth = two_objects()
    truth = truth.astype(np.uint8)
    truth[:, 6:10, 6:10] = 170  # object 2 lies wholly on ignored truth: not scored
    truth[:, 0:4, 0:2] = 170  # half of object 1 ignored: its IoU is still 1
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(c, truth, a=a, ignore_truth=170)
    scored = cal.steps.set_index("object")["scored"]
    assert not scored.loc[2].any() and scored.loc[1].all()
    assert (cal.steps.loc[cal.steps["scored"], "truth_iou"] == 1).all()
    assert cal.steps.loc[~cal.steps["scored"], "truth_iou"].isna().all()
    assert cal.n_scored == 10


def test_truth_foreground_cut_into_components():
    a, b, truth = two_objects()
    cdnet = np.where(truth > 0, 255, 0).astype(np.uint8)
    cdnet[:, 0, 11] = 255  # a one-pixel blob, dropped by truth_min_size
    cdnet[:, 5, :] = 85
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(
        c, cdnet, a=a, truth_foreground=255, ignore_truth=(85, 170), truth_min_size=5
    )
    assert cal.n_failures == 0 and len(cal.missed) == 0
    assert (cal.steps["truth_iou"] == 1).all()
    with pytest.raises(ValueError, match="match='best'"):
        segconsist.calibrate(c, cdnet, a=a, truth_foreground=255, match="id")


# ------------------------------------------------------------------------------ the flag score


def random_consistency(seed, n_frames=40):
    rng = np.random.default_rng(seed)
    a = np.zeros((n_frames, 16, 16), np.int32)
    b = rng.integers(0, 6, size=a.shape).astype(np.int32)
    truth = np.zeros_like(a)
    for obj, (r, cc) in enumerate([(0, 0), (0, 8), (8, 0), (8, 8)], start=1):
        present = rng.random(n_frames) > 0.15  # gaps break the runs
        size = rng.integers(3, 8, size=n_frames)
        for t in np.flatnonzero(present):
            a[t, r : r + size[t], cc : cc + size[t]] = obj
            s = rng.integers(2, 8)
            truth[t, r : r + s, cc : cc + s] = obj
        block = rng.random(n_frames) < 0.5  # B agrees with A in about half the frames
        for t in np.flatnonzero(block & present):
            b[t, r : r + size[t], cc : cc + size[t]] = 10 + obj
    return a, b, truth


def flags_from_review_list(c, threshold, min_frames, column):
    """Per table row: in Consistency.review_list (plain loop over its stretches)."""
    review = c.review_list(threshold=threshold, min_frames=min_frames, column=column)
    frame = c.table["frame"].to_numpy()
    obj = c.table["object"].to_numpy()
    flagged = np.zeros(len(c.table), bool)
    for r in review.itertuples():
        flagged |= (obj == r.object) & (frame >= r.first_frame) & (frame <= r.last_frame)
    return flagged


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.slow
def test_curve_counts_equal_the_review_list_at_every_threshold(seed):
    a, b, truth = random_consistency(seed)
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(c, truth, a=a, min_frames=(1, 3, 5), thresholds=[0.0, 0.33, 1.0])
    failure = cal.steps["failure"].to_numpy()
    checked = 0
    for (column, m), rows in cal.curves.groupby(["column", "min_frames"]):
        for row in rows.iloc[:: max(1, len(rows) // 12)].itertuples():
            flagged = flags_from_review_list(c, row.threshold, m, column)
            assert row.tp == np.count_nonzero(flagged & failure)
            assert row.fp == np.count_nonzero(flagged & ~failure)
            assert row.fn == np.count_nonzero(~flagged & failure)
            checked += 1
    assert checked > 40
    assert cal.best is not None
    flagged = flags_from_review_list(c, cal.best.threshold, cal.best.min_frames, cal.best.column)
    assert cal.best.tp == np.count_nonzero(flagged & failure)


def test_stretch_consistency_by_brute_force():
    rng = np.random.default_rng(3)
    objects = np.repeat([1, 2, 3], 12)
    positions = np.concatenate([np.arange(12), np.r_[0:5, 7:14], np.arange(12)])
    values = rng.random(objects.size)
    for m in range(1, 7):
        score = stretch_consistency(values, objects, positions, m)
        for t in np.r_[-0.1, np.unique(values)]:
            above = values > t
            good = np.zeros(values.size, bool)
            for i in range(values.size):  # a window of m consecutive frames with i, all above t
                for start in range(i - m + 1, i + 1):
                    window = range(start, start + m)
                    if start < 0 or start + m > values.size:
                        continue
                    same = all(objects[j] == objects[i] for j in window)
                    consecutive = all(
                        positions[j + 1] == positions[j] + 1 for j in range(start, start + m - 1)
                    )
                    if same and consecutive and all(above[j] for j in window):
                        good[i] = True
            np.testing.assert_array_equal(score > t, good, err_msg=f"m={m}, t={t}")


sklearn_metrics = pytest.importorskip("sklearn.metrics")


@pytest.mark.parametrize("column", COLUMNS)
def test_agreement_with_scikit_learn(column):
    a, b, truth = random_consistency(5, n_frames=60)
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(c, truth, a=a, b=b, truth_b=truth, min_frames=(1, 4))
    scored = cal.steps["scored"].to_numpy()
    failure = cal.steps["failure"].to_numpy()[scored]
    assert 0 < failure.sum() < failure.size
    # min_frames = 1: the flag at t is "column <= t", so the score is -column
    values = c.table[column].to_numpy()[scored]
    expected = sklearn_metrics.average_precision_score(failure, -values)
    assert cal.average_precision(column, 1) == pytest.approx(expected, abs=1e-12)
    precision, recall, thresholds = sklearn_metrics.precision_recall_curve(failure, -values)
    rows = cal.curves[(cal.curves["column"] == column) & (cal.curves["min_frames"] == 1)]
    ours = rows.set_index("threshold")
    for p, r, t in zip(precision[:-1], recall[:-1], thresholds):
        assert ours.loc[-t, "precision"] == pytest.approx(p, abs=1e-12)
        assert ours.loc[-t, "recall"] == pytest.approx(r, abs=1e-12)
    # min_frames = 4: the score is minus the stretch consistency (-inf -> below every value)
    order = np.lexsort((c.table["frame"].to_numpy(), c.table["object"].to_numpy()))
    s = np.empty(len(c.table))
    s[order] = stretch_consistency(
        c.table[column].to_numpy()[order],
        c.table["object"].to_numpy()[order],
        c.table["frame"].to_numpy()[order],
        4,
    )
    s = s[scored]
    assert np.isinf(s).any()
    expected = sklearn_metrics.average_precision_score(failure, -np.where(np.isinf(s), -2.0, s))
    assert cal.average_precision(column, 4) == pytest.approx(expected, abs=1e-12)
    assert average_precision(s, failure) == pytest.approx(expected, abs=1e-12)


# ------------------------------------------------------------------------------ inputs, outputs


def write_pngs(folder, stack, prefix, first=100):
    pil = pytest.importorskip("PIL.Image")
    folder.mkdir()
    for t, frame in enumerate(stack):
        pil.fromarray(frame.astype(np.uint16)).save(folder / f"{prefix}{first + t:04d}.png")


def test_folders_at_the_consistency_frame_numbers(tmp_path):
    a, b, truth = two_objects()
    truth[4, 0:4, 0:4] = 0
    write_pngs(tmp_path / "a", a, "a")
    write_pngs(tmp_path / "gt", np.concatenate([truth, truth[:2]]), "gt")  # two extra frames
    c = segconsist.consistency(a, b, frame_numbers=np.arange(100, 110))
    from_folders = segconsist.calibrate(c, tmp_path / "gt", a=str(tmp_path / "a"))
    in_memory = segconsist.calibrate(c, truth, a=a)
    pd.testing.assert_frame_equal(from_folders.curves, in_memory.curves)
    assert list(from_folders.steps.loc[from_folders.steps["failure"], "frame"]) == [104]
    write_pngs(tmp_path / "short", truth[:5], "gt")
    with pytest.raises(ValueError, match="has no frame 105"):
        segconsist.calibrate(c, tmp_path / "short", a=a)


def test_bad_input_gets_a_clear_error():
    a, b, truth = two_objects()
    c = segconsist.consistency(a, b)
    with pytest.raises(TypeError, match="pass a="):
        segconsist.calibrate(c, truth)
    with pytest.raises(TypeError, match="must be a Consistency"):
        segconsist.calibrate(c.table, truth, a=a)
    with pytest.raises(ValueError, match="failure_below"):
        segconsist.calibrate(c, truth, a=a, failure_below=0)
    with pytest.raises(ValueError, match="match"):
        segconsist.calibrate(c, truth, a=a, match="nearest")
    with pytest.raises(ValueError, match="columns"):
        segconsist.calibrate(c, truth, a=a, columns=["iou"])
    with pytest.raises(ValueError, match="min_frames"):
        segconsist.calibrate(c, truth, a=a, min_frames=0)
    other = a.copy()
    other[3, 0, 11] = 7
    with pytest.raises(ValueError, match="frame 3 a has object 7"):
        segconsist.calibrate(c, truth, a=other)
    with pytest.raises(ValueError, match="frames"):
        segconsist.calibrate(c, truth[:4], a=a[:4])
    with pytest.raises(TypeError, match="pass b="):
        segconsist.calibrate(c, truth, a=a, truth_b=truth)


@pytest.mark.slow
def test_tables_csv_figure_and_report_section(tmp_path):
    a, b, truth = random_consistency(7)
    c = segconsist.consistency(a, b)
    cal = segconsist.calibrate(c, truth, a=a, b=b, truth_b=truth)
    frame = cal.to_pandas()
    assert list(frame.columns[:3]) == ["column", "min_frames", "threshold"]
    assert set(frame["column"]) == set(COLUMNS)
    # the grid and every value that occurs are thresholds
    rows = frame[(frame["column"] == "max_consistency") & (frame["min_frames"] == 1)]
    occurring = np.unique(c.table["max_consistency"])
    assert np.isin(occurring, rows["threshold"]).all()
    assert np.isin(np.round(np.linspace(0, 1, 101), 2), rows["threshold"]).all()
    paths = cal.write_csv(tmp_path / "out")
    back = pd.read_csv(paths["curves"])
    assert len(back) == len(frame)
    np.testing.assert_allclose(back["f1"], frame["f1"])
    assert pd.read_csv(paths["summary"]).shape[0] == len(COLUMNS) * 6
    fragment = render_section(cal, tmp_path / "report")
    assert (tmp_path / "report" / "calibration-pr.png").stat().st_size > 1000
    assert fragment.startswith('<section class="calibration">')
    embedded = (tmp_path / "report" / "calibration-pr.png").read_bytes()
    assert f'src="data:image/png;base64,{base64.b64encode(embedded).decode()}"' in fragment
    assert fragment.count("<table>") == 3
    assert not list((tmp_path / "report").glob("*.tmp*"))  # written under a temporary name
    assert "paper 0.33 / 5" in fragment and f"{cal.n_failures} are failures" in fragment
    review = cal.review_list()
    shown = fragment.split("<h3>Review list")[1]
    assert shown.count("<tr>") == 1 + min(20, len(review))  # the header and the stretches
    failures, scored = review["n_failures"].iloc[0], review["n_scored"].iloc[0]
    assert f"<td>{failures} / {scored}</td>" in shown


@pytest.mark.skipif(not (HIGHWAY / "mog2").is_dir(), reason="no bundled highway data")
@pytest.mark.slow
def test_highway_demo_runs_and_finds_failures():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "calibrate_highway", REPO / "examples" / "calibrate_highway.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    cal = module.run(HIGHWAY)
    assert cal.n_scored > 3000 and 0 < cal.n_failures < cal.n_scored
    # the best point by F1 is at least as good as the paper's, by construction
    assert cal.best.f1 >= max(p.f1 for p in cal.paper.values())
    assert (cal.summary["average_precision"] > cal.n_failures / cal.n_scored).all()


# ------------------------------------------------------------------------------ in compare()

needs_highway = pytest.mark.skipif(
    not (HIGHWAY / "mog2").is_dir(), reason="no bundled highway data"
)
#: A few dozen highway frames where about 60 % of the steps fail (fast, and not trivial).
FRAMES = (950, 990)
TRUTH = dict(truth_foreground=(255,), ignore_truth=(85, 170))


def highway_compare(out=None, **options):
    truth = HIGHWAY / "groundtruth"
    return segconsist.compare(
        HIGHWAY / "mog2",
        HIGHWAY / "motion",
        out,
        frames=FRAMES,
        truth=truth,
        truth_b=truth,
        progress=False,
        figures=False,
        **TRUTH,
        **options,
    )


def by_hand(with_b=True, **options):
    """calibrate() on the same frames, with the consistency computed by hand too."""
    from segconsist.io import open_frames

    a = open_frames(HIGHWAY / "mog2").select(slice(*FRAMES))
    b = open_frames(HIGHWAY / "motion").select(slice(*FRAMES))
    c = segconsist.consistency(a, b, frame_numbers=a.numbers)
    truth = HIGHWAY / "groundtruth"
    truth_b = truth if with_b else None
    return segconsist.calibrate(c, truth, a=a, b=b, truth_b=truth_b, **TRUTH, **options)


def assert_same_calibration(left, right):
    for name in ("curves", "summary", "missed"):
        pd.testing.assert_frame_equal(getattr(left, name), getattr(right, name))
    # the consistency's object ids keep A's dtype by hand and are int64 in compare()
    pd.testing.assert_frame_equal(left.steps, right.steps, check_dtype=False)
    assert left.best == right.best and left.paper == right.paper


@needs_highway
@pytest.mark.slow
def test_compare_with_truth_equals_calibrate_by_hand(tmp_path):
    c = highway_compare(tmp_path / "out")
    cal = c.calibration
    assert 100 < cal.n_scored and 0 < cal.n_failures < cal.n_scored
    hand = by_hand()
    assert_same_calibration(cal, hand)
    # in memory: the same, and nothing written
    assert_same_calibration(highway_compare().calibration, cal)
    # the files: listed in the manifest, equal to write_csv's, and the report's section
    manifest = json.loads((tmp_path / "out" / "segconsist-run.json").read_text())
    names = [f"calibration_{n}.csv" for n in ("curves", "summary", "steps", "missed")]
    assert set(names + ["calibration-pr.png"]) <= set(manifest["outputs"])
    hand.write_csv(tmp_path / "hand")
    for name in names:
        assert (tmp_path / "out" / name).read_text() == (tmp_path / "hand" / name).read_text()
    page = (tmp_path / "out" / "report.html").read_text()
    section = page.index('<section class="calibration">')
    assert page.index('id="summary"') < section < page.index('id="review"')
    assert f"{cal.n_failures} are failures" in page
    assert not list((tmp_path / "out").glob("*.tmp*"))


CSVS = [f"calibration_{name}.csv" for name in ("curves", "summary", "steps", "missed")]


def compare_args(out, *extra):
    truth = str(HIGHWAY / "groundtruth")
    return [
        "compare",
        str(HIGHWAY / "mog2"),
        str(HIGHWAY / "motion"),
        "--out",
        str(out),
        "--frames",
        f"{FRAMES[0]}:{FRAMES[1]}",
        "--truth",
        truth,
        "--truth-foreground",
        "255",
        "--ignore-truth",
        "85",
        "170",
        "--object-figures",
        "0",
        "--review-crops",
        "0",
        "--quiet",
        *extra,
    ]


@pytest.mark.slow
@needs_highway
def test_a_resumed_run_gives_the_same_calibration(tmp_path, capsys):
    args = ["--truth-b", str(HIGHWAY / "groundtruth"), "--chunk-frames", "10"]
    assert cli.main(compare_args(tmp_path / "whole", *args)) == 0
    # Ctrl-C after the second of four chunks (tests/faults.py), in a process of its own
    faults = Path(__file__).resolve().parents[1] / "faults.py"
    interrupted = tmp_path / "resumed"
    done = subprocess.run(
        [sys.executable, str(faults), "--stop-after", "2", "--", *compare_args(interrupted, *args)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == cli.EXIT_INTERRUPTED, done.stderr
    assert "Traceback" not in done.stderr
    assert not any((interrupted / name).exists() for name in CSVS)
    assert cli.main(compare_args(interrupted, *args)) == 0
    for name in CSVS:
        whole = (tmp_path / "whole" / name).read_text()
        assert (interrupted / name).read_text() == whole, name
    # a new failure_below only redoes the calibration: the stored chunks are kept
    parts = sorted((interrupted / "parts").iterdir())
    stamps = [path.stat().st_mtime_ns for path in parts]
    assert cli.main(compare_args(interrupted, *args, "--failure-below", "0.3")) == 0
    assert [path.stat().st_mtime_ns for path in sorted((interrupted / "parts").iterdir())] == stamps
    hand = by_hand(failure_below=0.3)
    steps = pd.read_csv(interrupted / "calibration_steps.csv")
    assert int(steps["failure"].sum()) == hand.n_failures
    manifest = json.loads((interrupted / "segconsist-run.json").read_text())
    assert manifest["complete"] and set(CSVS) <= set(manifest["outputs"])


@needs_highway
@pytest.mark.slow
def test_the_command_line_flags(tmp_path, capsys):
    # without --truth-b only A's failures count, at the given --failure-below
    out = tmp_path / "a-only"
    assert cli.main(compare_args(out, "--failure-below", "0.4")) == 0
    printed = capsys.readouterr().out
    hand = by_hand(with_b=False, failure_below=0.4)
    assert f"calibration against ground truth: {hand}" in printed  # str: a readable summary
    assert "<Calibration" not in printed
    summary = pd.read_csv(out / "calibration_summary.csv")
    np.testing.assert_allclose(summary["average_precision"], hand.summary["average_precision"])
    steps = pd.read_csv(out / "calibration_steps.csv")
    assert "truth_iou_b" not in steps.columns
    # what needs --truth, and what is out of range
    truth = str(HIGHWAY / "groundtruth")
    plain = compare_args(tmp_path / "x")[:7]
    for extra in (["--truth-b", truth], ["--failure-below", "0.3"], ["--ignore-truth", "85"]):
        assert cli.main([*plain, *extra, "--quiet"]) == cli.EXIT_ERROR
        assert f"{extra[0]} needs --truth" in capsys.readouterr().err
    for bad in ("0", "1.5", "x"):
        assert cli.main(compare_args(tmp_path / "y", "--failure-below", bad)) == cli.EXIT_USAGE
        assert "--failure-below" in capsys.readouterr().err
    # a truth folder that lacks compared frames names them
    few = tmp_path / "few"
    few.mkdir()
    for number in FRAMES[0], FRAMES[0] + 1:
        name = f"gt{number:06d}.png"
        (few / name).write_bytes((HIGHWAY / "groundtruth" / name).read_bytes())
    args = compare_args(tmp_path / "z")
    args[args.index("--truth") + 1] = str(few)
    assert cli.main(args) == cli.EXIT_ERROR
    err = capsys.readouterr().err
    assert f"--truth {few} has no frame {FRAMES[0] + 2}" in err and "in all" in err
    assert not (tmp_path / "z").exists()  # refused before anything was written
    # the help documents every flag
    assert cli.main(["compare", "--help"]) == 0
    text = capsys.readouterr().out
    for flag in (
        "--truth ",
        "--truth-b",
        "--truth-foreground",
        "--ignore-truth",
        "--failure-below",
    ):
        assert flag in text
    assert "calibration_curves.csv" in text
    assert cli.main(["demo", "--help"]) == 0
    assert "--calibrate" in capsys.readouterr().out


@needs_highway
@pytest.mark.slow
def test_demo_calibrate_writes_the_section_and_the_tables(tmp_path, capsys):
    out = tmp_path / "demo"
    assert (
        cli.main(["demo", "--calibrate", "--frames", "950:975", "--out", str(out), "--quiet"]) == 0
    )
    printed = capsys.readouterr().out
    assert "calibration against ground truth" in printed and "paper 0.33 / 5" in printed
    for name in [*CSVS, "calibration-pr.png", "report.html"]:
        assert (out / name).is_file(), name
    page = (out / "report.html").read_text()
    assert "Does low consistency find the failures?" in page
    summary = pd.read_csv(out / "calibration_summary.csv")
    paper = summary[(summary["column"] == "max_consistency") & (summary["min_frames"] == 5)]
    recall = float(paper["paper_recall"].iloc[0])  # the paper's point, in words too
    assert "the flag finds" in page and f"(recall {recall:.3f})" in page
    assert "MOG2" in page and "--truth-foreground 255 --ignore-truth 85 170" in page
    assert set(summary["column"]) == set(COLUMNS)


@pytest.mark.slow
def test_compare_with_truth_in_memory_and_its_errors():
    a, b, truth = two_objects(12)
    b[3:5] = 0  # B misses both objects in frames 3, 4
    truth[8:10, 0:4, 0:4] = 0
    truth[8:10, 0:4, 4:8] = 1  # A's object 1 is off its truth in frames 8, 9
    c = segconsist.compare(a, b, truth=truth, truth_b=truth, progress=False, min_frames=2)
    hand = segconsist.calibrate(c.consistency, truth, a=a, b=b, truth_b=truth)
    assert_same_calibration(c.calibration, hand)
    assert c.calibration.n_failures == 2 * 2 + 2  # B in frames 3, 4 (both), A in 8, 9
    assert segconsist.compare(a, b, progress=False).calibration is None
    # a truth array is numbered as A's frames are: with offset_a, and cut by frames=
    shifted = segconsist.compare(
        a, b, truth=truth, progress=False, offset_a=5, offset_b=5, frames=(7, 17)
    )
    part = segconsist.calibrate(shifted.consistency, truth[2:12], a=a[2:12])
    assert_same_calibration(shifted.calibration, part)
    with pytest.raises(segconsist.ComparisonError, match=r"truth: its frames have shape \(10, 6\)"):
        segconsist.compare(a, b, truth=truth[:, :, :6], progress=False)
    with pytest.raises(segconsist.ComparisonError, match="truth has no frame 10, 11"):
        segconsist.compare(a, b, truth=truth[:10], progress=False)
    with pytest.raises(segconsist.ComparisonError, match="--truth-foreground needs --truth"):
        segconsist.compare(a, b, truth_foreground=(255,), progress=False)
    with pytest.raises(segconsist.ComparisonError, match=r"failure_below=0: must lie in \(0, 1\]"):
        segconsist.compare(a, b, truth=truth, failure_below=0, progress=False)
    with pytest.raises(TypeError, match="ignore_truth"):
        segconsist.compare(a, b, truth=truth, ignore_truth=("x",), progress=False)
