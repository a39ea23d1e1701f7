"""Region similarity J in the conventions of the DAVIS 2017 evaluation.

The DAVIS evaluation code (github.com/davisvideochallenge/davis2017-evaluation,
``davis2017/metrics.py``, ``evaluation.py``, ``davis.py``, ``results.py``, ``utils.py``,
master as of 2020) is not on PyPI; its conventions are reproduced from reading it:

* ``db_eval_iou``: masks are binarised with ``astype(bool)``; J is
  ``|A ∩ S| / |A ∪ S|`` over the pixels that are not void, summed over the last two
  axes; where the union is empty J is 1 (a plain ``1`` for 2-D input);
* ``db_statistics``: mean ``M = nanmean(J)``, recall ``R = nanmean(J > 0.5)``, decay
  ``D = nanmean(first quarter) - nanmean(last quarter)`` with the quarters' bounds
  ``round(linspace(1, n, 5) + 1e-10) - 1`` cast to ``uint8`` and each quarter
  including its right bound;
* sequences (:func:`evaluate_sequence`): ground-truth frames are the sorted ``*.png``
  of a folder, read as palette indices; value 255 is set to 0; the objects are the ids
  1..max of the *first* ground-truth frame; results are read as ``<frame id>.png``; in
  the semi-supervised task the first and last frames are not scored; in the
  unsupervised task proposals are assigned to objects by ``linear_sum_assignment`` on
  their mean J over the sequence.

Quirks of the original, matched by default, and the keyword that corrects each:

* void pixels are never excluded by the sequence evaluation: it sets 255 to 0 before
  it looks for 255 in the (by then boolean) masks. ``ignore_void=True`` excludes the
  pixels that are 255 in the ground truth, as ``db_eval_iou``'s ``void_pixels`` intends;
* the decay's bin bounds are cast to ``uint8``, so they wrap around for sequences of
  more than 256 scored frames. ``uint8_bins=False`` keeps them exact;
* in the unsupervised task, per-object results come out in proposal order, so
  ``M_per_object["<seq>_<k>"]`` belongs to the k-th assigned pair, not necessarily
  to object k (the means over objects are unaffected). Kept as is.

The original's ``db_eval_iou`` calls ``astype(np.bool)``, which fails on numpy 1.24 to
1.26 (the alias was removed in 1.24 and restored in 2.0); this one works on any numpy.

Where the original stops (``sys.exit``) because a result has fewer objects than the
ground truth, the missing objects are scored as empty masks. DAVIS's assignment in the
unsupervised task uses the mean of J and F by default; J alone is computed here, which
matches DAVIS run with ``metric=('J',)``.
"""

from __future__ import annotations

import os
import warnings
from collections import namedtuple

import numpy as np

from .. import overlap as _overlap
from .. import overlap_frames as _overlap_frames

__all__ = ["db_eval_iou", "db_statistics", "evaluate_sequence", "SequenceJ"]

VOID_LABEL = 255
MAX_PROPOSALS = 20

SequenceJ = namedtuple("SequenceJ", ["J", "frame_ids", "M", "R", "D", "M_per_object"])
SequenceJ.__doc__ = """Region similarity of one sequence.

J : ndarray of float64, shape (n_objects, n_frames) -- J per object per scored frame
frame_ids : list of str -- the scored frames' ids (file stems)
M, R, D : ndarray of float64, shape (n_objects,) -- mean, recall and decay per object
M_per_object : dict -- ``"<sequence>_<k>"`` to M, as in DAVIS's ``metrics_res['J']``
"""


