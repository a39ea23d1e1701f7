"""Drop-ins for ``cellpose.metrics``: ``average_precision``, ``mask_ious``,
``aggregated_jaccard_index``.

Same arguments and numbers as cellpose 4.2.1.1 (``cellpose/metrics.py``), computed from
:func:`segconsist.overlap` instead of a dense (max_true + 1) x (max_pred + 1) overlap
matrix and a dense assignment problem.

Conventions of the original that are kept:

* label 0 is background; masks are addressed by label value, so the IoU matrix has a
  row for every id 1..max(masks_true) and a column for every id 1..max(masks_pred),
  present or not (absent ids have IoU 0);
* IoU is float64, intersection / union with the union taken over the full masks;
* the matching is stardist's: maximise the number of pairs with ``IoU >= th`` first and
  the sum of assigned IoUs second (cost ``-(iou >= th) - iou / (2 n_min)`` with
  ``n_min = min(max_true, max_pred)``);
* ``average_precision`` counts objects as ``len(np.unique(mask)) - 1`` (cellpose >= 4;
  cellpose 3 and older used ``mask.max()``), skips the matching when the predicted count
  is 0, and returns float32 arrays where two empty images give ``ap = nan``;
* a single array (not a ``list``) is one image; the thresholds may be a float, a list or
  an array.

Quirks of the original, matched by default, with the keyword that corrects them:

* ``count="unique"``: ``len(np.unique(m)) - 1`` undercounts by one an image without a
  background pixel. ``count="max"`` reproduces cellpose <= 3 (which counts absent ids as
  missed objects); ``count="labels"`` counts the non-zero labels present.
* with ``th <= 0`` every entry of the dense matrix passes, so the original counts
  ``min(max_true, max_pred)`` true positives, absent ids included; that is reproduced.

``mask_ious`` returns, like the original, a matched predicted label for
``min(max_true, max_pred)`` true ids. Ids with no overlapping partner are paired with
leftover predicted ids in increasing order (IoU 0); cellpose gets those from whatever
its dense solver returns, so they may differ (as may the choice between two exactly
equally good assignments); ``fill_unmatched=False`` reports 0 for them instead.
``aggregated_jaccard_index`` does not depend on them.
"""

from __future__ import annotations

import numpy as np

from .. import overlap as _overlap
from .._tracking.assignment import SparseAssignment, ThresholdMatching, fill_leftovers
from ._sizes import check_by_id

__all__ = ["average_precision", "mask_ious", "aggregated_jaccard_index"]


class _Pairs:
    """Overlapping (true, pred) object pairs of one image pair, with float64 IoU."""

    __slots__ = (
        "table",
        "true_ids",
        "pred_ids",
        "iou",
        "inter",
        "max_true",
        "max_pred",
        "_assignment",
        "_threshold_matching",
    )

    def __init__(self, masks_true, masks_pred):
        masks_true = np.asarray(masks_true)
        masks_pred = np.asarray(masks_pred)
        if masks_true.size != masks_pred.size:
            raise ValueError("masks_true.size != masks_pred.size")
        if masks_true.shape != masks_pred.shape:
            # cellpose only needs the same number of pixels (it flattens both)
            masks_true, masks_pred = masks_true.ravel(), masks_pred.ravel()
        table = _overlap(masks_true, masks_pred)
        self.table = table
        self.max_true = int(table.labels_a[-1]) if len(table.labels_a) else 0
        self.max_pred = int(table.labels_b[-1]) if len(table.labels_b) else 0
        if (
            len(table.labels_a)
            and table.labels_a[0] < 0
            or len(table.labels_b)
            and table.labels_b[0] < 0
        ):
            raise ValueError("cellpose masks must not hold negative labels")
        keep = (table.pairs_a != 0) & (table.pairs_b != 0)
        self.true_ids = table.pairs_a[keep].astype(np.int64)
        self.pred_ids = table.pairs_b[keep].astype(np.int64)
        self.inter = table.intersections[keep]
        union = table.areas_a[table.index_a[keep]] + table.areas_b[table.index_b[keep]] - self.inter
        self.iou = self.inter / union
        self._assignment = None
        self._threshold_matching = None

    def object_count(self, side, count):
        labels = self.table.labels_a if side == "true" else self.table.labels_b
        if count == "unique":
            return len(labels) - 1
        if count == "max":
            return int(labels[-1]) if len(labels) else 0
        return int(np.count_nonzero(labels))

    def _costs(self, th):
        """Stardist's cost of every overlapping pair, and whether a zero IoU passes."""
        n_min = min(self.max_true, self.max_pred)
        zero_passes = bool(0.0 >= th)
        passes = self.iou >= th
        tie_break = self.iou / (2 * n_min)
        costs = -tie_break if zero_passes else -passes.astype(np.float64) - tie_break
        return passes, costs, zero_passes

    def match(self, th):
        """The assignment of cellpose's ``_true_positive``/``mask_ious`` at threshold th.

        Returns the positions of the matched overlapping pairs and whether a zero IoU
        passes the threshold (then every one of the min(max_true, max_pred) assigned
        pairs is a true positive).
        """
        if min(self.max_true, self.max_pred) == 0 or len(self.iou) == 0:
            return np.zeros(0, np.intp), bool(0.0 >= th)
        _, costs, zero_passes = self._costs(th)
        if self._assignment is None:  # the same graph for every threshold
            self._assignment = SparseAssignment(self.true_ids, self.pred_ids)
        return self._assignment.solve(costs), zero_passes

    def true_positives(self, th):
        if bool(0.0 >= th):
            return min(self.max_true, self.max_pred)
        if min(self.max_true, self.max_pred) == 0 or len(self.iou) == 0:
            return 0
        # Only the passing pairs count: most are forced, no assignment needed.
        passes, costs, _ = self._costs(th)
        if self._threshold_matching is None:
            self._threshold_matching = ThresholdMatching(self.true_ids, self.pred_ids)
        return len(self._threshold_matching.passing(passes, costs))


