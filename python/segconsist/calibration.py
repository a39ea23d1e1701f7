"""Does low consistency find the failures? The consistency flag scored against ground truth.

The consistency test flags every potential tracking step (frame, object) that is not inside a good
stretch (see :meth:`Consistency.good_stretches`): the promise is that these are the steps where A
or B failed. With ground truth for some frames, :func:`calibrate` measures that promise. For every
step it finds the truth IoU of A's object (and, with ``truth_b``, of B's best segment for it); a
step is a *failure* when a truth IoU is below ``failure_below``. It then scores the flag against the
failures for every threshold and several run lengths, for each consistency column, and reports
precision, recall, F1, the confusion counts and the average precision; the best operating point by
F1; and the paper's operating point (0.33 over 5 frames) for comparison.

All IoUs come from the kernel's contingency tables (:func:`segconsist.overlap_frames`); the flags at
the reported operating points come from :meth:`Consistency.review_list` itself.

The flag score
--------------
At threshold t and run length m a step is good when it lies in a run of at least m consecutive
frames of its object with ``column > t`` (Consistency's rule). Equivalently: let the *stretch
consistency* s_m of a step be the largest, over all windows of m consecutive frames of the object
that contain the step, of the smallest value in the window (-inf when the object is present in
fewer than m consecutive frames around it). The step is good exactly when ``s_m > t``, so the flag
at every threshold is ``s_m <= t``; for m = 1, s_1 is the column itself. Precision and recall over
all thresholds are the precision-recall curve of the score ``-s_m``, and the average precision is
defined on it as scikit-learn does: ``AP = sum_k (R_k - R_(k-1)) P_k`` over the distinct values of
s_m in increasing order (each one a threshold at which more steps are flagged), R_0 = 0.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._frames.truth import IGNORED, truth_overlaps
from ._shared.arrays import need_pandas
from ._shared.files import atomic_path
from .analysis import MIN_FRAMES, THRESHOLD, Consistency

__all__ = [
    "COLUMNS",
    "Calibration",
    "OperatingPoint",
    "average_precision",
    "calibrate",
    "plot_precision_recall",
    "stretch_consistency",
]

#: The consistency columns the flag can test, in the order they are reported.
COLUMNS = (
    "max_consistency",
    "consistency_k2",
    "consistency_best_prefix",
    "consistency_best_union",
)
#: The operating point of the paper the method comes from: above 0.33 over 5 frames is good.
PAPER_THRESHOLD, PAPER_MIN_FRAMES = THRESHOLD, MIN_FRAMES
#: Run lengths scored by default.
DEFAULT_MIN_FRAMES = (1, 2, 3, 5, 8, 12)
#: The default threshold grid (every value that occurs is added to it).
DEFAULT_GRID = np.round(np.linspace(0.0, 1.0, 101), 2)

_CURVE_COLUMNS = (
    "column",
    "min_frames",
    "threshold",
    "flagged",
    "tp",
    "fp",
    "fn",
    "tn",
    "precision",
    "recall",
    "f1",
)


def _pandas():
    return need_pandas("calibration tables need pandas")


@dataclass(frozen=True)
class OperatingPoint:
    """One (column, threshold, min_frames) and how its flag fares against the failures.

    Attributes
    ----------
    column : str
        The consistency column tested (one of :data:`COLUMNS`).
    threshold : float
        A step is good when the column exceeds it ...
    min_frames : int
        ... in at least this many consecutive frames of its object; else it is flagged.
    tp, fp, fn, tn : int
        Flagged failures; flagged steps that did not fail (false alarms); failures not flagged;
        steps neither flagged nor failed. Only scored steps count.
    precision, recall, f1 : float
        ``tp / (tp + fp)``, NaN when nothing is flagged; ``tp / (tp + fn)``, NaN without
        failures; ``2 tp / (2 tp + fp + fn)``, NaN only with neither a failure nor a flag.
    """

    column: str
    threshold: float
    min_frames: int
    tp: int
    fp: int
    fn: int
    tn: int
    precision: float
    recall: float
    f1: float

    @classmethod
    def from_counts(cls, column, threshold, min_frames, tp, fp, fn, tn):
        precision, recall, f1 = _rates(np.int64(tp), np.int64(fp), np.int64(fn))
        return cls(
            column,
            float(threshold),
            int(min_frames),
            int(tp),
            int(fp),
            int(fn),
            int(tn),
            float(precision),
            float(recall),
            float(f1),
        )

    def describe(self) -> str:
        """One line: the point and its precision, recall and F1."""
        frames = "1 frame" if self.min_frames == 1 else f"{self.min_frames} frames"
        return (
            f"{self.column} > {self.threshold:.3g} over {frames}: precision "
            f"{self.precision:.3f}, recall {self.recall:.3f}, F1 {self.f1:.3f} "
            f"(tp {self.tp}, fp {self.fp}, fn {self.fn}, tn {self.tn})"
        )


def _rates(tp, fp, fn):
    """Precision, recall and F1 of count arrays, NaN where undefined (never a division warning)."""
    tp, fp, fn = (np.asarray(x, dtype=np.float64) for x in (tp, fp, fn))
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(tp + fp > 0, tp / (tp + fp), np.nan)
        recall = np.where(tp + fn > 0, tp / (tp + fn), np.nan)
        f1 = np.where(2 * tp + fp + fn > 0, 2 * tp / (2 * tp + fp + fn), np.nan)
    return precision, recall, f1


# --------------------------------------------------------------------------------------------
# Argument checks
# --------------------------------------------------------------------------------------------


def _check_fraction(value, name):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    if not 0 < value <= 1:
        raise ValueError(f"{name} must lie in (0, 1], got {value!r}")
    return float(value)


def _check_min_frames(values):
    checked = _labels_list(values, "min_frames")
    if not checked:
        raise ValueError("min_frames is empty: give at least one run length")
    if min(checked) < 1:
        raise ValueError(f"min_frames must be at least 1, got {min(checked)}")
    return tuple(sorted(set(checked)))


def _check_columns(columns):
    if isinstance(columns, str):
        columns = [columns]
    columns = list(columns)
    unknown = [c for c in columns if c not in COLUMNS]
    if unknown or not columns:
        raise ValueError(f"columns must be among {', '.join(COLUMNS)}; got {columns!r}")
    return tuple(c for c in COLUMNS if c in columns)


def _check_thresholds(thresholds):
    if thresholds is None:
        return DEFAULT_GRID
    grid = np.asarray(thresholds, dtype=np.float64).ravel()
    if grid.size == 0 or not np.all(np.isfinite(grid)):
        raise ValueError("thresholds must be a non-empty sequence of finite numbers")
    return np.unique(grid)


def _labels_list(values, name):
    if values is None:
        return ()
    if isinstance(values, (numbers.Integral, np.integer)):
        values = [values]
    out = []
    for value in values:
        if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (numbers.Integral, np.integer)
        ):
            raise TypeError(f"{name} must be integers, got {value!r}")
        out.append(int(value))
    return tuple(out)


def _common_keys(*arrays):
    """Cast label arrays to one dtype pandas can merge on (int64 when the values fit)."""
    arrays = [np.asarray(x) for x in arrays]
    fits = all(
        x.size == 0 or (x.dtype != np.uint64 or int(x.max()) <= np.iinfo(np.int64).max)
        for x in arrays
    )
    if fits:
        return [x.astype(np.int64) for x in arrays]
    return [x.astype(object) for x in arrays]


def _pair_table(fo, background_a, background_truth, ignored):
    """(position, label, truth label, iou) of every pair of a label and a truth object."""
    pd = _pandas()
    pairs_a = np.asarray(fo.pairs_a)
    pairs_b = np.asarray(fo.pairs_b)
    keep = (pairs_a != background_a) & (pairs_b != background_truth)
    if ignored:
        keep &= ~np.isin(pairs_b, list(ignored))
    iou = np.asarray(fo.iou(), dtype=np.float64)  # the kernel's tables, not a second count
    label, truth = _common_keys(pairs_a[keep], pairs_b[keep])
    return pd.DataFrame(
        {
            "position": np.asarray(fo.frames)[keep],
            "label": label,
            "truth": truth,
            "iou": iou[keep],
        }
    )


def _best_by_key(pairs, key):
    """Per ``key`` group, the row with the highest IoU (ties: the lowest truth label)."""
    ordered = pairs.sort_values([*key, "iou", "truth"], ascending=[True] * len(key) + [False, True])
    return ordered.drop_duplicates(key, keep="first")


# --------------------------------------------------------------------------------------------
# The flag score and the curves
# --------------------------------------------------------------------------------------------


def _runs_of(objects, positions):
    """Rows sorted by (object, position): the start row of each row's run of consecutive frames."""
    n = objects.size
    new = np.ones(n, dtype=bool)
    new[1:] = (objects[1:] != objects[:-1]) | (positions[1:] != positions[:-1] + 1)
    run = np.cumsum(new) - 1
    starts = np.flatnonzero(new)
    lengths = np.diff(np.append(starts, n))
    return run, starts, lengths


