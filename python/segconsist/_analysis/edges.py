"""Which objects touch the edge of the view: the image border, or the edge of the mask.

An object that touches the edge may be partly outside the view, so its consistency with B says
less; the analysis marks those frames (``touches_border``). One implementation of "the edge
pixels" shared by the in-memory analysis (:mod:`segconsist.analysis`), the harness
(:mod:`segconsist.harness`) and the dask layers (:mod:`segconsist.dask`). A pixel is on the
edge when it is counted (inside the mask) and one of its axis neighbours is outside the image
or outside the mask.
"""

from __future__ import annotations

import numpy as np


def interior(valid, lead, *, image_edge=True):
    """Valid pixels whose axis neighbours are all valid (and, with ``image_edge``,
    inside the image: the outermost pixels are then never interior).

    The first ``lead`` axes (frames) are not spatial and have no neighbours.
    """
    interior = valid.copy()
    for axis in range(lead, valid.ndim):
        before = [slice(None)] * valid.ndim
        after = [slice(None)] * valid.ndim
        before[axis] = slice(None, -1)
        after[axis] = slice(1, None)
        interior[tuple(after)] &= valid[tuple(before)]
        interior[tuple(before)] &= valid[tuple(after)]
        if not image_edge:
            continue
        first = [slice(None)] * valid.ndim
        first[axis] = 0
        interior[tuple(first)] = False
        first[axis] = -1
        interior[tuple(first)] = False
    return interior


def edge_coordinates(frame_shape, mask):
    """Index arrays of the edge pixels of one frame: the image border, or the mask's edge."""
    if mask is None:
        valid = np.ones(frame_shape, dtype=bool)
    else:
        valid = np.asarray(mask, dtype=bool)
        if valid.shape != tuple(frame_shape):
            raise ValueError(
                f"mask has shape {valid.shape}, frames have shape {tuple(frame_shape)}"
            )
    return np.nonzero(valid & ~interior(valid, lead=0))


def _per_frame(stack):
    """A (T, ...) array as (T, pixels); reshape(T, -1) cannot tell the pixels when T is 0."""
    return stack.reshape(stack.shape[0], int(np.prod(stack.shape[1:], dtype=np.int64)))


def stack_edge_labels(a, mask, background):
    """(frame index, label) of every edge pixel of a (T, ...) stack that is not background.

    Reads only the edge pixels (a few thousand per frame) of all frames at once.
    """
    frame_shape = a.shape[1:]
    if mask is not None and np.ndim(mask) == a.ndim:
        # a mask per frame: its edge differs per frame, found in one pass over the boolean mask
        # (never over the labels)
        valid = np.asarray(mask, dtype=bool)
        if valid.shape != a.shape:
            raise ValueError(f"mask has shape {valid.shape}, the stack has shape {a.shape}")
        frames, *coordinates = np.nonzero(valid & ~interior(valid, lead=1))
        values = a[(frames, *coordinates)]
        keep = values != background
        return frames[keep].astype(np.int64), values[keep]
    if mask is None:
        # the faces of the frame, by plain slicing (corners twice, which does no harm)
        faces = []
        for axis in range(1, a.ndim):
            for end in (0, -1):
                index = [slice(None)] * a.ndim
                index[axis] = end
                faces.append(_per_frame(a[tuple(index)]))
        values = np.concatenate(faces, axis=1)
    else:
        coordinates = edge_coordinates(frame_shape, mask)
        if a.flags.c_contiguous:
            flat = _per_frame(a)
            values = np.take(flat, np.ravel_multi_index(coordinates, frame_shape), axis=1)
        else:
            values = a[(slice(None), *coordinates)]
    frames, position = np.nonzero(values != background)
    return frames.astype(np.int64), values[frames, position]


class EdgeRecorder:
    """Hands the frames of A on to the kernel and notes their edge labels as they pass.

    Lets :func:`consistency` read an iterable of frames (and of masks) only once. A frame and its
    mask may reach the kernel in either order; whichever comes second completes the record. The
    first is copied while it waits: a reader may refill its buffer for the next frame.
    """

    def __init__(self, background, mask):
        self.background = background
        self.frame_shape = None
        self.frames = []
        self.labels = []
        self._mask = mask  # None, one frame-shaped mask, or a (T, ...) stack
        self._coordinates = {}
        self._waiting_frames = {}
        self._waiting_masks = {}

    def frames_of(self, a, *, masks_follow):
        for t, frame in enumerate(a):
            frame = np.asarray(frame)
            if self.frame_shape is None:
                self.frame_shape = frame.shape
            if masks_follow:
                if t in self._waiting_masks:
                    self._record(t, frame, self._waiting_masks.pop(t))
                else:
                    self._waiting_frames[t] = frame.copy()
            elif self._mask is not None and np.ndim(self._mask) == frame.ndim + 1:
                self._record(t, frame, self._mask[t] if t < len(self._mask) else None)
            else:
                self._record(t, frame, self._mask, shared=True)
            yield frame

    def masks_of(self, masks):
        for t, mask in enumerate(masks):
            if t in self._waiting_frames:
                self._record(t, self._waiting_frames.pop(t), mask)
            else:
                self._waiting_masks[t] = np.array(mask, dtype=bool)
            yield mask

    def _record(self, t, frame, mask, shared=False):
        if frame.ndim == 0 or (mask is not None and np.shape(mask) != frame.shape):
            return  # the kernel reports the bad shape
        if shared:
            coordinates = self._coordinates.get(frame.shape)
            if coordinates is None:
                coordinates = self._coordinates[frame.shape] = edge_coordinates(frame.shape, mask)
        else:
            coordinates = edge_coordinates(frame.shape, mask)
        values = frame[coordinates]
        values = np.unique(values[values != self.background])
        self.frames.append(np.full(values.shape, t, dtype=np.int64))
        self.labels.append(values)

    def result(self, label_dtype):
        if not self.labels:
            return np.zeros(0, np.int64), np.zeros(0, label_dtype)
        return np.concatenate(self.frames), np.concatenate(self.labels).astype(label_dtype)