_COUNTS = ("unique", "max", "labels")


def _check_count(count):
    if count not in _COUNTS:
        raise ValueError(f"count must be one of {_COUNTS}, got {count!r}")


def average_precision(masks_true, masks_pred, threshold=[0.5, 0.75, 0.9], *, count="unique"):  # noqa: B006 - the original's default
    """Average precision ``AP = TP / (TP + FP + FN)`` at IoU thresholds.

    A drop-in for ``cellpose.metrics.average_precision`` (cellpose 4.2.1.1).

    Parameters
    ----------
    masks_true, masks_pred : ndarray of int or list of ndarray of int
        Ground-truth and predicted masks (0 = background, 1, 2, ... = masks). A list is
        a set of images; anything else is one image.
    threshold : float, list of float or ndarray, optional
        IoU thresholds (default ``[0.5, 0.75, 0.9]``).
    count : {"unique", "max", "labels"}, optional
        How the objects of an image are counted: ``"unique"`` (default, cellpose >= 4:
        ``len(np.unique(mask)) - 1``), ``"max"`` (cellpose <= 3: ``mask.max()``), or
        ``"labels"`` (the number of non-zero labels present, correct also without a
        background pixel and with non-sequential ids).

    Returns
    -------
    ap, tp, fp, fn : ndarray of float32
        Shape (n_images, n_thresholds), or (n_thresholds,) for a single image.
        ``ap`` is nan where an image pair has no objects at all.

    Raises
    ------
    ValueError
        If the lists differ in length or an image pair differs in size.

    References
    ----------
    .. [1] cellpose 4.2.1.1, ``cellpose.metrics.average_precision``.
    .. [2] C. Stringer et al., "Cellpose: a generalist algorithm for cellular
       segmentation", Nature Methods 18, 100-106 (2021).

    Examples
    --------
    >>> t = np.zeros((8, 8), np.uint16); t[1:4, 1:4] = 1; t[5:8, 5:8] = 2
    >>> ap, tp, fp, fn = average_precision(t, t, threshold=[0.5])
    >>> float(ap[0]), float(tp[0])
    (1.0, 2.0)
    """
    _check_count(count)
    not_list = False
    if not isinstance(masks_true, list):
        masks_true, masks_pred = [masks_true], [masks_pred]
        not_list = True
    if not isinstance(threshold, (list, np.ndarray)):
        threshold = [threshold]
    if len(masks_true) != len(masks_pred):
        raise ValueError("metrics.average_precision requires len(masks_true)==len(masks_pred)")

    shape = (len(masks_true), len(threshold))
    ap = np.zeros(shape, np.float32)
    tp = np.zeros(shape, np.float32)
    fp = np.zeros(shape, np.float32)
    fn = np.zeros(shape, np.float32)
    for n in range(len(masks_true)):
        pairs = _Pairs(masks_true[n], masks_pred[n])
        n_true = pairs.object_count("true", count)
        n_pred = pairs.object_count("pred", count)
        if n_pred > 0:
            for k, th in enumerate(threshold):
                tp[n, k] = pairs.true_positives(th)
        fp[n] = n_pred - tp[n]
        fn[n] = n_true - tp[n]
        with np.errstate(invalid="warn", divide="warn"):
            ap[n] = tp[n] / (tp[n] + fp[n] + fn[n])
    if not_list:
        ap, tp, fp, fn = ap[0], tp[0], fp[0], fn[0]
    return ap, tp, fp, fn


