"""Drop-ins for ``stardist.matching``: ``matching`` and ``matching_dataset``.

Same arguments, same result fields, same numbers as stardist 0.9.2
(``stardist/matching.py``), computed from :func:`segconsist.overlap` instead of a dense
(max_true + 1) x (max_pred + 1) overlap matrix and a dense assignment problem.

Conventions of the original that are kept:

* label 0 is background; every other label present is one object (ids need not be
  sequential);
* scores are float32 (``iou``: intersection / union, ``iot``: intersection / true area,
  ``iop``: intersection / predicted area, areas including the background overlap), and
  the threshold test ``score >= thresh`` is made in float32, so an IoU a hair below
  ``thresh`` that rounds to it in float32 counts as a match;
* the assignment maximises the number of pairs at or above the threshold first and the
  sum of all assigned scores second (stardist's cost ``-(s >= t) - s / (2 n)``),
  with ``n = min(n_true, n_pred)``;
* ``thresh=None`` means 0, and a sequence of thresholds gives a tuple of results;
* the float32/Python-float types of the fields (``mean_matched_score`` is a numpy
  float32 when there was a match, a Python ``0.0`` otherwise, ...).

``report_matches=True`` also gives ``matched_pairs``, ``matched_scores`` and
``matched_tps``. Like the original, these hold ``min(n_true, n_pred)`` pairs, including
pairs below the threshold. Pairs of objects that do not overlap at all (score 0) are
filled in deterministically (leftover true and predicted objects paired in increasing
label order); stardist gets them from whatever its dense solver happens to return, so
those zero-score filler pairs may differ. So may the pairs chosen where two assignments
are exactly equally good (two objects with bit-identical scores against a third): the
counts then agree, and the float32 score sums may differ in the last bit.

Where stardist fails, this does not: labels above 2**31 or sparse huge ids (its
relabelling allocates ``max_label + 1`` entries), tens of thousands of objects (its
overlap and cost matrices are dense).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from .. import overlap as _overlap
from .. import overlap_frames
from .._tracking.assignment import SparseAssignment, ThresholdMatching, fill_leftovers

__all__ = ["matching", "matching_dataset", "matching_criteria"]

matching_criteria = ("iou", "iot", "iop")

_EXPECTED_KEYS = (
    "criterion",
    "thresh",
    "fp",
    "tp",
    "fn",
    "precision",
    "recall",
    "accuracy",
    "f1",
    "n_true",
    "n_pred",
    "mean_true_score",
    "mean_matched_score",
    "panoptic_quality",
)


def _check_labels(y, name):
    message = f"{name} must be an array of non-negative integers."
    if not (isinstance(y, np.ndarray) and np.issubdtype(y.dtype, np.integer)):
        raise ValueError(message)
    if len(y) and y.min() < 0:
        raise ValueError(message)


def _safe_divide(x, y, eps=1e-10):
    # stardist's rule: 0 where the denominator is (numerically) zero, else x / y with
    # numpy scalar semantics (a float32 numerator stays float32).
    return x / y if np.abs(y) > eps else 0.0


def _ratio(tp, denominator):
    return tp / denominator if tp > 0 else 0


class _Scores:
    """The scores of one image pair: every overlapping (true, pred) object pair."""

    __slots__ = (
        "true_labels",
        "pred_labels",
        "rows",
        "cols",
        "scores32",
        "scores64",
        "_assignment",
        "_threshold_matching",
    )

    def __init__(self, table, criterion):
        labels_t, labels_p = table.labels_a, table.labels_b
        # Background (label 0) is the first label when present.
        skip_t = 1 if len(labels_t) and labels_t[0] == 0 else 0
        skip_p = 1 if len(labels_p) and labels_p[0] == 0 else 0
        self.true_labels = labels_t[skip_t:]
        self.pred_labels = labels_p[skip_p:]
        keep = (table.index_a >= skip_t) & (table.index_b >= skip_p)
        inter = table.intersections[keep]
        area_t = table.areas_a[table.index_a[keep]]
        area_p = table.areas_b[table.index_b[keep]]
        if criterion == "iou":
            denominator = area_t + area_p - inter
        elif criterion == "iot":
            denominator = area_t
        else:
            denominator = area_p
        self.scores64 = inter / denominator
        self.scores32 = self.scores64.astype(np.float32)
        self.rows = table.index_a[keep] - skip_t
        self.cols = table.index_b[keep] - skip_p
        self._assignment = None
        self._threshold_matching = None

    def assignment(self):
        """The overlap graph's components, shared by every threshold."""
        if self._assignment is None:
            self._assignment = SparseAssignment(self.rows, self.cols)
        return self._assignment

    def threshold_matching(self):
        """The passing pairs of an optimal assignment, shared by every threshold."""
        if self._threshold_matching is None:
            self._threshold_matching = ThresholdMatching(self.rows, self.cols)
        return self._threshold_matching