def border_edge_labels(block, block_id, block_counts):
    """(frame, label) of the block's pixels on the image border: its faces that lie on it."""
    faces = []
    for axis in range(1, block.ndim):
        for end, on_border in (
            (0, block_id[axis] == 0),
            (-1, block_id[axis] == block_counts[axis] - 1),
        ):
            if on_border and block.shape[axis]:
                index = [slice(None)] * block.ndim
                index[axis] = end
                faces.append(_per_frame(block[tuple(index)]))
    if not faces:
        return np.zeros(0, np.int64), block.reshape(-1)[:0]
    values = np.concatenate(faces, axis=1)
    frames = np.broadcast_to(np.arange(block.shape[0], dtype=np.int64)[:, None], values.shape)
    return frames.ravel(), values.ravel()


def mask_edge_labels(block, edge):
    """(frame, label) of the block's pixels on the mask edge (``edge``: per frame or shared)."""
    if edge.ndim == block.ndim:
        frames, *coordinates = np.nonzero(edge)
        return frames.astype(np.int64), block[(frames, *coordinates)]
    values = block[:, edge]
    frames = np.broadcast_to(np.arange(block.shape[0], dtype=np.int64)[:, None], values.shape)
    return frames.ravel(), values.ravel()


def mask_edge_block(valid, lead):
    """Valid pixels with an invalid axis neighbour, on a block padded by one pixel of halo."""
    return valid & ~interior(valid, lead, image_edge=False)


def touching_rows(labels_a, label_frames_a, frames, labels):
    """Bool per entry of the concatenated ``labels_a``: is (frame, label) among the given pairs?"""
    touching = np.zeros(len(labels_a), dtype=bool)
    if len(labels) == 0 or len(labels_a) == 0:
        return touching
    # rank labels jointly so that (frame, rank) becomes one sortable int64 key for any label dtype
    ranks_of = np.unique(
        np.concatenate([labels_a, np.asarray(labels, dtype=labels_a.dtype)]), return_inverse=True
    )
    n_values = np.int64(len(ranks_of[0]))
    inverse = ranks_of[1].ravel().astype(np.int64)
    keys_a = np.asarray(label_frames_a, dtype=np.int64) * n_values + inverse[: len(labels_a)]
    keys = np.asarray(frames, dtype=np.int64) * n_values + inverse[len(labels_a) :]
    # labels_a is sorted by frame, then label, so keys_a is sorted
    position = np.searchsorted(keys_a, keys)
    found = position < len(keys_a)
    found[found] = keys_a[position[found]] == keys[found]
    touching[position[found]] = True
    return touching


def border_touch_rows(border_touch, fo, n_frames):
    labels_a = np.asarray(fo.labels_a)
    if border_touch is None:
        return np.zeros(len(labels_a), dtype=bool)
    if isinstance(border_touch, np.ndarray) and border_touch.dtype == bool:
        if border_touch.shape != labels_a.shape:
            raise ValueError(
                f"border_touch as a bool array must align with frame_overlaps.labels_a: "
                f"shape {border_touch.shape}, expected {labels_a.shape}"
            )
        return border_touch.copy()
    try:
        per_frame = list(border_touch)
    except TypeError:
        raise TypeError(
            "border_touch must be None, a bool array aligned with frame_overlaps.labels_a, or a "
            f"sequence of per-frame label arrays; got {type(border_touch).__name__}"
        ) from None
    if len(per_frame) != n_frames:
        raise ValueError(
            f"border_touch has {len(per_frame)} per-frame entries, frame_overlaps has {n_frames} "
            "frames"
        )
    labels = [np.asarray(entry).ravel() for entry in per_frame]
    frames = [np.full(len(entry), t, dtype=np.int64) for t, entry in enumerate(labels)]
    if not labels:
        return np.zeros(len(labels_a), dtype=bool)
    return touching_rows(
        labels_a, np.asarray(fo.label_frames_a), np.concatenate(frames), np.concatenate(labels)
    )