def _mask_ious(pairs, fill_unmatched):
    # the outputs are indexed by true id; filling in leftovers ranges over pred ids too
    check_by_id(
        max(pairs.max_true, pairs.max_pred if fill_unmatched else 0) + 1,
        32 if fill_unmatched else 16,
        "mask_ious's result",
        "aggregated_jaccard_index, compat.stardist.matching(..., report_matches=True) and "
        "segconsist.overlap work from the overlapping pairs alone.",
    )
    chosen, _ = pairs.match(0.5)
    iout = np.zeros(pairs.max_true)
    preds = np.zeros(pairs.max_true, "int")
    rows = pairs.true_ids[chosen] - 1
    cols = pairs.pred_ids[chosen] - 1
    if fill_unmatched:
        all_rows, all_cols = fill_leftovers(rows, cols, pairs.max_true, pairs.max_pred)
        preds[all_rows] = all_cols + 1
    iout[rows] = pairs.iou[chosen]
    preds[rows] = cols + 1
    return iout, preds, chosen


def mask_ious(masks_true, masks_pred, *, fill_unmatched=True):
    """The IoU of each true mask with its matched predicted mask (IoU threshold 0.5).

    A drop-in for ``cellpose.metrics.mask_ious`` (cellpose 4.2.1.1).

    Parameters
    ----------
    masks_true, masks_pred : ndarray of int
        Ground-truth and predicted masks (0 = background).
    fill_unmatched : bool, optional
        Like cellpose (default), assign ``min(max_true, max_pred)`` true ids a predicted
        id, pairing ids without an overlapping match with leftover predicted ids (in
        increasing order here; cellpose's choice among them is an artefact of its
        solver). ``False`` leaves 0 for true masks without an overlapping match.

    Returns
    -------
    iout : ndarray of float64, shape (max(masks_true),)
        IoU of true mask ``i + 1`` with its match (0 when unmatched).
    preds : ndarray of int, shape (max(masks_true),)
        Predicted label matched to true mask ``i + 1`` (0 when unmatched).

    Raises
    ------
    ValueError
        If the outputs, one entry per true id up to the largest, would not fit in this
        machine's memory (huge sparse ids); ``aggregated_jaccard_index`` still works.

    Notes
    -----
    The outputs are indexed by true label, so their length is the largest true label,
    as in the original; the computation itself never allocates by label value.

    References
    ----------
    .. [1] cellpose 4.2.1.1, ``cellpose.metrics.mask_ious``.
    """
    iout, preds, _ = _mask_ious(_Pairs(masks_true, masks_pred), fill_unmatched)
    return iout, preds


def aggregated_jaccard_index(masks_true, masks_pred):
    """Cellpose's aggregated Jaccard index of each image pair.

    The summed intersections of the pairs matched by :func:`mask_ious`, divided by the
    number of pixels that are foreground in either image. A drop-in for
    ``cellpose.metrics.aggregated_jaccard_index`` (cellpose 4.2.1.1); note this is
    cellpose's variant, not Kumar et al.'s AJI (unmatched masks are not added to the
    union).

    Parameters
    ----------
    masks_true, masks_pred : list of ndarray of int or ndarray
        Sequences of ground-truth and predicted masks (0 = background). As in the
        original the first axis is iterated, so pass a list for a single image.

    Returns
    -------
    aji : ndarray of float64, shape (len(masks_true),)
        nan where both images of a pair are all background.

    Notes
    -----
    Computed from the overlapping pairs only, so huge sparse ids (40-bit, 64-bit) cost
    nothing extra.

    References
    ----------
    .. [1] cellpose 4.2.1.1, ``cellpose.metrics.aggregated_jaccard_index``.
    """
    aji = np.zeros(len(masks_true))
    for n in range(len(masks_true)):
        pairs = _Pairs(masks_true[n], masks_pred[n])
        # mask_ious's matching, without its arrays indexed by true id
        chosen, _ = pairs.match(0.5)
        table = pairs.table
        background = (table.pairs_a == 0) & (table.pairs_b == 0)
        union = np.int64(table.n_pixels) - table.intersections[background].sum()
        with np.errstate(invalid="warn", divide="warn"):
            aji[n] = pairs.inter[chosen].sum() / union
    return aji