def stretch_consistency(values, objects, positions, min_frames):
    """The stretch consistency s_m of every step (see the module docstring).

    ``values`` per row, rows sorted by (object, frame position); a step is good at threshold t
    exactly when ``s_m > t``. Rows whose run of consecutive frames is shorter than ``min_frames``
    get ``-inf``. A NaN value is never above a threshold, as in
    :meth:`Consistency.review_list`: a window holding one is never good. O(rows) whatever
    ``min_frames`` is.

    Parameters
    ----------
    values : array_like of float
        One consistency value per row (per step).
    objects : ndarray
        The object of each row; rows are sorted by (object, frame position).
    positions : ndarray of int
        The frame position of each row; consecutive positions make a run.
    min_frames : int
        The least run length that gets a value.

    Returns
    -------
    ndarray of float64
        s_m per row, ``-inf`` on runs shorter than ``min_frames``.

    Examples
    --------
    >>> import numpy as np
    >>> one = np.array([1, 1, 1])
    >>> stretch_consistency(np.array([0.5, 0.9, 0.4]), one, np.array([0, 1, 3]), 2).tolist()
    [0.5, 0.5, -inf]
    """
    values = np.asarray(values, dtype=np.float64)
    values = np.where(np.isnan(values), -np.inf, values)
    n = values.size
    run, starts, lengths = _runs_of(objects, positions)
    if min_frames == 1:
        return values
    if n == 0 or min_frames > lengths.max():
        return np.full(n, -np.inf)
    offset_in_run = np.arange(n) - starts[run]
    room = lengths[run] - offset_in_run  # rows from this one to the end of its run
    # The least value of the window of min_frames rows starting at each row ...
    window_min = _window_min(values, min_frames)
    window_min[room < min_frames] = -np.inf  # no full window starts here
    # ... and the best window holding each row: one starting at most min_frames - 1 rows
    # earlier (a window reaching back into another run was made -inf above).
    before = np.concatenate([np.full(min_frames - 1, np.inf), -window_min])
    return -_window_min(before, min_frames)[:n]


