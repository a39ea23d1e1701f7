"""The DAVIS boundary measure F, counted in Rust (see :mod:`segconsist.compat.davis`).

A one-pixel boundary map of each mask as DAVIS draws it, both maps dilated by a disk of radius
``ceil(bound_th * ||(H, W)||)``: a disk dilation is a threshold on the squared distance, so the
test "which boundary pixels of one mask have a boundary pixel of the other within r" is answered
on each object's bounding box plus r, for all objects of a frame in one pass
(``rust/boundary.rs``). Precision, recall and F follow the official conventions for empty
boundaries.
"""

from __future__ import annotations

import functools
import math
import numbers

import numpy as np

from .. import _core
from .._shared.threads import resolve_threads

BOUND_TH = 0.008


def check_frames(shape: tuple) -> None:
    if len(shape) < 2:
        raise ValueError(f"masks must have at least 2 dimensions, got shape {shape}")
    if 0 in shape[-2:]:
        raise ValueError(
            f"masks of shape {shape} have no pixels: frames must be at least 1×1 (height and "
            "width are the last two axes)"
        )


def disk_radius(shape: tuple, bound_th) -> float:
    """The disk's radius: ``bound_th`` pixels, or that fraction of the diagonal."""
    if isinstance(bound_th, bool) or not isinstance(bound_th, numbers.Real):
        raise TypeError(f"bound_th must be a number, got {bound_th!r}")
    if not math.isfinite(bound_th) or bound_th < 0:
        raise ValueError(f"bound_th must be a finite number >= 0, got {bound_th!r}")
    if bound_th >= 1:
        return bound_th
    return float(np.ceil(bound_th * np.linalg.norm(shape)))


@functools.lru_cache(maxsize=64)
def disk_rows(radius: float) -> tuple:
    """``skimage.morphology.disk(radius)`` as cv2.dilate applies it, one run per row.

    The footprint is the grid ``arange(-radius, radius + 1)`` squared, kept where
    ``x² + y² <= radius²``; cv2 anchors it at index ``size // 2``, so pixel p of the
    dilation is set when a source pixel lies at p + (row - anchor, column - anchor)
    for a kept element. Each row of a disk is one run of columns.
    """
    grid = np.arange(-radius, radius + 1)
    inside = grid[None, :] ** 2 + grid[:, None] ** 2 <= radius**2
    anchor = len(grid) // 2
    rows = []
    for i, row in enumerate(inside):
        cols = np.flatnonzero(row)
        if cols.size:
            rows.append((i - anchor, int(cols[0]) - anchor, int(cols[-1]) - anchor))
    return tuple(rows)


def unsigned(frames: list) -> tuple[list, str]:
    """Label frames in one unsigned dtype (the widest of theirs), C-contiguous.

    Negative labels match no object, so they become 0; bools are 0/1 bytes.
    """
    out = []
    for f in frames:
        f = np.asarray(f)
        if f.dtype == np.bool_:
            f = f.view(np.uint8)
        elif f.dtype.kind not in "iu":
            raise TypeError(f"label frames must hold integers, got dtype {f.dtype}")
        elif f.dtype.kind == "i":
            if f.size and f.min() < 0:
                f = np.where(f < 0, 0, f)
            f = f.astype(f"u{f.dtype.itemsize}")
        out.append(f)
    size = max((f.dtype.itemsize for f in out), default=1)
    dtype = np.dtype(f"u{size}")
    return [np.ascontiguousarray(f, dtype=dtype) for f in out], f"u{8 * size}"


def boundary_counts(fg, gt, void, pairs_fg, pairs_gt, radius, threads=1) -> np.ndarray:
    """Per frame and pair: boundary pixels of the result's mask and of the truth's,
    and how many of each have a boundary pixel of the other within the disk.

    ``fg`` and ``gt`` are lists of H×W label frames; pair i compares the mask
    ``fg == pairs_fg[i]`` with ``gt == pairs_gt[i]``. Returns int64 (T, P, 4).
    """
    n_frames, n_pairs = len(gt), len(pairs_fg)
    if n_frames == 0 or n_pairs == 0:
        return np.zeros((n_frames, n_pairs, 4), np.int64)
    h, w = np.shape(gt[0])
    frames, code = unsigned(list(fg) + list(gt))
    void = None if void is None else [np.ascontiguousarray(v, dtype=bool) for v in void]
    flat = _core.boundary_counts(
        code,
        frames[:n_frames],
        frames[n_frames:],
        void,
        h,
        w,
        [int(p) for p in pairs_fg],
        [int(p) for p in pairs_gt],
        list(disk_rows(radius)),
        threads,
    )
    return flat.reshape(n_frames, n_pairs, 4)


def f_from_counts(counts: np.ndarray) -> np.ndarray:
    """F from boundary counts (..., 4), with DAVIS's conventions for empty boundaries."""
    n_fg, n_gt, match_fg, match_gt = (counts[..., k] for k in range(4))
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(n_fg == 0, 1.0, np.where(n_gt == 0, 0.0, match_fg / n_fg))
        recall = np.where(n_gt == 0, 1.0, np.where(n_fg == 0, 0.0, match_gt / n_gt))
        f = 2 * precision * recall / (precision + recall)
    return np.where(precision + recall == 0, 0.0, f)


