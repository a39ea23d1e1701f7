"""The consistency test: a hand-worked example, exact agreement with a pure-Python reference
(and with brute force over all subsets for the best union), stretches, Table 1, bad input."""

from __future__ import annotations

import numpy as np
import pytest

pd = pytest.importorskip("pandas")

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

import segconsist  # noqa: E402
from reference import (  # noqa: E402
    reference_best_union_bruteforce,
    reference_consistency,
    reference_frame_overlaps,
)
from segconsist.analysis import (  # noqa: E402
    CATEGORIES,
    border_labels,
    consistency,
    consistency_from_overlaps,
)

COLUMNS = [
    "frame",
    "object",
    "area",
    "best_segment",
    "max_consistency",
    "n_overlapping",
    "consistency_k2",
    "best_prefix_k",
    "consistency_best_prefix",
    "best_union_size",
    "consistency_best_union",
]


def hand_worked():
    """Four 5 x 10 frames whose figures are worked out on paper in the comments of the test."""
    a = np.zeros((4, 5, 10), np.uint16)
    b = np.zeros((4, 5, 10), np.uint16)
    # frame 0: object 1 (6 px, on the top border) split by segments 5 and 3; object 2 (4 px) on
    # B's background only
    a[0, 0:2, 0:3] = 1
    a[0, 1:3, 4:6] = 2
    b[0, 0:3, 0:2] = 5
    b[0, 0:2, 2:4] = 3
    # frame 1: object 1 (4 px, inside) halved by segments 7 and 4: a tie; object 2 absent
    a[1, 1, 1:5] = 1
    b[1, 1, 1:3] = 7
    b[1, 1, 3:5] = 4
    # frame 2: no object at all (B has a segment)
    b[2, 2:4, 2:6] = 6
    # frame 3: object 1 is row 1 (10 px); segment 1 covers 5 of its pixels, segment 2 four plus
    # 19 outside, segment 3 the last pixel
    a[3, 1, :] = 1
    b[3, 1, 0:5] = 1
    b[3, 1, 5:9] = 2
    b[3, 2, :] = 2
    b[3, 3, 0:9] = 2
    b[3, 1, 9] = 3
    return a, b


def hand_worked_expected():
    nan = pd.NA
    return pd.DataFrame(
        [
            # frame 0, object 1: |A|=6. seg 5: 6 px, 4 inside: 4/(6+6-4) = 1/2.
            # seg 3: 4 px, 2 inside: 2/(6+4-2) = 1/4. M_2: 6/(6+10-6) = 6/10.
            # by fraction inside: seg 5 (4/6) then seg 3 (2/4): the same order, 6/10 with 2.
            [0, 1, 6, 5, 0.5, 2, 0.6, 2, 0.6, 2, 0.6, True],
            # frame 0, object 2: no segment overlaps: 0 everywhere, best segment missing
            [0, 2, 4, nan, 0.0, 0, 0.0, 0, 0.0, 0, 0.0, False],
            # frame 1, object 1: |A|=4; segs 7 and 4 each 2/(4+2-2) = 1/2: the tie goes to 4.
            # M_2 = A: 4/4 = 1, so k = 2.
            [1, 1, 4, 4, 0.5, 2, 1.0, 2, 1.0, 2, 1.0, False],
            # frame 3, object 1: |A|=10. seg 1: 5/10; seg 2: 4/(10+23-4) = 4/29; seg 3: 1/10.
            # M_2 = {1, 2}: 9/29; M_3: 10/29: the best prefix is M_1 = 1/2.
            # By fraction inside: seg 1 (5/5), seg 3 (1/1), seg 2 (4/23): {1, 3} gives 6/10,
            # which beats every prefix in IoU order.
            [3, 1, 10, 1, 0.5, 3, 9 / 29, 1, 0.5, 2, 0.6, True],
        ],
        columns=COLUMNS + ["touches_border"],
    )


def optional_ints(series):
    return [None if pd.isna(x) else int(x) for x in series.tolist()]


def assert_table_equal(table, expected):
    assert list(table.columns[: len(COLUMNS)]) == COLUMNS
    assert len(table) == len(expected)
    for column in expected.columns:
        got, want = table[column].to_numpy(), expected[column].to_numpy()
        if column in (
            "max_consistency",
            "consistency_k2",
            "consistency_best_prefix",
            "consistency_best_union",
        ):
            np.testing.assert_allclose(
                got.astype(float), want.astype(float), rtol=0, atol=1e-12, err_msg=column
            )
        elif column == "best_segment":
            assert optional_ints(table[column]) == optional_ints(expected[column]), column
        else:
            assert got.tolist() == want.tolist(), column