def _window_min(values, width):
    """``min(values[i : i + width])`` for every ``i`` with a full window (the last
    ``width - 1`` entries are +inf), in O(len) by van Herk and Gil-Werman: blocks of
    ``width``, the minima from each block's start and to each block's end."""
    n = values.size
    blocks = -(-n // width)
    padded = np.full(blocks * width, np.inf)
    padded[:n] = values
    padded = padded.reshape(blocks, width)
    from_start = np.minimum.accumulate(padded, axis=1).ravel()
    to_end = np.minimum.accumulate(padded[:, ::-1], axis=1)[:, ::-1].ravel()
    out = np.full(n, np.inf)
    first = np.arange(n - width + 1)
    out[: first.size] = np.minimum(to_end[first], from_start[first + width - 1])
    return out


def _curve(score, failure, grid):
    """Counts and rates at every threshold of ``grid`` and every finite value of ``score``."""
    order = np.sort(score)
    failed = np.sort(score[failure])
    values = np.unique(order[np.isfinite(order)])
    thresholds = np.union1d(grid, values)
    flagged = np.searchsorted(order, thresholds, side="right")
    tp = np.searchsorted(failed, thresholds, side="right")
    positives = failed.size
    negatives = score.size - positives
    fp = flagged - tp
    fn = positives - tp
    tn = negatives - fp
    precision, recall, f1 = _rates(tp, fp, fn)
    return {
        "threshold": thresholds,
        "flagged": flagged.astype(np.int64),
        "tp": tp.astype(np.int64),
        "fp": fp.astype(np.int64),
        "fn": fn.astype(np.int64),
        "tn": tn.astype(np.int64),
        "precision": precision,
        "recall": recall,
        "f1": f1,
    }


def _counts_at(score, failure, threshold):
    """Precision, recall and F1 of the flag ``score <= threshold`` (an OperatingPoint's rates)."""
    flag = score <= threshold
    tp = int(np.count_nonzero(flag & failure))
    fp = int(np.count_nonzero(flag & ~failure))
    fn = int(np.count_nonzero(~flag & failure))
    return OperatingPoint.from_counts("", threshold, 1, tp, fp, fn, score.size - tp - fp - fn)


def average_precision(score, failure):
    """AP of the flag score ``-score`` against ``failure`` (NaN without failures).

    ``sum_k (R_k - R_(k-1)) P_k`` over the distinct values of ``score`` in increasing order,
    ``-inf`` included (those steps are flagged at every threshold); the same definition as
    :func:`sklearn.metrics.average_precision_score` on ``-score``.

    Parameters
    ----------
    score : array_like of float
        The consistency of each step; the lower, the more a step is flagged.
    failure : array_like of bool
        Whether each step truly failed.

    Returns
    -------
    float
        The average precision, NaN when no step failed.

    Examples
    --------
    >>> average_precision([0.1, 0.9, 0.2, 0.8], [True, False, True, False])
    1.0
    """
    score = np.asarray(score, dtype=np.float64)
    failure = np.asarray(failure, dtype=bool)
    positives = int(failure.sum())
    if positives == 0:
        return float("nan")
    distinct = np.unique(score)
    order = np.sort(score)
    failed = np.sort(score[failure])
    flagged = np.searchsorted(order, distinct, side="right")
    tp = np.searchsorted(failed, distinct, side="right")
    recall = tp / positives
    precision = tp / flagged
    return float(np.sum(np.diff(np.append(0.0, recall)) * precision))


def _best_row(curves):
    """The curve row with the highest F1; ties: higher precision, fewer frames, lower threshold."""
    f1 = curves["f1"].to_numpy()
    if np.all(np.isnan(f1)):
        return None
    order = np.lexsort(
        (
            curves["threshold"].to_numpy(),
            curves["min_frames"].to_numpy(),
            -np.nan_to_num(curves["precision"].to_numpy(), nan=-1.0),
            -np.nan_to_num(f1, nan=-1.0),
        )
    )
    return curves.iloc[order[0]]


# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------


#: How each consistency column is named and drawn.
STYLES = {
    "max_consistency": ("best segment", "-"),
    "consistency_k2": ("best two", "--"),
    "consistency_best_prefix": ("best prefix", ":"),
    "consistency_best_union": ("exact best union", "-."),
}


def plot_precision_recall(calibration: Any, path=None, *, min_frames=None, ax=None):
    """Precision against recall of the flag, one line per consistency column.

    Each line runs over the thresholds at one run length: ``min_frames`` (default: the calibrated
    best's). The calibrated best operating point is marked with a star, the paper's 0.33 over 5
    frames (on the best segment) with a square.

    Parameters
    ----------
    calibration : Calibration
    path : str or path, optional
        Where to save the figure (PNG at 150 dpi).
    min_frames : int, optional
        The run length of the lines.
    ax : matplotlib Axes, optional
        Draw into these axes instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    try:
        from matplotlib.figure import Figure
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the calibration figure needs matplotlib: pip install 'segconsist[plot]'"
        ) from error
    best = calibration.best
    if min_frames is None:
        min_frames = best.min_frames if best else calibration.settings["min_frames"][0]
    if ax is None:
        fig = Figure(figsize=(5.5, 4.5))
        ax = fig.subplots()
    else:
        fig = ax.figure
    curves = calibration.curves
    for column in calibration.settings["columns"]:
        rows = curves[(curves["column"] == column) & (curves["min_frames"] == min_frames)]
        label, style = STYLES[column]
        ap = calibration.average_precision(column, min_frames)
        ax.plot(rows["recall"], rows["precision"], style, label=f"{label} (AP {ap:.2f})")
    paper = calibration.paper.get("max_consistency")
    if paper is not None:
        ax.plot(
            [paper.recall],
            [paper.precision],
            "s",
            color="black",
            mfc="none",
            label=f"paper: {PAPER_THRESHOLD:g} over {PAPER_MIN_FRAMES} frames (F1 {paper.f1:.2f})",
        )
    if best is not None:
        ax.plot(
            [best.recall],
            [best.precision],
            "*",
            color="crimson",
            markersize=12,
            label=f"best: {STYLES[best.column][0]} > {best.threshold:.2f} over "
            f"{best.min_frames} (F1 {best.f1:.2f})",
        )
    failures = calibration.n_failures
    if calibration.n_scored:
        base = failures / calibration.n_scored
        ax.axhline(base, color="grey", lw=0.8, ls=":", label=f"flags at random ({base:.2f})")
    _fit_axes(ax)
    ax.set_xlabel("recall (failures flagged)")
    ax.set_ylabel("precision (flags that are failures)")
    ax.set_title(f"flag vs truth IoU < {calibration.failure_below:g}, runs of {min_frames}")
    ax.legend(loc="lower left", fontsize=7)
    if path is not None:
        fig.savefig(path, dpi=150, bbox_inches="tight", format="png")
    return fig


class Calibration:
    """The consistency flag scored against ground truth; made by :func:`calibrate`.

    Attributes
    ----------
    steps : pandas.DataFrame
        One row per (frame, object) of the consistency table: ``frame``, ``object``,
        ``truth_object`` (the truth label matched to the object; ``<NA>`` when none),
        ``truth_iou`` (A's object against it; 0 without a match; NaN when every pixel of the
        object is ignored, and the step is then not scored), and with ``truth_b``
        ``best_segment``, ``truth_iou_b`` (B's best segment against the same truth object; NaN
        without a truth object), then ``failure`` and ``scored``.
    curves : pandas.DataFrame
        One row per (column, min_frames, threshold): ``flagged``, ``tp``, ``fp``, ``fn``, ``tn``,
        ``precision``, ``recall``, ``f1``, on the scored steps.
    summary : pandas.DataFrame
        One row per (column, min_frames): ``average_precision``, the best threshold by F1 with its
        counts and rates, and the paper's 0.33 (its rates at this min_frames).
    best : OperatingPoint or None
        The best (column, threshold, min_frames) by F1 over all curves (ties: the higher
        precision, then the shorter run, then the lower threshold); None without failures, when
        there is nothing to find. Its counts come from :meth:`Consistency.review_list`.
    paper : dict of str to OperatingPoint
        Per column, the paper's 0.33 over 5 frames.
    missed : pandas.DataFrame
        Truth objects (``frame``, ``truth_object``, ``best_iou``) that no object of A matches
        with IoU of at least ``failure_below``: failures of A that have no step of their own, so
        no flag can find them.
    failure_below : float
        The truth IoU below which a step is a failure.
    consistency : Consistency
        The consistency analysis that was scored.
    """

    def __init__(self, *, consistency, steps, curves, summary, best, paper, missed, settings):
        self.consistency = consistency
        self.steps = steps
        self.curves = curves
        self.summary = summary
        self.best = best
        self.paper = paper
        self.missed = missed
        self.settings = settings
        self.failure_below = settings["failure_below"]

    def __repr__(self):
        best = self.best.describe() if self.best else "no operating point"
        return (
            f"<Calibration: {self.n_scored} scored steps, {self.n_failures} failures; best {best}>"
        )

    def __str__(self):
        """A readable summary: what was scored, and how the paper's and the best flag fare."""

        def steps(count):
            return "1 step" if count == 1 else f"{count} steps"

        truth = "A's objects or B's segments" if self.settings["with_truth_b"] else "A's objects"
        lines = [
            f"{steps(self.n_scored)} scored against the ground truth, {self.n_failures} of them "
            f"failures ({truth} cover their truth object with IoU below {self.failure_below:g})"
        ]
        paper = self.paper.get("max_consistency")
        if paper is not None:
            lines.append(f"  paper 0.33 / 5: {paper.describe()}")
        if self.best is not None:
            lines.append(f"  best by F1: {self.best.describe()}")
        else:
            lines.append("  no failures, so no flag to choose")
        return "\n".join(lines)

    @property
    def n_scored(self) -> int:
        """The number of steps with a truth IoU."""
        return int(self.steps["scored"].sum())

    @property
    def n_failures(self) -> int:
        """The number of scored steps that are failures."""
        return int(self.steps["failure"].sum())

    def to_pandas(self):
        """The curves: one row per (column, min_frames, threshold) with counts and rates."""
        return self.curves.copy()

    def average_precision(self, column="max_consistency", min_frames=1) -> float:
        """The average precision of one column at one run length (see the module docstring)."""
        rows = self.summary[
            (self.summary["column"] == column) & (self.summary["min_frames"] == min_frames)
        ]
        if rows.empty:
            raise KeyError(f"no curve for column {column!r} at min_frames={min_frames}")
        return float(rows["average_precision"].iloc[0])

    def review_list(self, point: OperatingPoint | None = None):
        """The review list under an operating point (default: the calibrated best), with truth.

        :meth:`Consistency.review_list` at the point's threshold, run length and column, and per
        stretch ``n_scored`` and ``n_failures``: how many of its steps have a truth IoU, and how
        many of those failed. Stretches stay in the review order (longest first).
        """
        point = point or self.best
        if point is None:
            raise ValueError("no operating point: give one (the calibration found none)")
        stretches = self.consistency.review_list(
            threshold=point.threshold, min_frames=point.min_frames, column=point.column
        )
        positions = _positions(self.consistency)
        row_order, begin, end = _stretch_blocks(self.consistency, positions, stretches)
        out = stretches.copy()
        for name, flag in (("n_scored", "scored"), ("n_failures", "failure")):
            counts = np.append(0, np.cumsum(self.steps[flag].to_numpy()[row_order]))
            out[name] = (counts[end] - counts[begin]).astype(np.int64)
        return out

    def write_csv(self, folder) -> dict[str, Path]:
        """Write the four tables as CSV files into the folder ``folder``, made if missing.

        ``folder`` names a folder, not a file: it receives ``calibration_curves.csv``,
        ``calibration_summary.csv``, ``calibration_steps.csv`` and ``calibration_missed.csv``,
        each under a temporary name first, then renamed, so no half-written file is left.

        Parameters
        ----------
        folder : str or path
            The folder to write into (created with its parents when missing).

        Returns
        -------
        dict of str to Path
            The path of each file by table name (``"curves"``, ``"summary"``, ...).
        """
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        written = {}
        for name, table in (
            ("curves", self.curves),
            ("summary", self.summary),
            ("steps", self.steps),
            ("missed", self.missed),
        ):
            path = folder / f"calibration_{name}.csv"
            with atomic_path(path) as tmp:
                table.to_csv(tmp, index=False)
            written[name] = path
        return written

    def plot(self, path=None, **options):
        """The precision-recall figure; see :func:`plot_precision_recall`."""
        return plot_precision_recall(self, path, **options)


def _fit_axes(ax) -> None:
    """Limits that hold every line and marker drawn, with a margin, inside [0, 1.02]."""
    xs, ys = [], []
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=np.float64)
        y = np.asarray(line.get_ydata(), dtype=np.float64)
        if line.get_transform() is ax.transData:  # not the horizontal line across the axes
            xs.append(x[np.isfinite(x)])
        ys.append(y[np.isfinite(y)])
    xs = np.concatenate(xs) if xs else np.zeros(0)
    ys = np.concatenate(ys) if ys else np.zeros(0)
    for values, set_limits in ((xs, ax.set_xlim), (ys, ax.set_ylim)):
        if not values.size:
            set_limits(0, 1.02)
            continue
        low, high = float(values.min()), float(values.max())
        margin = max(0.02, 0.06 * (high - low))
        set_limits(max(0.0, low - margin), min(1.02, high + margin))


