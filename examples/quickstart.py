"""Two generated frames, one table: the smallest end-to-end use of segconsist.

A holds two objects; B segments the same scene a little differently (one object is
split in two, the other is matched by a segment that spills past it). Prints the
contingency table with IoU, then each object's best segment.
"""

import numpy as np

import segconsist

a = np.zeros((2, 60, 80), np.uint16)
b = np.ones((2, 60, 80), np.uint16)  # segment 1: the stationary background
for t in range(2):
    a[t, 10:30, 10 + 5 * t : 40 + 5 * t] = 1  # object 1 moves right
    a[t, 35:55, 45:75] = 2  # object 2 stands
    b[t, 10:30, 10 + 5 * t : 25 + 5 * t] = 2  # object 1 cut into two segments
    b[t, 10:30, 25 + 5 * t : 40 + 5 * t] = 3
    b[t, 33:57, 43:77] = 4  # object 2's segment is too large

print(segconsist.overlap_frames(a, b).to_pandas().to_string(index=False))
print()
print(
    segconsist.consistency(a, b)
    .table[["frame", "object", "best_segment", "max_consistency", "consistency_best_union"]]
    .to_string(index=False)
)