def _match_one(sc, thr, criterion, report_matches, exact):
    n_true, n_pred = len(sc.true_labels), len(sc.pred_labels)
    n_matched = min(n_true, n_pred)
    not_trivial = n_matched > 0
    scores = sc.scores64 if exact else sc.scores32
    if exact:
        zero_passes = 0.0 >= thr
    else:
        zero_passes = bool(np.float32(0.0) >= np.float32(thr))
    if not_trivial:
        passes = scores >= (thr if exact else np.float32(thr))
        # stardist's cost, restricted to overlapping pairs. When a zero score already
        # passes the threshold every pair gains the same 1, which changes nothing.
        tie_break = (scores / (2 * n_matched)).astype(np.float64)
        costs = -tie_break if zero_passes else -passes.astype(np.float64) - tie_break
        if not (zero_passes or report_matches):
            # Only the passing pairs count: most are forced, no assignment needed.
            chosen = sc.threshold_matching().passing(passes, costs)
        else:
            chosen = sc.assignment().solve(costs)
        if zero_passes:
            # Every assigned pair, fillers included, is a true positive.
            rows, cols = fill_leftovers(sc.rows[chosen], sc.cols[chosen], n_true, n_pred)
            pair_scores = np.zeros(len(rows), scores.dtype)
            pair_scores[np.searchsorted(rows, sc.rows[chosen])] = scores[chosen]
            match_ok = np.ones(len(rows), bool)
        else:
            rows, cols = sc.rows[chosen], sc.cols[chosen]
            pair_scores = scores[chosen]
            match_ok = passes[chosen]
        # np.count_nonzero's return type (a numpy integer under numpy 2) decides the
        # precision of mean_matched_score, so it is kept as the original has it.
        tp = np.count_nonzero(match_ok)
        sum_matched_score = np.sum(pair_scores[match_ok])
        if exact:
            tp, sum_matched_score = int(tp), float(sum_matched_score)
    else:
        tp = 0
        sum_matched_score = 0.0
    fp = n_pred - tp
    fn = n_true - tp

    stats = dict(
        criterion=criterion,
        thresh=thr,
        fp=fp,
        tp=tp,
        fn=fn,
        precision=_ratio(tp, tp + fp),
        recall=_ratio(tp, tp + fn),
        accuracy=_ratio(tp, tp + fp + fn),
        f1=_ratio(2 * tp, 2 * tp + fp + fn),
        n_true=n_true,
        n_pred=n_pred,
        mean_true_score=_safe_divide(sum_matched_score, n_true),
        mean_matched_score=_safe_divide(sum_matched_score, tp),
        panoptic_quality=_safe_divide(sum_matched_score, tp + fp / 2 + fn / 2),
    )
    # Same field order as stardist's namedtuple.
    stats = {k: stats[k] for k in _EXPECTED_KEYS}
    if report_matches:
        if not_trivial:
            if not zero_passes:
                # The dense solver returns min(n_true, n_pred) pairs; complete ours.
                all_rows, all_cols = fill_leftovers(rows, cols, n_true, n_pred)
                all_scores = np.zeros(len(all_rows), scores.dtype)
                all_scores[np.searchsorted(all_rows, rows)] = pair_scores
                rows, cols, pair_scores = all_rows, all_cols, all_scores
                match_ok = pair_scores >= (thr if exact else np.float32(thr))
            true_ids = sc.true_labels[rows].tolist()
            pred_ids = sc.pred_labels[cols].tolist()
            stats.update(
                matched_pairs=tuple(zip(map(int, true_ids), map(int, pred_ids))),
                matched_scores=tuple(pair_scores.tolist() if exact else pair_scores),
                matched_tps=tuple(int(i) for i in np.flatnonzero(match_ok)),
            )
        else:
            stats.update(matched_pairs=(), matched_scores=(), matched_tps=())
    return namedtuple("Matching", stats.keys())(*stats.values())


def _thresholds(thresh):
    if thresh is None:
        thresh = 0
    if np.isscalar(thresh):
        return float(thresh), True
    return [float(t) for t in thresh], False