def db_eval_iou(annotation, segmentation, void_pixels=None):
    """Region similarity J (Jaccard index) of binary masks, DAVIS conventions.

    Parameters
    ----------
    annotation : ndarray
        Ground-truth mask(s), shape (..., H, W); non-zero is foreground.
    segmentation : ndarray
        Segmentation mask(s) of the same shape.
    void_pixels : ndarray, optional
        Mask of the same shape; non-zero pixels are not counted.

    Returns
    -------
    float or ndarray of float64
        J per mask (shape ``annotation.shape[:-2]``); 1 where the union is empty (the
        Python int ``1`` for a single 2-D mask, as in DAVIS).

    Raises
    ------
    ValueError
        If the shapes differ or the masks have fewer than two dimensions.

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.metrics.db_eval_iou``.
    .. [2] J. Pont-Tuset et al., "The 2017 DAVIS Challenge on Video Object
       Segmentation", arXiv:1704.00675 (2017).

    Examples
    --------
    >>> a = np.zeros((4, 4), bool); a[:2] = True
    >>> float(db_eval_iou(a, np.roll(a, 1, axis=0)))
    0.3333333333333333
    """
    annotation = np.asarray(annotation)
    segmentation = np.asarray(segmentation)
    if annotation.shape != segmentation.shape:
        raise ValueError(
            f"Annotation({annotation.shape}) and segmentation:{segmentation.shape} dimensions do "
            "not match."
        )
    if annotation.ndim < 2:
        raise ValueError(f"masks must have at least 2 dimensions, got shape {annotation.shape}")
    if void_pixels is not None:
        void_pixels = np.asarray(void_pixels)
        if void_pixels.shape != annotation.shape:
            raise ValueError(
                f"Annotation({annotation.shape}) and void pixels:{void_pixels.shape} dimensions "
                "do not match."
            )
    lead = annotation.shape[:-2]
    frame = annotation.shape[-2:]
    a = annotation.astype(bool, copy=False).reshape((-1, *frame))
    s = segmentation.astype(bool, copy=False).reshape((-1, *frame))
    mask = None if void_pixels is None else ~void_pixels.astype(bool).reshape((-1, *frame))
    inters, union = _inter_union(a, s, mask)
    if not lead:
        inter0, union0 = inters[0], union[0]
        return 1 if union0 == 0 else inter0 / union0
    with np.errstate(invalid="ignore", divide="ignore"):
        j = inters / union
    j[union == 0] = 1
    return j.reshape(lead)


def _inter_union(a, s, mask):
    """Per frame: pixels foreground in both, and in either (counted pixels only)."""
    n = len(a)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    fo = _overlap_frames(a, s, mask=mask)
    frames = fo.frames
    both = (fo.pairs_a != 0) & (fo.pairs_b != 0)
    neither = (fo.pairs_a == 0) & (fo.pairs_b == 0)
    counted = np.bincount(frames, weights=fo.intersections, minlength=n).astype(np.int64)
    inters = np.bincount(frames[both], weights=fo.intersections[both], minlength=n).astype(np.int64)
    background = np.bincount(
        frames[neither], weights=fo.intersections[neither], minlength=n
    ).astype(np.int64)
    return inters, counted - background


