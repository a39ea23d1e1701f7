"""Small synthetic comparisons shared by the tests of several rooms."""

from __future__ import annotations

import numpy as np

#: The frames in which :func:`split_object` cuts object 1 in two.
SPLIT = range(15, 25)


def split_object(n: int = 40, *, background_b: int = 0, lost: range = range(0)):
    """A: two 20 x 20 rectangles driving right. B: the same shifted by 2 pixels, and in
    :data:`SPLIT` the segment of object 1 cut in two (its best segment 0.45, the union of the
    halves 0.82); object 2's segment missing in the frames ``lost``; the rest of B
    ``background_b`` (another value than 0 makes it one huge, stationary segment)."""
    a = np.zeros((n, 60, 120), np.uint8)
    b = np.full_like(a, background_b)
    for t in range(n):
        x = 5 + t
        a[t, 10:30, x : x + 20] = 1
        a[t, 36:56, x + 40 : x + 60] = 2
        b[t, 10:30, x + 2 : x + 22] = 1
        if t not in lost:
            b[t, 36:56, x + 42 : x + 62] = 2
        if t in SPLIT:
            b[t, 10:30, x + 11 : x + 22] = 3
    return a, b