def _table(y_true, y_pred):
    _check_labels(y_true, "y_true")
    _check_labels(y_pred, "y_pred")
    if y_true.shape != y_pred.shape:
        raise ValueError(
            f"y_true ({y_true.shape}) and y_pred ({y_pred.shape}) have different shapes"
        )
    return _overlap(y_true, y_pred)


def _check_criterion(criterion):
    if criterion not in matching_criteria:
        raise ValueError(f"Matching criterion '{criterion}' not supported.")


def _matching_from_table(table, thresh, criterion, report_matches, exact):
    thresholds, single = _thresholds(thresh)
    sc = _Scores(table, criterion)
    if single:
        return _match_one(sc, thresholds, criterion, bool(report_matches), exact)
    return tuple(_match_one(sc, t, criterion, bool(report_matches), exact) for t in thresholds)


def matching(y_true, y_pred, thresh=0.5, criterion="iou", report_matches=False, *, exact=False):
    """Detection / instance-segmentation scores of a predicted label image.

    A drop-in for ``stardist.matching.matching`` (stardist 0.9.2): the same fields with
    the same values, from one contingency table instead of dense matrices.

    Parameters
    ----------
    y_true, y_pred : ndarray of int
        Ground-truth and predicted label images of the same shape; 0 is background,
        every other label present is an object. Labels must be non-negative.
    thresh : float or sequence of float, optional
        Threshold on the criterion for a pair to count as a match (default 0.5).
        A sequence gives a tuple of results, one per threshold. ``None`` means 0.
    criterion : {"iou", "iot", "iop"}, optional
        Intersection over union, over the true object's area, or over the predicted
        object's area.
    report_matches : bool, optional
        Also return ``matched_pairs`` (true label, predicted label), ``matched_scores``
        and ``matched_tps`` (positions in ``matched_pairs`` that are true positives).
        As in stardist these include assigned pairs below the threshold.
    exact : bool, optional
        stardist computes scores in float32 and compares them with the threshold in
        float32 (so 0.69999999 counts as reaching 0.7). ``False`` (default) keeps that;
        ``True`` computes and compares scores in float64 and returns Python floats.

    Returns
    -------
    Matching
        A namedtuple with fields criterion, thresh, fp, tp, fn, precision, recall,
        accuracy, f1, n_true, n_pred, mean_true_score, mean_matched_score,
        panoptic_quality (and matched_pairs, matched_scores, matched_tps when
        ``report_matches``), or a tuple of them for a sequence of thresholds.

    Raises
    ------
    ValueError
        If an image is not an integer ndarray with non-negative labels, the shapes
        differ, or the criterion is unknown.

    Notes
    -----
    The assignment is stardist's (maximum number of pairs at or above the threshold,
    then maximum sum of assigned scores) solved with ``linear_sum_assignment`` on the
    connected components of the overlap graph only, so its cost grows with the number of
    overlapping pairs rather than with ``n_true * n_pred``. Without ``report_matches``
    only the components where an object has two pairs at or above the threshold are
    solved; elsewhere every optimum takes all passing pairs. With ``criterion="iou"`` and
    a threshold above 0.5 that is every component, so no assignment is solved at all.
    Pairs with zero overlap that stardist assigns to fill up ``min(n_true, n_pred)``
    pairs are reported deterministically here; they never count as true positives
    unless ``thresh <= 0``.

    References
    ----------
    .. [1] stardist 0.9.2, ``stardist.matching.matching``.
    .. [2] A. Kirillov et al., "Panoptic Segmentation", CVPR 2019 (panoptic quality).

    Examples
    --------
    >>> y_true = np.zeros((100, 100), np.uint16)
    >>> y_true[10:20, 10:20] = 1
    >>> y_pred = np.roll(y_true, 5, axis=0)
    >>> int(matching(y_true, y_pred).tp)  # IoU 50/150
    0
    >>> int(matching(y_true, y_pred, thresh=0.3).tp)
    1
    """
    table = _table(y_true, y_pred)
    _check_criterion(criterion)
    return _matching_from_table(table, thresh, criterion, report_matches, exact)


def _progress(iterable, show_progress, total=None):
    if not show_progress:
        return iterable
    try:
        from tqdm import tqdm
    except ImportError:  # the bar is a courtesy, not a dependency
        return iterable
    kwargs = {"total": int(show_progress)} if int(show_progress) > 1 else {}
    if total is not None and "total" not in kwargs:
        kwargs["total"] = total
    return tqdm(iterable, **kwargs)


