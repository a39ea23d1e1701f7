"""A reference DAVIS 2017 evaluation that takes the official code path.

Written for the tests and the benchmark from the formulas of davis2017-evaluation
(``metrics.py``, ``evaluation.py``, ``davis.py``, ``results.py``, ``utils.py``,
``evaluation_method.py``): whole-sequence float64 arrays, one boolean stack per
object, a boundary map and a full-frame ``cv2.dilate`` with ``skimage.morphology.disk``
per object and frame, all in one process. It needs OpenCV and scikit-image, which
segconsist itself never imports.
"""

from __future__ import annotations

import os
import warnings

import cv2
import numpy as np
from PIL import Image
from scipy.optimize import linear_sum_assignment
from skimage.morphology import disk


def iou(annotation, segmentation, void=None):
    annotation = annotation.astype(bool)
    segmentation = segmentation.astype(bool)
    keep = np.ones_like(annotation) if void is None else ~void.astype(bool)
    inter = np.sum(annotation & segmentation & keep, axis=(-2, -1))
    union = np.sum((annotation | segmentation) & keep, axis=(-2, -1))
    with np.errstate(invalid="ignore", divide="ignore"):
        j = inter / union
    if j.ndim == 0:
        return 1 if union == 0 else j
    j[union == 0] = 1
    return j


def boundary_map(mask):
    """One-pixel boundaries, half a pixel toward the origin (Martin's seg2bmap)."""
    m = mask.astype(bool)
    right = np.zeros_like(m)
    down = np.zeros_like(m)
    diag = np.zeros_like(m)
    right[:, :-1] = m[:, 1:]
    down[:-1, :] = m[1:, :]
    diag[:-1, :-1] = m[1:, 1:]
    b = (m ^ right) | (m ^ down) | (m ^ diag)
    b[-1, :] = m[-1, :] ^ right[-1, :]
    b[:, -1] = m[:, -1] ^ down[:, -1]
    b[-1, -1] = False
    return b


def f_measure(foreground, gt, void=None, bound_th=0.008):
    keep = np.ones(foreground.shape, bool) if void is None else ~void.astype(bool)
    radius = bound_th if bound_th >= 1 else np.ceil(bound_th * np.linalg.norm(foreground.shape))
    fg_b = boundary_map(foreground * keep)
    gt_b = boundary_map(gt * keep)
    element = disk(radius).astype(np.uint8)
    fg_dil = cv2.dilate(fg_b.astype(np.uint8), element)
    gt_dil = cv2.dilate(gt_b.astype(np.uint8), element)
    n_fg, n_gt = np.sum(fg_b), np.sum(gt_b)
    if n_fg == 0 and n_gt > 0:
        precision, recall = 1, 0
    elif n_fg > 0 and n_gt == 0:
        precision, recall = 0, 1
    elif n_fg == 0 and n_gt == 0:
        precision, recall = 1, 1
    else:
        precision = np.sum(fg_b * gt_dil) / float(n_fg)
        recall = np.sum(gt_b * fg_dil) / float(n_gt)
    if precision + recall == 0:
        return 0
    return 2 * precision * recall / (precision + recall)


def boundary(annotation, segmentation, void=None, bound_th=0.008):
    if annotation.ndim == 2:
        return f_measure(segmentation, annotation, void, bound_th)
    out = np.zeros(len(annotation))
    for t in range(len(annotation)):
        out[t] = f_measure(
            segmentation[t], annotation[t], None if void is None else void[t], bound_th
        )
    return out


