"""segconsist: how well two pixel-wise segmentations of the same frames agree, and where not.

The public names; see each one's docstring. :func:`compare` runs the whole comparison of two
segmentations (the ``segconsist compare`` command as a function). Plotting lives in
:mod:`segconsist.plot`, frame readers in :mod:`segconsist.io`, the calibration against ground
truth in :mod:`segconsist.calibrate`, drop-in scorers in :mod:`segconsist.compat`.
"""

from ._core import __version__
from .calibrate import Calibration, OperatingPoint, calibrate
from .consistency import (
    CATEGORIES,
    Consistency,
    border_labels,
    consistency,
    consistency_from_overlaps,
)
from .harness import Comparison, ComparisonError, compare
from .overlap import FrameOverlaps, Overlap, overlap, overlap_frames

__all__ = [
    "__version__",
    "Overlap",
    "FrameOverlaps",
    "overlap",
    "overlap_frames",
    "Consistency",
    "consistency",
    "consistency_from_overlaps",
    "border_labels",
    "CATEGORIES",
    "calibrate",
    "Calibration",
    "OperatingPoint",
    "compare",
    "Comparison",
    "ComparisonError",
]