def test_hand_worked_example():
    a, b = hand_worked()
    c = consistency(a, b)
    assert_table_equal(c.table, hand_worked_expected())
    assert c.n_frames == 4 and c.frame_shape == (5, 10)
    assert str(c.table["best_segment"].dtype) == "UInt16"
    assert c.table["object"].dtype == np.uint16
    for column in ("frame", "area", "n_overlapping", "best_prefix_k", "best_union_size"):
        assert c.table[column].dtype == np.int64


def test_hand_worked_example_from_overlaps_and_reference():
    a, b = hand_worked()
    border = [border_labels(frame) for frame in a]
    c = consistency_from_overlaps(
        reference_frame_overlaps(a, b),
        border_touch=border,
        frame_numbers=[10, 11, 12, 13],
        frame_shape=(5, 10),
    )
    expected = hand_worked_expected()
    expected["frame"] += 10
    assert_table_equal(c.table, expected)
    assert c.frame_shape == (5, 10)
    rows = reference_consistency(a, b, brute_force=True)
    assert [r["consistency_best_union"] for r in rows] == pytest.approx([0.6, 0.0, 1.0, 0.6])


def test_best_union_beats_every_prefix():
    # the constructed case of frame 3, as contingency counts: (inside A, segment size)
    segments = [(5, 5), (4, 23), (1, 1)]
    best, size = reference_best_union_bruteforce(10, segments)
    assert (best, size) == (pytest.approx(0.6), 2)
    a, b = hand_worked()
    row = consistency(a[3:], b[3:]).table.iloc[0]
    assert row.consistency_best_union == pytest.approx(0.6)
    assert row.consistency_best_union > row.consistency_best_prefix >= row.max_consistency
    assert row.consistency_best_union > row.consistency_k2


def test_pairs_and_symmetric_view():
    a, b = hand_worked()
    c = consistency(a, b)
    pairs = c.pairs
    assert list(pairs.columns) == [
        "frame",
        "object",
        "segment",
        "intersection",
        "area",
        "segment_area",
        "iou",
    ]
    assert pairs[pairs.frame == 0][["segment", "intersection"]].to_numpy().tolist() == [
        [3, 2],
        [5, 4],
    ]
    view = c.symmetric()
    # frame 3: segment 2 overlaps object 1 only: 4/29
    row = view[(view.frame == 3) & (view.segment == 2)].iloc[0]
    assert row.best_object == 1 and row.max_consistency == pytest.approx(4 / 29)
    assert row.area == 23 and row.n_overlapping == 1
    # segment 6 of frame 2 overlaps no object: not listed
    assert not ((view.frame == 2) & (view.segment == 6)).any()


def test_symmetric_tie_goes_to_lowest_object():
    a = np.array([[[3, 3, 2, 2, 0]]], np.uint8)
    b = np.array([[[1, 1, 1, 1, 0]]], np.uint8)
    view = consistency(a, b).symmetric()
    assert view.best_object.tolist() == [2] and view.max_consistency.tolist() == [0.5]
    assert view.n_overlapping.tolist() == [2]


def test_series():
    a, b = hand_worked()
    c = consistency(a, b)
    s = c.series(1)
    assert s["frame"].tolist() == [0, 1, 3] and s.index.tolist() == [0, 1, 3]
    assert c.series(2)["frame"].tolist() == [0]
    with pytest.raises(KeyError, match="object 9"):
        c.series(9)
    assert c.objects.tolist() == [1, 2]
    assert "4 frames" in repr(c)


def test_empty_sequence_and_empty_frames():
    a = np.zeros((3, 4, 4), np.int32)
    b = np.ones((3, 4, 4), np.int32)
    c = consistency(a, b)
    assert len(c.table) == 0 and list(c.table.columns[:11]) == COLUMNS
    assert len(c.good_stretches()) == 0 and len(c.review_list()) == 0
    assert len(c.classify()) == 0 and len(c.symmetric()) == 0
    summary = c.summary()
    assert summary.loc["total", "n_frames"] == 0
    assert np.isnan(summary.loc["percent", "good"])