def statistics(values):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        mean = np.nanmean(values)
        recall = np.nanmean(values > 0.5)
    ids = (np.round(np.linspace(1, len(values), 5) + 1e-10) - 1).astype(np.uint8)
    bins = [values[ids[i] : ids[i + 1] + 1] for i in range(4)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        decay = np.nanmean(bins[0]) - np.nanmean(bins[3])
    return mean, recall, decay


def _one_hot(stack, n):
    ids = np.ones((n, *stack.shape)) * np.arange(1, n + 1)[:, None, None, None]
    return (ids == stack[None, ...]) > 0


def _gt_masks(root, task, seq, resolution="480p"):
    folder = "Annotations" if task == "semi-supervised" else "Annotations_unsupervised"
    seq_dir = os.path.join(root, folder, resolution, seq)
    names = sorted(f for f in os.listdir(seq_dir) if f.endswith(".png"))
    first = np.array(Image.open(os.path.join(seq_dir, names[0])))
    masks = np.zeros((len(names), *first.shape))
    for i, name in enumerate(names):
        masks[i] = np.array(Image.open(os.path.join(seq_dir, name)))
    void = masks == 255
    masks[void] = 0
    n = int(np.max(masks[0]))
    return _one_hot(masks, n), void, ["".join(f.split(".")[:-1]) for f in names]


def _result_masks(results, seq, ids):
    first = np.array(Image.open(os.path.join(results, seq, f"{ids[0]}.png")))
    masks = np.zeros((len(ids), *first.shape))
    for i, fid in enumerate(ids):
        masks[i] = np.array(Image.open(os.path.join(results, seq, f"{fid}.png")))
    return _one_hot(masks, int(np.max(masks)))


def _pad(res, n):
    if len(res) < n:
        res = np.concatenate([res, np.zeros((n - len(res), *res.shape[1:]))], axis=0)
    return res


def evaluate(results, root, task, gt_set="val", sequences=None):
    """The metrics dict of the official ``DAVISEvaluation.evaluate``."""
    if sequences is None:
        late = task == "unsupervised" and gt_set in ("test-dev", "test-challenge")
        year = "2019" if late else "2017"
        with open(os.path.join(root, "ImageSets", year, f"{gt_set}.txt")) as fh:
            sequences = [x.strip() for x in fh if x.strip()]
    metrics = {m: {"M": [], "R": [], "D": [], "M_per_object": {}} for m in "JF"}
    for seq in sequences:
        gt, void, ids = _gt_masks(root, task, seq)
        if task == "semi-supervised":
            gt, ids = gt[:, 1:-1], ids[1:-1]
        res = _result_masks(results, seq, ids)
        if task == "semi-supervised":
            if len(res) > len(gt):
                raise ValueError("an index higher than the number of objects")
            res = _pad(res, len(gt))
            j = np.zeros(gt.shape[:2])
            f = np.zeros(gt.shape[:2])
            for k in range(len(gt)):
                j[k] = iou(gt[k], res[k], None)
                f[k] = boundary(gt[k], res[k], None)
        else:
            if len(res) > 20:
                raise ValueError("more than 20 proposals")
            res = _pad(res, len(gt))
            j_all = np.zeros((len(res), len(gt), gt.shape[1]))
            f_all = np.zeros((len(res), len(gt), gt.shape[1]))
            for k in range(len(gt)):
                for p in range(len(res)):
                    j_all[p, k] = iou(gt[k], res[p], void)
                    f_all[p, k] = boundary(gt[k], res[p], void)
            score = (np.mean(j_all, axis=2) + np.mean(f_all, axis=2)) / 2
            rows, cols = linear_sum_assignment(-score)
            j, f = j_all[rows, cols], f_all[rows, cols]
        for k in range(len(gt)):
            for name, values in (("J", j[k]), ("F", f[k])):
                m, r, d = statistics(values)
                metrics[name]["M"].append(m)
                metrics[name]["R"].append(r)
                metrics[name]["D"].append(d)
                metrics[name]["M_per_object"][f"{seq}_{k + 1}"] = m
    return metrics


def tables(metrics):
    """The two DataFrames that ``evaluation_method.py`` writes."""
    import pandas as pd

    j, f = metrics["J"], metrics["F"]
    values = [
        (np.mean(j["M"]) + np.mean(f["M"])) / 2.0,
        np.mean(j["M"]),
        np.mean(j["R"]),
        np.mean(j["D"]),
        np.mean(f["M"]),
        np.mean(f["R"]),
        np.mean(f["D"]),
    ]
    columns = ["J&F-Mean", "J-Mean", "J-Recall", "J-Decay", "F-Mean", "F-Recall", "F-Decay"]
    global_table = pd.DataFrame(np.reshape(values, (1, -1)), columns=columns)
    names = list(j["M_per_object"])
    rows = [(n, j["M_per_object"][n], f["M_per_object"][n]) for n in names]
    per_seq = pd.DataFrame(rows, columns=["Sequence", "J-Mean", "F-Mean"])
    return global_table, per_seq


# ------------------------------------------------------------- a synthetic DAVIS folder

PALETTE = [v for i in range(256) for v in (i, (37 * i) % 256, (91 * i) % 256)]


def save_palette_png(path, labels):
    im = Image.fromarray(np.asarray(labels, np.uint8), mode="P")
    im.putpalette(PALETTE)
    im.save(path)


def _paint(canvas, cy, cx, ry, rx, value, *, hole=False, ring=None):
    """Paint an ellipse (only inside its bounding box); ``ring`` paints a void band."""
    h, w = canvas.shape
    grow = 1.08 if ring is not None else 1.0
    y0, y1 = max(0, int(cy - ry * grow) - 1), min(h, int(cy + ry * grow) + 2)
    x0, x1 = max(0, int(cx - rx * grow) - 1), min(w, int(cx + rx * grow) + 2)
    if y0 >= y1 or x0 >= x1:
        return
    yy, xx = np.ogrid[y0:y1, x0:x1]
    q = ((yy - cy) / max(ry, 0.5)) ** 2 + ((xx - cx) / max(rx, 0.5)) ** 2
    box = canvas[y0:y1, x0:x1]
    if ring is not None:
        box[(q >= 1) & (q < grow**2) & (box == 0)] = ring
    inside = q < 1
    if hole:
        inside &= q > 0.12
    box[inside] = value


def make_dataset(
    root,
    results,
    *,
    n_sequences,
    n_frames,
    shape,
    max_objects=5,
    seed=0,
    task="semi-supervised",
    void=True,
):
    """A DAVIS-layout folder with moving ellipses, and results with realistic errors.

    Ground truth under ``root`` (annotations, ``ImageSets/2017/val.txt``), results
    under ``results``: each object shifted by a few pixels, resized, sometimes missed
    for a frame, with stray blobs; in the unsupervised task the proposal ids are
    shuffled and extra proposals appear. Returns the list of sequence names.
    """
    rng = np.random.default_rng(seed)
    h, w = shape
    folder = "Annotations" if task == "semi-supervised" else "Annotations_unsupervised"
    names = [f"seq{s:02d}" for s in range(n_sequences)]
    os.makedirs(os.path.join(root, "ImageSets", "2017"), exist_ok=True)
    with open(os.path.join(root, "ImageSets", "2017", "val.txt"), "w") as fh:
        fh.write("\n".join(names) + "\n")
    for seq in names:
        gt_dir = os.path.join(root, folder, "480p", seq)
        res_dir = os.path.join(results, seq)
        os.makedirs(gt_dir, exist_ok=True)
        os.makedirs(res_dir, exist_ok=True)
        n_obj = int(rng.integers(1, max_objects + 1))
        start = rng.uniform([0.1 * h, 0.1 * w], [0.9 * h, 0.9 * w], (n_obj, 2))
        speed = rng.normal(0, 0.01, (n_obj, 2)) * (h, w)
        radii = rng.uniform(0.04, 0.25, (n_obj, 2)) * (h, w)
        holes = rng.random(n_obj) < 0.3
        ids = np.arange(1, n_obj + 1)
        if task == "unsupervised":
            ids = rng.permutation(np.arange(1, n_obj + 1 + int(rng.integers(0, 3))))[:n_obj]
        for t in range(n_frames):
            gt = np.zeros(shape, np.uint8)
            res = np.zeros(shape, np.uint8)
            for k in range(n_obj):
                cy, cx = start[k] + t * speed[k]
                ry, rx = radii[k] * (1 + 0.2 * np.sin(t / 7 + k))
                _paint(gt, cy, cx, ry, rx, k + 1, hole=holes[k], ring=255 if void else None)
                if t == 0 or rng.random() > 0.05:  # the first frame is always given
                    dy, dx = rng.normal(0, 0.006, 2) * (h, w)
                    scale = rng.uniform(0.85, 1.12, 2)
                    _paint(
                        res,
                        cy + dy,
                        cx + dx,
                        ry * scale[0],
                        rx * scale[1],
                        ids[k],
                        hole=holes[k] and rng.random() < 0.8,
                    )
            if n_obj and rng.random() < 0.3:  # a stray blob
                _paint(
                    res,
                    rng.uniform(0, h),
                    rng.uniform(0, w),
                    0.02 * h,
                    0.03 * w,
                    int(rng.choice(ids)),
                )
            if task == "unsupervised" and rng.random() < 0.3:  # an extra proposal
                _paint(
                    res,
                    rng.uniform(0, h),
                    rng.uniform(0, w),
                    0.05 * h,
                    0.05 * w,
                    int(ids.max()) + 1,
                )
            save_palette_png(os.path.join(gt_dir, f"{t:05d}.png"), gt)
            save_palette_png(os.path.join(res_dir, f"{t:05d}.png"), res)
    return names