def _tables(y_true, y_pred, parallel):
    """One table per image pair; equal-shaped stacks go to the kernel in one call."""

    pairs = list(zip(y_true, y_pred))
    for t, p in pairs:
        _check_labels(t, "y_true")
        _check_labels(p, "y_pred")
        if t.shape != p.shape:
            raise ValueError(f"y_true ({t.shape}) and y_pred ({p.shape}) have different shapes")
    kinds = {(t.shape, t.dtype, p.dtype) for t, p in pairs}
    if len(pairs) > 1 and len(kinds) == 1:
        frames = overlap_frames(
            [t for t, _ in pairs], [p for _, p in pairs], threads=None if parallel else 1
        )
        return list(frames)
    return [_overlap(t, p) for t, p in pairs]


def matching_dataset(
    y_true,
    y_pred,
    thresh=0.5,
    criterion="iou",
    by_image=False,
    show_progress=True,
    parallel=False,
    *,
    exact=False,
):
    """Matching scores accumulated over a dataset of label images.

    A drop-in for ``stardist.matching.matching_dataset`` (stardist 0.9.2), with the same
    accumulation: counts are summed over images; with ``by_image=False`` the ratios are
    recomputed from the summed counts and the summed matched scores (each image's
    ``mean_true_score * n_true``, in float32 as stardist does); with ``by_image=True``
    the per-image ratios are averaged.

    Parameters
    ----------
    y_true, y_pred : sequence of ndarray of int
        Ground-truth and predicted label images, pairwise of equal shape.
    thresh : float or sequence of float, optional
        As in :func:`matching`.
    criterion : {"iou", "iot", "iop"}, optional
        As in :func:`matching`.
    by_image : bool, optional
        Average the per-image ratios instead of pooling the counts.
    show_progress : bool or int, optional
        Show a tqdm progress bar if tqdm is installed (an int > 1 is the total).
    parallel : bool, optional
        Count the tables of equally shaped images on all cores (the original uses a
        thread pool); the result does not depend on it.
    exact : bool, optional
        As in :func:`matching`.

    Returns
    -------
    DatasetMatching
        A namedtuple with the fields of :func:`matching` plus ``by_image``, or a tuple of
        them for a sequence of thresholds.

    Raises
    ------
    ValueError
        If the sequences differ in length, or as in :func:`matching`.

    References
    ----------
    .. [1] stardist 0.9.2, ``stardist.matching.matching_dataset``.
    """
    if len(y_true) != len(y_pred):
        raise ValueError("y_true and y_pred must have the same length.")
    _check_criterion(criterion)
    single = bool(np.isscalar(thresh))
    thresholds = (thresh,) if single else thresh
    tables = _tables(y_true, y_pred, parallel)
    stats_all = [
        _matching_from_table(table, thresholds, criterion, False, exact)
        for table in _progress(tables, show_progress, total=len(tables))
    ]

    n_images = len(stats_all)
    accumulate = [{} for _ in thresholds]
    for stats in stats_all:
        for acc, s in zip(accumulate, stats):
            for key, value in s._asdict().items():
                if key == "mean_true_score" and not by_image:
                    # back to the sum of matched scores, as stardist does
                    acc[key] = acc.setdefault(key, 0) + value * s.n_true
                elif isinstance(value, str):
                    acc.setdefault(key, 0)
                else:
                    acc[key] = acc.setdefault(key, 0) + value

    for thr, acc in zip(thresholds, accumulate):
        if set(acc) != set(_EXPECTED_KEYS):
            # stardist raises this too, e.g. for an empty dataset
            raise ValueError("unexpected keys")
        acc["criterion"] = criterion
        acc["thresh"] = thr
        acc["by_image"] = bool(by_image)
        if by_image:
            for key in (
                "precision",
                "recall",
                "accuracy",
                "f1",
                "mean_true_score",
                "mean_matched_score",
                "panoptic_quality",
            ):
                acc[key] /= n_images
        else:
            tp, fp, fn, n_true = acc["tp"], acc["fp"], acc["fn"], acc["n_true"]
            sum_matched_score = acc["mean_true_score"]
            acc.update(
                precision=_ratio(tp, tp + fp),
                recall=_ratio(tp, tp + fn),
                accuracy=_ratio(tp, tp + fp + fn),
                f1=_ratio(2 * tp, 2 * tp + fp + fn),
                mean_true_score=_safe_divide(sum_matched_score, n_true),
                mean_matched_score=_safe_divide(sum_matched_score, tp),
                panoptic_quality=_safe_divide(sum_matched_score, tp + fp / 2 + fn / 2),
            )
    results = tuple(namedtuple("DatasetMatching", acc.keys())(*acc.values()) for acc in accumulate)
    return results[0] if single else results