def binary_frames(x: np.ndarray) -> list:
    return list(x.astype(bool, copy=False).view(np.uint8).reshape((-1, *x.shape[-2:])))


def f_measure(foreground_mask, gt_mask, void_pixels=None, bound_th=BOUND_TH):
    """Boundary F measure of a binary segmentation against its ground truth, DAVIS conventions.

    Parameters
    ----------
    foreground_mask : ndarray, shape (H, W) or (H, W, 1)
        The segmentation; non-zero is foreground. A trailing axis of length 1 is
        dropped (DAVIS's own result for that shape is not meaningful).
    gt_mask : ndarray, same shape
        The ground truth.
    void_pixels : ndarray, optional
        Pixels (non-zero) set to background in both masks before their boundaries
        are found.
    bound_th : float, optional
        Tolerance: a radius in pixels if >= 1, else a fraction of the image diagonal
        (the radius is then ``ceil(bound_th * ‖shape‖)``).

    Returns
    -------
    float
        F, the harmonic mean of boundary precision and recall.

    Raises
    ------
    ValueError
        If the shapes differ, a mask is not one 2-D frame, the frame has no pixels,
        or ``bound_th`` is negative or not finite.

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.metrics.f_measure``.
    .. [2] D. Martin, C. Fowlkes, J. Malik, "Learning to detect natural image
       boundaries using local brightness, color, and texture cues", TPAMI 26 (2004).

    Examples
    --------
    >>> a = np.zeros((20, 20), bool); a[5:15, 5:15] = True
    >>> f_measure(a, a)
    1.0
    >>> round(f_measure(np.roll(a, 3, axis=1), a, bound_th=1), 3)
    0.5
    """
    fg = np.asarray(foreground_mask)
    gt = np.asarray(gt_mask)
    shape = fg.shape
    if fg.shape != gt.shape:
        raise ValueError(f"foreground_mask {fg.shape} and gt_mask {gt.shape} shapes differ")
    if fg.ndim == 3 and fg.shape[2] == 1:
        # DAVIS accepts this shape but then broadcasts its maps to H×W×W; one frame here
        fg, gt = fg[..., 0], gt[..., 0]
        shape = fg.shape
    if fg.ndim != 2:
        raise ValueError(f"f_measure takes one 2-D frame, got shape {shape}")
    check_frames(fg.shape)
    void = void_frames(void_pixels, np.shape(foreground_mask), fg.shape)
    counts = boundary_counts(
        binary_frames(fg),
        binary_frames(gt),
        void,
        [1],
        [1],
        disk_radius(shape, bound_th),
    )
    return float(f_from_counts(counts)[0, 0])


def void_frames(void_pixels, shape: tuple, frame_shape: tuple) -> list | None:
    if void_pixels is None:
        return None
    void = np.asarray(void_pixels)
    if void.shape != shape:
        raise ValueError(f"void_pixels {void.shape} and the masks {shape} shapes differ")
    return list(void.astype(bool).reshape((-1, *frame_shape[-2:])))


def db_eval_boundary(annotation, segmentation, void_pixels=None, bound_th=BOUND_TH, *, threads=1):
    """Boundary F measure per frame, DAVIS conventions (see :func:`f_measure`).

    Parameters
    ----------
    annotation : ndarray, shape (H, W) or (T, H, W)
        Ground-truth mask(s); non-zero is foreground.
    segmentation : ndarray, same shape
        Segmentation mask(s).
    void_pixels : ndarray, optional
        Mask of the same shape; non-zero pixels are background in both masks.
    bound_th : float, optional
        As in :func:`f_measure`; the radius comes from the frame size (H, W).
    threads : int or None, optional
        Frames counted in parallel (default 1; None for all usable cores).

    Returns
    -------
    float or ndarray of float64
        F of the one frame, or one F per frame (shape (T,)).

    Raises
    ------
    ValueError
        If the shapes differ, the masks are neither 2-D nor 3-D, a frame has no pixels,
        or ``bound_th`` is negative or not finite.

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.metrics.db_eval_boundary``.

    Examples
    --------
    >>> gt = np.zeros((2, 30, 40), np.uint8); gt[:, 10:20, 10:30] = 1
    >>> seg = gt.copy(); seg[1] = 0
    >>> db_eval_boundary(gt, seg).tolist()
    [1.0, 0.0]
    """
    annotation = np.asarray(annotation)
    segmentation = np.asarray(segmentation)
    if annotation.shape != segmentation.shape:
        raise ValueError(
            f"annotation {annotation.shape} and segmentation {segmentation.shape} shapes differ"
        )
    if annotation.ndim not in (2, 3):
        raise ValueError(
            f"db_eval_boundary does not support tensors with {annotation.ndim} dimensions "
            f"(shape {annotation.shape}); give (H, W) or (T, H, W)"
        )
    check_frames(annotation.shape)
    void = void_frames(void_pixels, annotation.shape, annotation.shape)
    counts = boundary_counts(
        binary_frames(segmentation),
        binary_frames(annotation),
        void,
        [1],
        [1],
        disk_radius(annotation.shape[-2:], bound_th),
        resolve_threads(threads),
    )
    f = f_from_counts(counts)[:, 0]
    return float(f[0]) if annotation.ndim == 2 else f