def _positions(consistency):
    """The frame position (0..T-1) of every row of the consistency table."""
    numbers = np.asarray(consistency.frame_numbers)
    order = _sorted_frame_numbers(consistency)
    found = np.searchsorted(numbers[order], consistency.table["frame"].to_numpy())
    return order[found]


def _sorted_frame_numbers(consistency):
    numbers = np.asarray(consistency.frame_numbers)
    order = np.argsort(numbers, kind="stable")
    if numbers.size > 1 and np.any(np.diff(numbers[order]) == 0):
        raise ValueError("calibrate needs distinct frame numbers; the consistency repeats some")
    return order


def _stretch_blocks(consistency, positions, stretches):
    """Where each stretch of a review list lies among the table rows.

    Returns ``row_order`` (the table rows sorted by object, then frame position) and, per stretch,
    ``begin`` and ``end``: its rows are ``row_order[begin:end]``.
    """
    order = _sorted_frame_numbers(consistency)
    sorted_numbers = np.asarray(consistency.frame_numbers)[order]
    first = order[np.searchsorted(sorted_numbers, stretches["first_frame"].to_numpy())]
    last = order[np.searchsorted(sorted_numbers, stretches["last_frame"].to_numpy())]
    objects, stretch_objects = _common_keys(
        consistency.table["object"].to_numpy(), stretches["object"].to_numpy()
    )
    # rank the objects jointly, so that (object, position) is one sortable int64 key
    _, rank = np.unique(np.concatenate([objects, stretch_objects]), return_inverse=True)
    rank = rank.ravel().astype(np.int64)
    width = np.int64(len(consistency.frame_numbers) + 1)
    keys = rank[: objects.size] * width + positions
    row_order = np.argsort(keys, kind="stable")
    sorted_keys = keys[row_order]
    stretch_rank = rank[objects.size :]
    begin = np.searchsorted(sorted_keys, stretch_rank * width + first, side="left")
    end = np.searchsorted(sorted_keys, stretch_rank * width + last, side="right")
    return row_order, begin, end


