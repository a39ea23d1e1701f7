"""segconsist: how well two pixel-wise segmentations of the same frames agree, and where not.

The public names; see each one's docstring. :func:`compare` runs the whole comparison of two
segmentations (the ``segconsist compare`` command as a function). Plotting lives in
:mod:`segconsist.plot`, frame readers in :mod:`segconsist.io`, the calibration against ground
truth in :mod:`segconsist.calibration`, drop-in scorers in :mod:`segconsist.compat`.
"""

from ._core import __version__
from .analysis import (
    CATEGORIES,
    Consistency,
    border_labels,
    consistency,
    consistency_from_overlaps,
)
from .calibration import Calibration, OperatingPoint, calibrate
from .harness import Comparison, ComparisonError, compare
from .tables import FrameOverlaps, Overlap, overlap, overlap_frames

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