def test_backgrounds_other_than_zero_and_b_background_counts_in_area():
    # A's background is 9; B's "no segment" is 0 and its pixels still count in |A_i|
    a = np.array([[[9, 1, 1, 1, 1]]], np.int16)
    b = np.array([[[2, 2, 0, 0, 5]]], np.int16)
    row = consistency(a, b, background_a=9).table.iloc[0]
    assert row.object == 1 and row.area == 4
    # seg 2 has 2 px, 1 inside: 1/(4+2-1); seg 5: 1/4; the tie breaks... no tie: 1/4 > 1/5
    assert row.best_segment == 5 and row.max_consistency == pytest.approx(0.25)
    # ignore_b leaves those pixels out of every count instead
    row = consistency(a, b, background_a=9, ignore_b=(0,)).table.iloc[0]
    assert row.area == 2 and row.max_consistency == pytest.approx(0.5)
    # background_b=2: segment 2 is no segment now, 0 is one
    row = consistency(a, b, background_a=9, background_b=2).table.iloc[0]
    assert row.best_segment == 0 and row.max_consistency == pytest.approx(0.5)


def test_bool_inputs():
    a = np.array([[[False, True, True]]])
    b = np.array([[[True, True, False]]])
    row = consistency(a, b).table.iloc[0]
    assert bool(row.object) is True and int(row.best_segment) == 1
    assert row.max_consistency == pytest.approx(1 / 3)


# ------------------------------------------------------------------ agreement with the reference


def compare_with_reference(c, rows):
    table = c.table
    assert len(table) == len(rows)
    for column in COLUMNS:
        got = table[column].tolist()
        want = [r[column] for r in rows]
        if column == "best_segment":
            assert optional_ints(table[column]) == want, column
        elif isinstance(want[0] if want else 0, float):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=column)
        else:
            assert [int(x) for x in got] == want, column


def reference_touches(a, mask=None):
    """Per (frame, object): does a pixel of the object lie on the edge? Explicit loops."""
    out = {}
    for t, frame in enumerate(a):
        m = np.ones(frame.shape, bool) if mask is None else (mask[t] if mask.ndim == 3 else mask)
        height, width = frame.shape
        for y in range(height):
            for x in range(width):
                if not m[y, x]:
                    continue
                edge = any(
                    not (0 <= y + dy < height and 0 <= x + dx < width) or not m[y + dy, x + dx]
                    for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1))
                )
                key = (t, int(frame[y, x]))
                out[key] = out.get(key, False) or edge
    return out


@st.composite
def stacks(draw):
    t = draw(st.integers(1, 4))
    shape = (t, draw(st.integers(1, 6)), draw(st.integers(1, 6)))
    dtype = draw(st.sampled_from([np.uint8, np.int16, np.uint32, np.int64]))
    a = draw(hnp.arrays(dtype, shape, elements=st.integers(0, 4)))
    b = draw(hnp.arrays(dtype, shape, elements=st.integers(0, 5)))
    return a, b


@settings(max_examples=60, deadline=None)
@given(stacks(), st.integers(0, 2), st.integers(0, 2), st.booleans())
@pytest.mark.slow
def test_agrees_with_reference_and_brute_force(ab, background_a, background_b, use_ignore):
    a, b = ab
    ignore_b = (5,) if use_ignore else ()
    rows = reference_consistency(
        a, b, background_a, background_b, ignore_b=ignore_b, brute_force=True
    )
    c = consistency(a, b, background_a=background_a, background_b=background_b, ignore_b=ignore_b)
    compare_with_reference(c, rows)
    touches = reference_touches(a)
    assert c.table["touches_border"].tolist() == [touches[(r["frame"], r["object"])] for r in rows]