def _flag_from_review(consistency, positions, column, threshold, min_frames):
    """Bool per table row: in :meth:`Consistency.review_list` under this operating point."""
    stretches = consistency.review_list(threshold=threshold, min_frames=min_frames, column=column)
    row_order, begin, end = _stretch_blocks(consistency, positions, stretches)
    n = len(consistency.table)
    marks = np.zeros(n + 1, dtype=np.int64)
    np.add.at(marks, begin, 1)
    np.add.at(marks, end, -1)
    flagged = np.zeros(n, dtype=bool)
    flagged[row_order] = np.cumsum(marks[:-1]) > 0
    return flagged


def _operating_point(consistency, positions, scored, failure, column, threshold, min_frames):
    flag = _flag_from_review(consistency, positions, column, threshold, min_frames)[scored]
    fail = failure[scored]
    tp = int(np.count_nonzero(flag & fail))
    fp = int(np.count_nonzero(flag & ~fail))
    fn = int(np.count_nonzero(~flag & fail))
    tn = int(np.count_nonzero(~flag & ~fail))
    return OperatingPoint.from_counts(column, threshold, min_frames, tp, fp, fn, tn)


def _truth_steps(
    consistency, positions, fo_a, fo_b, *, match, background_truth, ignored, failure_below
):
    """The steps table of :class:`Calibration`: truth object, truth IoUs, failure, scored."""
    pd = _pandas()
    numbers_ = np.asarray(consistency.frame_numbers)
    table = consistency.table
    (objects,) = _common_keys(table["object"].to_numpy())
    keys = pd.DataFrame({"position": positions, "label": objects})
    pairs = _pair_table(fo_a, consistency.background_a, background_truth, ignored)
    if match == "id":
        chosen = pairs[pairs["label"] == pairs["truth"]]
    else:
        chosen = _best_by_key(pairs, ["position", "label"])
    present = _present_labels(fo_a, consistency.background_a)
    extra = _row_of(present, keys, ["position", "label"])
    if np.any(extra < 0):
        first = present.iloc[int(np.flatnonzero(extra < 0)[0])]
        raise ValueError(
            f"a does not hold the objects the consistency was computed on: in frame "
            f"{numbers_[int(first['position'])]} a has object {first['label']}, which the "
            "consistency table does not have"
        )
    counted = _row_of(keys, present, ["position", "label"]) >= 0
    pair = _row_of(keys, chosen, ["position", "label"])
    has_truth = (pair >= 0) & counted
    truth_iou = np.where(has_truth, _take(chosen["iou"].to_numpy(), pair, 0.0), 0.0)
    truth_iou[~counted] = np.nan
    truth_labels = _take(chosen["truth"].to_numpy(), pair, 0)

    result = {
        "frame": table["frame"].to_numpy(),
        "object": table["object"].to_numpy(),
        "truth_object": _nullable_labels(truth_labels, has_truth),
        "truth_iou": truth_iou,
    }
    failure = truth_iou < failure_below
    if fo_b is not None:
        pairs_b = _pair_table(fo_b, consistency.background_b, background_truth, ignored)
        best_segment = table["best_segment"]
        has_segment = best_segment.notna().to_numpy()
        segments = np.zeros(len(table), dtype=np.asarray(fo_b.pairs_a).dtype)
        segments[has_segment] = best_segment[has_segment].to_numpy()
        segments, wanted_truth = _common_keys(segments, np.where(has_truth, truth_labels, 0))
        wanted = pd.DataFrame({"position": positions, "label": segments, "truth": wanted_truth})
        pair_b = _row_of(wanted, pairs_b, ["position", "label", "truth"])
        iou_b = _take(pairs_b["iou"].to_numpy(), pair_b, 0.0)
        iou_b = np.where(has_truth, np.where(has_segment, iou_b, 0.0), np.nan)
        result["best_segment"] = best_segment.to_numpy()
        result["truth_iou_b"] = iou_b
        failure = failure | (iou_b < failure_below)
    scored = ~np.isnan(truth_iou)
    result["failure"] = failure & scored
    result["scored"] = scored
    return pd.DataFrame(result)


