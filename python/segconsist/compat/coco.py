"""IoU between the instance masks of two label images, pycocotools conventions.

The numbers of ``pycocotools.mask.iou(dt, gt, iscrowd)`` (pycocotools 2.0.11,
``common/maskApi.c: rleIou``) on the RLE-encoded instances of two label images,
without encoding anything: one contingency table gives every intersection.

Conventions kept:

* the result is a float64 (n_dt, n_gt) matrix, detections along rows;
* a crowd ground truth ``g`` scores ``|d ∩ g| / |d|`` (the detection's area), others
  ``|d ∩ g| / |d ∪ g|``; non-overlapping pairs score 0;
* with no detection or no ground truth the result is an empty ``list`` (``[]``).

Instances are the non-zero labels of each image, in increasing order (or the labels you
name with ``dt_labels`` / ``gt_labels``; a named label absent from the image is an empty
mask, whose IoU is 0 as in pycocotools). A label image cannot hold overlapping
instances; masks that overlap need pycocotools itself.
"""

from __future__ import annotations

import numpy as np

from .. import overlap as _overlap

__all__ = ["iou", "instance_labels"]


def instance_labels(label_image, background=0):
    """The instance labels of a label image, sorted (``background`` excluded).

    Parameters
    ----------
    label_image : array_like of int
        A label image.
    background : int, default 0
        The label that is no instance.

    Returns
    -------
    ndarray
        The labels, ascending.
    """
    values = _overlap(label_image, np.zeros(np.shape(label_image), np.uint8)).labels_a
    return values[values != background]


def _positions(wanted, present, name):
    """Position of each present label in `wanted`, -1 where it is not wanted."""
    wanted = np.asarray(wanted)
    if wanted.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of labels")
    if len(np.unique(wanted)) != len(wanted):
        raise ValueError(f"{name} has repeated labels")
    if len(wanted) == 0:
        return np.full(len(present), -1, np.intp)
    order = np.argsort(wanted, kind="stable")
    ranked = wanted[order]
    where = np.minimum(np.searchsorted(ranked, present), len(ranked) - 1)
    return np.where(ranked[where] == present, order[where], -1)


def iou(dt, gt, iscrowd=None, *, dt_labels=None, gt_labels=None, background=0):
    """IoU matrix between the instances of two label images (pycocotools conventions).

    Parameters
    ----------
    dt : ndarray of int
        Detections as a label image: every label other than ``background`` is one
        instance.
    gt : ndarray of int
        Ground truth as a label image of the same shape.
    iscrowd : sequence of bool, optional
        One flag per ground-truth instance (in the order of ``gt_labels``): crowd
        regions score intersection over the detection's area. Default: none is crowd.
    dt_labels, gt_labels : sequence of int, optional
        The instances (rows, columns) in the order wanted. Default: the labels present,
        sorted.
    background : int, optional
        The label that is no instance (default 0).

    Returns
    -------
    ndarray of float64, shape (n_dt, n_gt), or list
        ``[]`` if there is no detection or no ground-truth instance.

    Raises
    ------
    ValueError
        If the shapes differ or ``iscrowd`` does not have one flag per ground truth.

    References
    ----------
    .. [1] pycocotools 2.0.11, ``pycocotools.mask.iou`` (``rleIou`` in ``maskApi.c``).
    .. [2] T.-Y. Lin et al., "Microsoft COCO: Common Objects in Context", ECCV 2014.

    Examples
    --------
    >>> dt = np.array([[1, 1, 0, 2]]); gt = np.array([[3, 3, 3, 0]])
    >>> iou(dt, gt)
    array([[0.66666667],
           [0.        ]])
    """
    dt = np.asarray(dt)
    gt = np.asarray(gt)
    if dt.shape != gt.shape:
        raise ValueError(
            f"dt has shape {dt.shape} and gt {gt.shape}; instance masks must be the same size"
        )
    table = _overlap(dt, gt)
    if dt_labels is None:
        dt_labels = table.labels_a[table.labels_a != background]
    if gt_labels is None:
        gt_labels = table.labels_b[table.labels_b != background]
    n_dt, n_gt = len(dt_labels), len(gt_labels)
    crowd = np.zeros(n_gt, bool) if iscrowd is None else np.asarray(iscrowd, dtype=bool).reshape(-1)
    if len(crowd) != n_gt:
        raise ValueError(f"iscrowd has {len(crowd)} flags for {n_gt} ground-truth instances")
    if n_dt == 0 or n_gt == 0:
        return []

    row_of_label = _positions(dt_labels, table.labels_a, "dt_labels")
    col_of_label = _positions(gt_labels, table.labels_b, "gt_labels")
    rows = row_of_label[table.index_a]
    cols = col_of_label[table.index_b]
    keep = (rows >= 0) & (cols >= 0)
    if background is not None:
        keep &= (table.pairs_a != background) & (table.pairs_b != background)
    rows, cols = rows[keep], cols[keep]
    inter = table.intersections[keep]
    area_dt = table.areas_a[table.index_a[keep]]
    area_gt = table.areas_b[table.index_b[keep]]
    denominator = np.where(crowd[cols], area_dt, area_dt + area_gt - inter)
    out = np.zeros((n_dt, n_gt), np.float64)
    out[rows, cols] = inter / denominator
    return out