def test_agrees_with_reference_on_seeded_random_stacks():
    rng = np.random.default_rng(12345)
    for _trial in range(12):
        shape = (int(rng.integers(1, 7)), int(rng.integers(8, 30)), int(rng.integers(8, 30)))
        # blocky labels: runs and regions, like real segmentations, with many overlaps
        a = rng.integers(0, 6, (shape[0], shape[1] // 4 + 1, shape[2] // 4 + 1))
        a = np.repeat(np.repeat(a, 4, 1), 4, 2)[:, : shape[1], : shape[2]].astype(np.uint16)
        b = rng.integers(0, 9, shape).astype(np.uint16)
        mask = rng.random(shape[1:]) > 0.1
        rows = reference_consistency(a, b, mask=mask)
        compare_with_reference(consistency(a, b, mask=mask), rows)
        small = [r for r in rows if r["n_overlapping"] <= 9]
        brute = reference_consistency(a, b, mask=mask, brute_force=True)
        for r, s in zip(rows, brute):
            if r["n_overlapping"] <= 9:
                assert r["consistency_best_union"] == pytest.approx(s["consistency_best_union"])
                assert r["best_union_size"] == s["best_union_size"]
        assert small


def test_touches_border_with_masks():
    rng = np.random.default_rng(7)
    a = rng.integers(0, 4, (3, 7, 9)).astype(np.uint8)
    b = rng.integers(0, 3, (3, 7, 9)).astype(np.uint8)
    frame_mask = np.zeros((7, 9), bool)
    frame_mask[1:6, 2:8] = True
    frame_mask[3, 4] = False  # a hole: its rim is an edge too
    stack_mask = rng.random((3, 7, 9)) > 0.3
    for mask in (frame_mask, stack_mask):
        c = consistency(a, b, mask=mask)
        touches = reference_touches(a, mask)
        expected = [touches[(f, o)] for f, o in zip(c.table.frame, c.table.object.astype(int))]
        assert c.table["touches_border"].tolist() == expected
        # the same through streams of frames (and of masks), read once
        masks = iter(list(mask)) if mask.ndim == 3 else mask
        streamed = consistency(iter(list(a)), iter(list(b)), mask=masks)
        pd.testing.assert_frame_equal(streamed.table, c.table)


def test_strided_and_fortran_stacks_give_the_same_table():
    rng = np.random.default_rng(3)
    a = rng.integers(0, 5, (4, 12, 14)).astype(np.int32)
    b = rng.integers(0, 5, (4, 12, 14)).astype(np.int32)
    expected = consistency(a[:, ::2, 1::2], b[:, ::2, 1::2]).table
    a2 = np.ascontiguousarray(a[:, ::2, 1::2])
    b2 = np.ascontiguousarray(b[:, ::2, 1::2])
    pd.testing.assert_frame_equal(consistency(a2, b2).table, expected)
    pd.testing.assert_frame_equal(consistency(np.asfortranarray(a2), b2).table, expected)


def test_border_labels():
    frame = np.array([[0, 0, 0, 0], [0, 1, 1, 0], [2, 2, 0, 3]], np.uint8)
    assert border_labels(frame).tolist() == [2, 3]
    mask = np.ones((3, 4), bool)
    mask[0, 1] = False
    assert border_labels(frame, mask=mask).tolist() == [1, 2, 3]
    assert border_labels(frame, background=2).tolist() == [0, 3]
    with pytest.raises(ValueError, match="mask has shape"):
        border_labels(frame, mask=np.ones((2, 2), bool))


# ------------------------------------------------------------------ consistency_from_overlaps


def test_from_overlaps_border_touch_forms_and_errors():
    a, b = hand_worked()
    fo = segconsist.overlap_frames(a, b)
    aligned = np.zeros(len(fo.labels_a), bool)
    aligned[np.flatnonzero(fo.labels_a == 2)] = True
    c = consistency_from_overlaps(fo, border_touch=aligned)
    assert c.table["touches_border"].tolist() == [False, True, False, False]
    c = consistency_from_overlaps(fo, border_touch=[[1], [], [], np.array([1, 7])])
    assert c.table["touches_border"].tolist() == [True, False, False, True]
    assert not consistency_from_overlaps(fo).table["touches_border"].any()
    with pytest.raises(ValueError, match="per-frame entries"):
        consistency_from_overlaps(fo, border_touch=[[1]])
    with pytest.raises(ValueError, match="align"):
        consistency_from_overlaps(fo, border_touch=np.zeros(2, bool))
    with pytest.raises(TypeError, match="border_touch"):
        consistency_from_overlaps(fo, border_touch=3)
    with pytest.raises(ValueError, match="frame_numbers"):
        consistency_from_overlaps(fo, frame_numbers=[1, 2])
    with pytest.raises(TypeError, match="frame_numbers must be integers"):
        consistency_from_overlaps(fo, frame_numbers=[0.5, 1, 2, 3])
    with pytest.raises(TypeError, match="background_b"):
        consistency_from_overlaps(fo, background_b="0")


def test_bad_input_raises():
    a, b = hand_worked()
    with pytest.raises(TypeError, match="background_a"):
        consistency(a, b, background_a=0.5)
    with pytest.raises(ValueError, match="shape"):
        consistency(a, b[:, :2])
    with pytest.raises(TypeError):
        consistency(a.astype(float), b)
    c = consistency(a, b)
    with pytest.raises(ValueError, match="column"):
        c.good_stretches(column="area")
    with pytest.raises(ValueError, match="min_frames"):
        c.good_stretches(min_frames=0)
    with pytest.raises(TypeError, match="threshold"):
        c.review_list(threshold="high")


# ------------------------------------------------------------------ stretches


def sequence_with_values(quarters, absent=()):
    """One 4-px object over len(quarters) frames; a segment covers quarters[t] of its pixels.

    IoU in frame t is quarters[t] / 4 (the segment lies inside the object).
    """
    n = len(quarters)
    a = np.zeros((n, 3, 6), np.uint8)
    b = np.zeros((n, 3, 6), np.uint8)
    for t, q in enumerate(quarters):
        if t in absent:
            continue
        a[t, 1, 1:5] = 1
        b[t, 1, 1 : 1 + q] = 3
    return consistency(a, b)


def test_good_stretches_and_review_list():
    #          frames 0-2 good (3 < min 5), 3-4 bad, 5-11 good (7), 12 bad, 13-18 good but 16 absent
    quarters = [2, 2, 2, 1, 0, 4, 4, 3, 2, 2, 2, 2, 1, 2, 2, 2, 2, 2, 2]
    c = sequence_with_values(quarters, absent={16})
    good = c.good_stretches(0.33, min_frames=5)
    assert good[["object", "first_frame", "last_frame", "n_frames"]].to_numpy().tolist() == [
        [1, 5, 11, 7]
    ]
    assert good["mean_consistency"].iloc[0] == pytest.approx((4 + 4 + 3 + 2 * 4) / 4 / 7)
    assert good["min_consistency"].iloc[0] == pytest.approx(0.5)
    # 13-15 and 17-18 are runs of 3 and 2: too short
    review = c.review_list(0.33, min_frames=5)
    assert review[["first_frame", "last_frame", "n_frames"]].to_numpy().tolist() == [
        [0, 4, 5],
        [12, 15, 4],
        [17, 18, 2],
    ]
    assert c.good_stretches(0.33, min_frames=3)["n_frames"].tolist() == [3, 7, 3]
    # strictly above the threshold: 0.5 is not > 0.5
    assert c.good_stretches(0.5, min_frames=1)[
        ["first_frame", "last_frame"]
    ].to_numpy().tolist() == [[5, 7]]


def test_stretches_on_a_weak_column():
    c = sequence_with_values([1] * 6)
    assert len(c.good_stretches()) == 0
    assert len(c.good_stretches(column="consistency_best_union")) == 0
    assert c.review_list()["n_frames"].tolist() == [6]


# ------------------------------------------------------------------ Table 1


def table_one_stacks():
    """20 frames of 5 x 12 with four objects whose categories are worked out in the tests."""
    n = 20
    a = np.zeros((n, 5, 12), np.uint16)
    b = np.zeros((n, 5, 12), np.uint16)
    a[:, 2, 1:5] = 1  # matched exactly by segment 9 in frames 0-9, unmatched after
    b[:10, 2, 1:5] = 9
    a[:15, 2, 6:9] = 2  # never matched; shrinks from 3 px to 1 px at frame 15
    a[15:, 2, 6] = 2
    a[5:10, 2, 10:12] = 3  # on the right border, frames 5-9: leaves the view
    a[2:5, 3, 1:3] = 4  # frames 2-4 in the middle: lost
    speeds = {
        1: np.r_[np.full(10, 2.0), np.zeros(10)],  # drives, then stands
        2: 1.0,  # steady
    }
    return a, b, speeds


def table_one_sequence():
    a, b, speeds = table_one_stacks()
    return consistency(a, b), speeds


def test_classify_categories():
    c, speeds = table_one_sequence()
    classes = c.classify(speeds, standing_speed=0.5, change=0.25, window=3, area_drop=0.3)
    assert list(classes["category"].cat.categories) == list(CATEGORIES)

    def of(obj):
        return classes[classes.object == obj]["category"].tolist()

    # object 1: good in 0-9 (a run of 10 at IoU 1); frame 10 is slow and its window 9-11 spans
    # speeds 2..0: stopping; 11-19 slow and steady: standing
    assert of(1) == ["good"] * 10 + ["stopping_starting"] + ["standing"] * 9
    # object 2: moving, never matched: segmentation problem; its area falls 3 -> 1 at frame 15:
    # "other" while a 3-px frame is within the 3 preceding frames (15, 16, 17)
    assert of(2) == ["segmentation_problem"] * 15 + ["other"] * 3 + ["segmentation_problem"] * 2
    # object 3 touches the border; object 4 has no speed and is not good
    assert of(3) == ["other"] * 5
    assert of(4) == ["segmentation_problem"] * 3
    assert classes[classes.object == 2]["area_dropped"].sum() == 3
    assert np.isnan(classes[classes.object == 3]["speed"]).all()
    # without speeds nothing is standing or stopping
    plain = c.classify(window=3)
    assert not plain["category"].isin(["standing", "stopping_starting"]).any()


def test_speed_forms_agree():
    c, speeds = table_one_sequence()
    frames = np.arange(20)
    long = pd.DataFrame(
        {
            "frame": np.r_[frames, frames],
            "object": np.r_[np.ones(20, int), np.full(20, 2)],
            "speed": np.r_[speeds[1], np.ones(20)],
        }
    )
    expected = c.classify(speeds, window=3)["category"]
    for form in (
        long,
        long.set_index(["frame", "object"])["speed"],
        long.set_index(["frame", "object"]),
        {1: pd.Series(speeds[1], index=frames), 2: dict(zip(frames.tolist(), [1.0] * 20))},
    ):
        pd.testing.assert_series_equal(c.classify(form, window=3)["category"], expected)
    with pytest.raises(ValueError, match="object 1 has 3 values"):
        c.classify({1: [1.0, 2.0, 3.0]})
    with pytest.raises(TypeError, match="speed must be"):
        c.classify([1.0, 2.0])
    with pytest.raises(ValueError, match="more than one value"):
        c.classify(pd.concat([long, long]))
    with pytest.raises(ValueError, match="columns frame, object, speed"):
        c.classify(pd.DataFrame({"v": [1.0]}))
    with pytest.raises(ValueError, match="area_drop"):
        c.classify(area_drop=2.0)


def test_summary_table_one_layout():
    c, speeds = table_one_sequence()
    summary = c.summary(speeds, standing_speed=0.5, change=0.25, window=3, area_drop=0.3)
    assert list(summary.columns) == ["first_frame", "last_frame", "ended", "n_frames", *CATEGORIES]
    assert summary.index.tolist() == [1, 2, 3, 4, "total", "percent", "percent without standing"]
    body = summary.loc[[1, 2, 3, 4]]
    assert body["first_frame"].tolist() == [0, 0, 5, 2]
    assert body["last_frame"].tolist() == [19, 19, 9, 4]
    assert body["ended"].tolist() == [
        "end of sequence",
        "end of sequence",
        "left field of view",
        "lost",
    ]
    assert body["n_frames"].tolist() == [20, 20, 5, 3]
    counts = body[list(CATEGORIES)].to_numpy().tolist()
    assert counts == [[10, 9, 1, 0, 0], [0, 0, 0, 17, 3], [0, 0, 0, 0, 5], [0, 0, 0, 3, 0]]
    total = summary.loc["total"]
    assert total["n_frames"] == 48
    assert total[list(CATEGORIES)].tolist() == [10, 9, 1, 20, 8]
    percent = summary.loc["percent"]
    assert percent["n_frames"] == 100.0
    assert percent[list(CATEGORIES)].tolist() == [round(100 * x / 48, 1) for x in (10, 9, 1, 20, 8)]
    without = summary.loc["percent without standing"]
    assert np.isnan(without["standing"])
    assert [without[k] for k in ("good", "stopping_starting", "segmentation_problem", "other")] == [
        round(100 * x / 39, 1) for x in (10, 1, 20, 8)
    ]
    assert summary.attrs == {"n_steps": 48, "n_steps_without_standing": 39}


def test_summary_reports_end_relative_to_frame_numbers():
    # frame numbers change what is reported, not what counts as consecutive or as the end
    a, b, _ = table_one_stacks()
    shifted = consistency_from_overlaps(
        segconsist.overlap_frames(a, b), frame_numbers=np.arange(100, 120)
    )
    summary = shifted.summary()
    assert summary.loc[1, "first_frame"] == 100 and summary.loc[1, "last_frame"] == 119
    assert summary.loc[1, "ended"] == "end of sequence"
    assert summary.loc[3, "ended"] == "lost"  # no border information was given