def _curves(table, positions, scored, failure, *, columns, run_lengths, grid):
    """The curves and the summary of :class:`Calibration`, on the scored steps."""
    pd = _pandas()
    (objects,) = _common_keys(table["object"].to_numpy())
    # the stretch consistency needs the rows sorted by (object, position)
    order = np.lexsort((positions, objects))
    curve_parts, summary_rows = [], []
    for column in columns:
        values = table[column].to_numpy(dtype=np.float64)[order]
        for m in run_lengths:
            score = np.empty(len(table))
            score[order] = stretch_consistency(values, objects[order], positions[order], m)
            score, fail = score[scored], failure[scored]
            curve = _curve(score, fail, grid)
            part = pd.DataFrame({"column": column, "min_frames": m, **curve})
            curve_parts.append(part)
            best = _best_row(part) if fail.any() else None
            paper = _counts_at(score, fail, PAPER_THRESHOLD)
            summary_rows.append(
                {
                    "column": column,
                    "min_frames": m,
                    "n_scored": int(score.size),
                    "n_failures": int(fail.sum()),
                    "average_precision": average_precision(score, fail),
                    "best_threshold": np.nan if best is None else float(best["threshold"]),
                    "best_precision": np.nan if best is None else float(best["precision"]),
                    "best_recall": np.nan if best is None else float(best["recall"]),
                    "best_f1": np.nan if best is None else float(best["f1"]),
                    "paper_precision": paper.precision,
                    "paper_recall": paper.recall,
                    "paper_f1": paper.f1,
                }
            )
    return pd.concat(curve_parts, ignore_index=True)[list(_CURVE_COLUMNS)], pd.DataFrame(
        summary_rows
    )