def db_statistics(per_frame_values, *, uint8_bins=True):
    """Mean, recall and decay of per-frame values, DAVIS conventions.

    Parameters
    ----------
    per_frame_values : ndarray of float
        One value per frame (nan for frames to skip).
    uint8_bins : bool, optional
        DAVIS casts the decay's bin bounds to ``uint8``, which wraps around past 256
        frames. ``True`` (default) keeps that; ``False`` uses exact bounds.

    Returns
    -------
    M, R, D : float
        ``nanmean(v)``, ``nanmean(v > 0.5)``, and the mean of the first quarter minus
        that of the last quarter.

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.utils.db_statistics``.
    """
    values = np.asarray(per_frame_values)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        mean = np.nanmean(values)
        recall = np.nanmean(values > 0.5)
    n_bins = 4
    bounds = np.round(np.linspace(1, len(values), n_bins + 1) + 1e-10) - 1
    bounds = bounds.astype(np.uint8) if uint8_bins else bounds.astype(np.int64)
    bins = [values[bounds[i] : bounds[i + 1] + 1] for i in range(n_bins)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        decay = np.nanmean(bins[0]) - np.nanmean(bins[n_bins - 1])
    return mean, recall, decay


def _read_png(path):
    from PIL import Image

    with Image.open(path) as im:
        return np.array(im)


def _per_pair_j(gt_frames, res_frames, n_gt, n_res, void):
    """J[r, g, t] for result id r+1 against ground-truth id g+1 in frame t.

    One contingency table per frame gives every (result id, ground-truth id) pair.
    A pair absent from both images of a frame has J = 1, as in ``db_eval_iou``.
    """
    n_frames = len(gt_frames)
    j = np.zeros((n_res, n_gt, n_frames))
    for t in range(n_frames):
        mask = None if void is None else ~void[t]
        table = _overlap(res_frames[t], gt_frames[t], mask=mask)
        area_res = np.zeros(n_res + 1, np.int64)
        area_gt = np.zeros(n_gt + 1, np.int64)
        keep_r = (table.labels_a >= 1) & (table.labels_a <= n_res)
        keep_g = (table.labels_b >= 1) & (table.labels_b <= n_gt)
        area_res[table.labels_a[keep_r].astype(np.int64)] = table.areas_a[keep_r]
        area_gt[table.labels_b[keep_g].astype(np.int64)] = table.areas_b[keep_g]
        union = area_res[1:, None] + area_gt[None, 1:]
        inter = np.zeros((n_res, n_gt), np.int64)
        both = (
            (table.pairs_a >= 1)
            & (table.pairs_a <= n_res)
            & (table.pairs_b >= 1)
            & (table.pairs_b <= n_gt)
        )
        inter[
            table.pairs_a[both].astype(np.int64) - 1, table.pairs_b[both].astype(np.int64) - 1
        ] = table.intersections[both]
        union = union - inter
        with np.errstate(invalid="ignore", divide="ignore"):
            frame_j = inter / union
        frame_j[union == 0] = 1
        j[:, :, t] = frame_j
    return j


def evaluate_sequence(
    gt_dir,
    res_dir,
    *,
    task="semi-supervised",
    ignore_void=False,
    uint8_bins=True,
    sequence=None,
):
    """J per object and frame, and its mean, recall and decay, for one DAVIS sequence.

    Parameters
    ----------
    gt_dir : str or path
        Folder of the ground-truth palette PNGs of the sequence (DAVIS's
        ``Annotations/480p/<sequence>`` or ``Annotations_unsupervised/...``).
    res_dir : str or path
        Folder of the results, one ``<frame id>.png`` per ground-truth frame.
    task : {"semi-supervised", "unsupervised"}, optional
        Semi-supervised scores result id k against object k and skips the first and
        last frames; unsupervised assigns up to 20 proposals to the objects.
    ignore_void : bool, optional
        Exclude pixels that are 255 in the ground truth (DAVIS's evaluation never does).
    uint8_bins : bool, optional
        As in :func:`db_statistics`.
    sequence : str, optional
        Name used in ``M_per_object`` (default: the name of ``gt_dir``).

    Returns
    -------
    SequenceJ
        ``J`` (n_objects, n_scored_frames), ``frame_ids``, per-object ``M``, ``R``,
        ``D``, and ``M_per_object``.

    Raises
    ------
    FileNotFoundError
        If the ground-truth folder has no PNG or a result frame is missing.
    ValueError
        If a result holds an id above the number of objects (semi-supervised), more
        than 20 proposals (unsupervised), or frames of another size.

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.evaluation.DAVISEvaluation`` (J only).
    """
    if task not in ("semi-supervised", "unsupervised"):
        raise ValueError(f"task must be 'semi-supervised' or 'unsupervised', got {task!r}")
    gt_dir, res_dir = os.fspath(gt_dir), os.fspath(res_dir)
    names = sorted(f for f in os.listdir(gt_dir) if f.endswith(".png"))
    if not names:
        raise FileNotFoundError(f"no .png ground-truth frames in {gt_dir}")
    frame_ids = [os.path.splitext(f)[0] for f in names]
    gt = [_read_png(os.path.join(gt_dir, f)) for f in names]
    void = [g == VOID_LABEL for g in gt] if ignore_void else None
    gt = [np.where(g == VOID_LABEL, 0, g) for g in gt]
    n_objects = int(gt[0].max())
    if task == "semi-supervised":
        gt, frame_ids = gt[1:-1], frame_ids[1:-1]
        void = None if void is None else void[1:-1]

    res = []
    for fid, g in zip(frame_ids, gt):
        path = os.path.join(res_dir, f"{fid}.png")
        if not os.path.isfile(path):
            raise FileNotFoundError(
                f"{sequence or os.path.basename(gt_dir)} frame {fid} not found: {path}"
            )
        r = _read_png(path)
        if r.shape != g.shape:
            raise ValueError(f"result frame {path} is {r.shape}, ground truth {g.shape}")
        res.append(r)
    n_res = int(max((int(r.max()) for r in res), default=0))

    if task == "semi-supervised":
        if n_res > n_objects:
            raise ValueError(
                f"a result PNG of {res_dir} holds id {n_res}, higher than the number of objects "
                f"({n_objects})"
            )
        full = _per_pair_j(gt, res, n_objects, n_objects, void)
        j = full[np.arange(n_objects), np.arange(n_objects)]
    else:
        if n_res > MAX_PROPOSALS:
            raise ValueError(
                f"a result PNG of {res_dir} holds id {n_res}, more than {MAX_PROPOSALS} proposals"
            )
        n_prop = max(n_res, n_objects)  # DAVIS pads missing proposals with empty masks
        full = _per_pair_j(gt, res, n_objects, n_prop, void)
        from scipy.optimize import linear_sum_assignment

        prop_ind, obj_ind = linear_sum_assignment(-np.mean(full, axis=2))
        j = full[prop_ind, obj_ind]

    stats = [db_statistics(j[k], uint8_bins=uint8_bins) for k in range(len(j))]
    m = np.array([s[0] for s in stats], np.float64)
    r = np.array([s[1] for s in stats], np.float64)
    d = np.array([s[2] for s in stats], np.float64)
    name = sequence if sequence is not None else os.path.basename(os.path.normpath(gt_dir))
    per_object = {f"{name}_{k + 1}": s[0] for k, s in enumerate(stats)}
    return SequenceJ(j, frame_ids, m, r, d, per_object)
