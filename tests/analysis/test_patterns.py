"""Patterns outside the critical stretches: over-segmentation the weak test repairs, and a
segment spilling past its object for long (docs/method.md, "Patterns outside the critical
stretches")."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pandas")

import segconsist  # noqa: E402
from scenes import SPLIT, split_object  # noqa: E402
from segconsist.analysis import OVERSEGMENTED, SPILL_OVER  # noqa: E402


def test_an_object_split_in_two_is_reported_as_over_segmented():
    a, b = split_object()
    c = segconsist.consistency(a, b)
    rows = c.series(1).loc[list(SPLIT)]
    assert rows["max_consistency"].round(2).eq(0.45).all()
    assert rows["consistency_best_union"].round(2).eq(0.82).all()
    assert c.review_list().empty  # 0.45 is above 0.33: nothing is critical
    found = c.patterns()
    assert found["kind"].tolist() == [OVERSEGMENTED]
    row = found.iloc[0]
    assert (row["object"], row["first_frame"], row["last_frame"], row["n_frames"]) == (
        1,
        15,
        24,
        10,
    )
    assert row["mean_consistency"] == pytest.approx(0.45, abs=0.005)
    assert row["mean_best_union"] == pytest.approx(0.818, abs=0.005)


def test_the_thresholds_are_parameters():
    a, b = split_object()
    c = segconsist.consistency(a, b)
    assert c.patterns(split_gain=0.5).empty  # the union gains 0.37 only
    assert len(c.patterns(split_gain=0.36)) == 1
    assert c.patterns(split_frames=11).empty  # the split lasts 10 frames
    assert len(c.patterns(split_frames=10)) == 1
    with pytest.raises(ValueError, match="split_gain"):
        c.patterns(split_gain=1.5)
    with pytest.raises(TypeError, match="spill_frames"):
        c.patterns(spill_frames=2.5)


def test_a_segment_reaching_past_its_object_for_long_is_spill_over():
    n = 40
    a = np.zeros((n, 60, 80), np.uint8)
    a[:, 20:40, 20:40] = 1
    b = np.zeros_like(a)
    b[:12, 14:46, 14:46] = 6  # covers the object with a margin: IoU 400 / 1024 = 0.39
    b[12:, 15:45, 15:45] = 6  # then a narrower one: 400 / 900 = 0.44
    c = segconsist.consistency(a, b)
    found = c.patterns()
    assert found["kind"].tolist() == [SPILL_OVER]
    assert found.iloc[0]["n_frames"] == n and found.iloc[0]["mean_best_union"] < 0.5
    # shorter than spill_frames: not reported
    assert c.patterns(spill_frames=n + 1).empty
    # the spill-over frames must be good: with a higher threshold they are critical instead
    assert c.patterns(0.5).empty and len(c.review_list(0.5)) == 1