# --------------------------------------------------------------------------------------------
# calibrate()
# --------------------------------------------------------------------------------------------


def calibrate(
    consistency: Consistency,
    truth: Any,
    *,
    a: Any = None,
    b: Any = None,
    truth_b: Any = None,
    failure_below: float = 0.5,
    match: str = "best",
    truth_foreground: int | Sequence[int] | None = None,
    ignore_truth: int | Iterable[int] = (),
    background_truth: int = 0,
    truth_min_size: int = 0,
    min_frames: int | Iterable[int] = DEFAULT_MIN_FRAMES,
    thresholds: Iterable[float] | None = None,
    columns: str | Iterable[str] = COLUMNS,
    threads: int | None = None,
) -> Calibration:
    """Score the consistency flag against ground truth: does low consistency find the failures?

    Parameters
    ----------
    consistency : Consistency
        The analysis of A against B (from :func:`segconsist.consistency` or a comparison).
    truth : folder, file, array, iterable of frames, FrameSource or FrameOverlaps
        Ground truth for the objects of A, one frame per frame of the consistency (label images;
        or masks cut into objects with ``truth_foreground``). Paths and FrameSources are opened
        with :func:`segconsist.io.open_frames` and read at the consistency's frame numbers;
        arrays and iterables frame by frame. A FrameOverlaps is taken as the tables of A against
        the truth, already computed (then ``a`` is not needed; leave ignored truth values out
        with the kernel's ``ignore_b``, so that they count in no area).
    a : same kinds as ``truth``
        The frames of A that the consistency was computed on (the same object ids); needed
        unless ``truth`` is a FrameOverlaps.
    b : same kinds as ``truth``, optional
        The frames of B; needed with ``truth_b`` unless it is a FrameOverlaps.
    truth_b : same kinds as ``truth``, optional
        Ground truth to judge B by; it must label the objects with the same ids as ``truth``
        (usually it is the same ground truth). With it, B's best segment for each step is scored
        against the truth object matched to A's object, and a step also fails when B failed.
        Without it only A's failures count, and a flag raised by a failure of B is a false alarm.
    failure_below : float, optional
        A step is a failure when a truth IoU is below this. Default 0.5.
    match : {"best", "id"}, optional
        How an object of A finds its truth object in a frame. ``"best"`` (default): the truth
        object with the highest IoU with it in that frame (ties: the lowest label), so truth ids
        need not persist or agree with A's. ``"id"``: the truth object with the same label.
        Either way an object of A without a truth object has truth IoU 0 (a false object of A is
        a failure).
    truth_foreground : int or sequence of int, optional
        When given, the truth frames are not labels but classes: the pixels with these values are
        cut into 8-connected components, one object each (e.g. 255 in CDnet ground truth; needs
        scipy). Only with ``match="best"``.
    ignore_truth : int or sequence of int, optional
        Truth values whose pixels are left out of every count (CDnet: 85 outside the region of
        interest, 170 unknown motion). A step whose object lies wholly on them is not scored.
    background_truth : int, optional
        The truth label that is "no object". Default 0.
    truth_min_size : int, optional
        With ``truth_foreground``: components of fewer pixels are dropped. Default 0.
    min_frames : int or sequence of int, optional
        The run lengths to score. Default ``(1, 2, 3, 5, 8, 12)``.
    thresholds : sequence of float, optional
        The threshold grid; every value of the stretch consistency that occurs is added to it.
        Default 0, 0.01, ..., 1.
    columns : str or sequence of str, optional
        The consistency columns to score. Default all four (:data:`COLUMNS`).
    threads : int, optional
        Threads for the kernel.

    Returns
    -------
    Calibration

    Raises
    ------
    TypeError
        If an argument has the wrong type, or the frames needed for the truth IoUs are missing.
    ValueError
        If an option is out of range, a source lacks a frame of the consistency, or ``a`` holds
        objects the consistency does not have.

    Notes
    -----
    Only steps (frames where A has an object) are scored: a truth object that A misses entirely
    has no step and no flag; those are listed in :attr:`Calibration.missed`. The flag at
    threshold t and run length m is "not in a good stretch"; the curves use the stretch
    consistency of the module docstring, and the operating points reported are recomputed with
    :meth:`Consistency.review_list`.

    Examples
    --------
    >>> cal = segconsist.calibrate(c, "gt/", a="tracks/", match="best")  # doctest: +SKIP
    >>> cal.best.describe()  # doctest: +SKIP
    """
    _pandas()  # fail early, with the install hint, before reading any frame
    if not isinstance(consistency, Consistency):
        raise TypeError(f"consistency must be a Consistency, got {type(consistency).__name__}")
    failure_below = _check_fraction(failure_below, "failure_below")
    if match not in ("best", "id"):
        raise ValueError(f"match must be 'best' or 'id', got {match!r}")
    foreground = (
        None if truth_foreground is None else _labels_list(truth_foreground, "truth_foreground")
    )
    if foreground is not None and match == "id":
        raise ValueError("truth_foreground numbers its components anew: use match='best'")
    ignore = _labels_list(ignore_truth, "ignore_truth")
    (background_truth,) = _labels_list(background_truth, "background_truth")
    if isinstance(truth_min_size, bool) or not isinstance(
        truth_min_size, (numbers.Integral, np.integer)
    ):
        raise TypeError(f"truth_min_size must be an integer, got {truth_min_size!r}")
    run_lengths = _check_min_frames(min_frames)
    columns = _check_columns(columns)
    grid = _check_thresholds(thresholds)

    numbers_ = np.asarray(consistency.frame_numbers)
    positions = _positions(consistency)
    options = dict(
        foreground=foreground, ignore=ignore, min_size=int(truth_min_size), threads=threads
    )
    ignored = (IGNORED,) if foreground is not None and ignore else ignore
    fo_a = truth_overlaps(truth, a, numbers_, who="A", options=options)

    fo_b = None
    if truth_b is not None:
        fo_b = truth_overlaps(truth_b, b, numbers_, who="B", options=options)
    steps = _truth_steps(
        consistency,
        positions,
        fo_a,
        fo_b,
        match=match,
        background_truth=background_truth,
        ignored=ignored,
        failure_below=failure_below,
    )
    scored = steps["scored"].to_numpy()
    failure = steps["failure"].to_numpy()
    curves, summary = _curves(
        consistency.table,
        positions,
        scored,
        failure,
        columns=columns,
        run_lengths=run_lengths,
        grid=grid,
    )

    best_row = _best_row(curves) if failure.any() else None
    best = None
    if best_row is not None:
        best = _operating_point(
            consistency,
            positions,
            scored,
            failure,
            str(best_row["column"]),
            float(best_row["threshold"]),
            int(best_row["min_frames"]),
        )
        if (best.tp, best.fp, best.fn, best.tn) != tuple(
            int(best_row[k]) for k in ("tp", "fp", "fn", "tn")
        ):  # pragma: no cover - the stretch consistency and review_list disagree: a bug
            raise RuntimeError(
                f"internal error: the curve and Consistency.review_list disagree at {best}"
            )
    paper = {
        column: _operating_point(
            consistency, positions, scored, failure, column, PAPER_THRESHOLD, PAPER_MIN_FRAMES
        )
        for column in columns
    }
    missed = _missed(
        fo_a, numbers_, consistency.background_a, background_truth, ignored, failure_below
    )
    settings = dict(
        failure_below=failure_below,
        match=match,
        min_frames=run_lengths,
        columns=columns,
        with_truth_b=truth_b is not None,
    )
    return Calibration(
        consistency=consistency,
        steps=steps,
        curves=curves,
        summary=summary,
        best=best,
        paper=paper,
        missed=missed,
        settings=settings,
    )


def _row_of(left, right, on):
    """Per row of ``left``, the position of the row of ``right`` with the same ``on`` keys
    (-1 where there is none); ``right`` has at most one row per key."""
    right = right[on].reset_index(drop=True)
    right["_row"] = np.arange(len(right), dtype=np.int64)
    merged = left[on].reset_index(drop=True).merge(right, how="left", on=on)
    return merged["_row"].fillna(-1).to_numpy(dtype=np.int64)


def _take(values, rows, fill):
    """``values[rows]``, with ``fill`` where ``rows`` is -1."""
    out = np.full(rows.shape, fill, dtype=values.dtype)
    found = rows >= 0
    out[found] = values[rows[found]]
    return out


def _nullable_labels(labels, has):
    """Labels as a pandas nullable integer array, missing where not ``has``."""
    pd = _pandas()
    if labels.dtype == object:
        return pd.array(np.where(has, labels, None), dtype=object)
    return pd.arrays.IntegerArray(np.where(has, labels, 0).astype(np.int64), ~has)


def _present_labels(fo, background_a):
    """(position, label) of every object of A with counted pixels in a frame."""
    pd = _pandas()
    labels = np.asarray(fo.labels_a)
    keep = labels != background_a
    (label,) = _common_keys(labels[keep])
    return pd.DataFrame({"position": np.asarray(fo.label_frames_a)[keep], "label": label})


def _missed(fo, numbers_, background_a, background_truth, ignored, failure_below):
    """Truth objects that no object of A matches with IoU >= failure_below."""
    pd = _pandas()
    labels_b = np.asarray(fo.labels_b)
    keep = labels_b != background_truth
    if ignored:
        keep &= ~np.isin(labels_b, list(ignored))
    (truth,) = _common_keys(labels_b[keep])
    objects = pd.DataFrame({"position": np.asarray(fo.label_frames_b)[keep], "truth": truth})
    pairs = _pair_table(fo, background_a, background_truth, ignored)
    best = pairs.groupby(["position", "truth"], as_index=False)["iou"].max()
    merged = objects.merge(best, how="left", on=["position", "truth"])
    merged["iou"] = merged["iou"].fillna(0.0)
    merged = merged[merged["iou"] < failure_below]
    return pd.DataFrame(
        {
            "frame": numbers_[merged["position"].to_numpy(dtype=np.int64)],
            "truth_object": merged["truth"].to_numpy(),
            "best_iou": merged["iou"].to_numpy(dtype=np.float64),
        }
    )
