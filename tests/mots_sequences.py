"""Made-up MOTS sequences, and the files TrackEval reads them from.

:func:`make_sequence` draws a ground truth and a tracker output as stacks of KITTI-MOTS label
maps (``class_id * 1000 + instance``, 0 background, 10000 ignore region) with what a tracking
measure has to get right: objects that occlude each other and leave the frame, ignore
regions, identity switches, fragmented tracks, two tracks that swap ids, class confusions,
false positives inside and outside the ignore regions, tracker objects of class 10 and empty
frames. :func:`write_benchmark` lays sequences out as TrackEval's KITTI-MOTS or MOTSChallenge
folders (txt files, seqmaps, ``seqinfo.ini``) and as PNG instance folders.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

IGNORE = 10000


@dataclass(frozen=True)
class Sequence:
    """One made-up sequence: the ground truth and the tracker output, (T, H, W) uint16."""

    gt: np.ndarray
    tracker: np.ndarray


def _blob(shape, centre, radii, rng) -> np.ndarray:
    """An ellipse, or a rectangle one time in three, as a boolean mask."""
    (cy, cx), (ry, rx) = centre, radii
    mask = np.zeros(shape, bool)
    rectangle = rng.random() < 1 / 3
    # Only the bounding box is computed: KITTI-sized frames are mostly far from any object.
    y0, y1 = max(0, int(np.floor(cy - ry))), min(shape[0], int(np.ceil(cy + ry)) + 1)
    x0, x1 = max(0, int(np.floor(cx - rx))), min(shape[1], int(np.ceil(cx + rx)) + 1)
    if y0 >= y1 or x0 >= x1:
        return mask
    yy, xx = np.ogrid[y0:y1, x0:x1]
    if rectangle:
        inside = (np.abs(yy - cy) <= ry) & (np.abs(xx - cx) <= rx)
    else:
        inside = ((yy - cy) / max(ry, 1)) ** 2 + ((xx - cx) / max(rx, 1)) ** 2 <= 1
    mask[y0:y1, x0:x1] = inside
    return mask


def _tracks(rng, n_frames, shape, n_objects, size, speed):
    """Objects moving on straight lines: (class, start, stop, centre(t), radii) each."""
    tracks = []
    for _ in range(n_objects):
        start = int(rng.integers(0, max(1, n_frames - 2)))
        stop = int(rng.integers(start + 1, n_frames + 1))
        origin = rng.uniform([0, 0], shape)
        velocity = rng.normal(0, max(shape) * speed, 2)
        radii = rng.uniform(2, max(2.5, max(shape) * size), 2)
        tracks.append((int(rng.integers(1, 3)), start, stop, origin, velocity, radii))
    return tracks


def make_sequence(
    seed: int,
    *,
    n_frames: int = 12,
    shape=(48, 64),
    n_objects: int = 7,
    n_ignore: int = 2,
    split_object: bool = True,
    size: float = 1 / 7,
    speed: float = 1 / 30,
) -> Sequence:
    """A ground truth and a tracker output with every case the measures must handle.

    Objects' radii reach ``size`` and their speed (standard deviation, per frame) ``speed``
    of the frame's longer side; ``split_object`` adds, in some frames, a ground-truth
    rectangle that the tracker splits into two halves (exact IoU 0.5 ties).
    """
    rng = np.random.default_rng(seed)
    gt = np.zeros((n_frames, *shape), np.uint16)
    tracker = np.zeros_like(gt)
    tracks = _tracks(rng, n_frames, shape, n_objects, size, speed)
    # The tracker's id for each object, and the frame where it switches to a new id (or never).
    tracker_ids = rng.permutation(np.arange(1, 4 * n_objects + 1))[:n_objects]
    switch_at = np.where(rng.random(n_objects) < 0.3, rng.integers(0, n_frames, n_objects), -1)
    confused = rng.random(n_objects) < 0.15
    dropped = rng.random((n_objects, n_frames)) < 0.12  # fragments
    swap = rng.choice(n_objects, 2, replace=False) if n_objects >= 2 else None
    swap_from = int(rng.integers(1, n_frames)) if n_frames > 1 else n_frames
    empty_gt = set(rng.choice(n_frames, max(1, n_frames // 10), replace=False).tolist())
    empty_tracker = set(rng.choice(n_frames, max(1, n_frames // 10), replace=False).tolist())
    for t in range(n_frames):
        # Painted back to front, so later objects occlude earlier ones (some wholly).
        for k in rng.permutation(n_objects):
            cls, start, stop, origin, velocity, radii = tracks[k]
            if not start <= t < stop:
                continue
            centre = origin + velocity * (t - start)
            mask = _blob(shape, centre, radii, np.random.default_rng([seed, k]))
            if t not in empty_gt:
                gt[t][mask] = cls * 1000 + k + 1
            if t in empty_tracker or dropped[k, t]:
                continue
            jitter = rng.normal(0, 1.2, 2)
            tmask = _blob(shape, centre + jitter, radii * rng.uniform(0.8, 1.2, 2), rng)
            owner = k
            if swap is not None and t >= swap_from and k in swap:
                owner = int(swap[1] if k == swap[0] else swap[0])
            ident = int(tracker_ids[owner]) + (500 if 0 <= switch_at[owner] <= t else 0)
            tcls = 3 - cls if confused[k] else cls
            tracker[t][tmask] = tcls * 1000 + ident
        for _ in range(int(rng.integers(0, n_ignore + 1))):
            region = _blob(shape, rng.uniform([0, 0], shape), rng.uniform(2, 10, 2), rng)
            if t not in empty_gt:
                gt[t][region] = IGNORE
            if rng.random() < 0.5:  # a false positive mostly inside the ignore region
                fp = region.copy()
                fp[region] = rng.random(int(region.sum())) < 0.9
                tracker[t][fp & (tracker[t] == 0)] = int(rng.integers(1, 3)) * 1000 + 900
        if rng.random() < 0.5:  # a false positive anywhere
            fp = _blob(shape, rng.uniform([0, 0], shape), rng.uniform(2, 6, 2), rng)
            tracker[t][fp] = int(rng.integers(1, 3)) * 1000 + 950 + t % 3
        if rng.random() < 0.2:  # a tracker object of class 10, which is no ignore region
            fp = _blob(shape, rng.uniform([0, 0], shape), rng.uniform(2, 6, 2), rng)
            tracker[t][fp] = IGNORE + int(rng.integers(0, 2))
        if split_object and rng.random() < 0.4:
            # One ground-truth rectangle that the tracker splits into two equal halves:
            # IoU exactly 0.5 with both, a tie for every matching.
            y, x = int(rng.integers(0, shape[0] - 4)), int(rng.integers(0, shape[1] - 8))
            gt[t, y : y + 4, x : x + 8] = 2000 + 99
            tracker[t, y : y + 4, x : x + 8] = 0
            tracker[t, y : y + 4, x : x + 4] = 2000 + 97
            tracker[t, y : y + 4, x + 4 : x + 8] = 2000 + 98
        if t in empty_tracker:
            tracker[t] = 0
    return Sequence(gt, tracker)


def rle_lines(stack: np.ndarray, *, first_frame: int = 0, is_gt: bool) -> list[str]:
    """The MOTS txt lines of a label stack, ids ascending within a frame."""
    from pycocotools import mask as mask_utils

    lines = []
    height, width = stack.shape[1:]
    for t, frame in enumerate(stack):
        for value in np.unique(frame):
            value = int(value)
            if value == 0:
                continue
            rle = mask_utils.encode(np.asfortranarray(frame == value, dtype=np.uint8))
            cls = value // 1000
            ident = value
            if is_gt and value == IGNORE:
                cls = 10
            counts = rle["counts"].decode("ascii")
            lines.append(f"{t + first_frame} {ident} {cls} {height} {width} {counts}")
    return lines


def write_txt(path, stack: np.ndarray, *, first_frame: int = 0, is_gt: bool) -> None:
    os.makedirs(os.path.dirname(os.fspath(path)) or ".", exist_ok=True)
    with open(path, "w") as f:
        f.writelines(line + "\n" for line in rle_lines(stack, first_frame=first_frame, is_gt=is_gt))


def write_pngs(folder, stack: np.ndarray, *, first_frame: int = 0) -> list[str]:
    """16-bit PNG instance maps named ``%06d.png`` from ``first_frame``."""
    from PIL import Image

    os.makedirs(folder, exist_ok=True)
    paths = []
    for t, frame in enumerate(stack):
        path = os.path.join(folder, f"{t + first_frame:06d}.png")
        Image.fromarray(frame.astype(np.uint16)).save(path)
        paths.append(path)
    return paths


def kitti_seq_name(k: int) -> str:
    return f"{k:04d}"


def mots_seq_name(k: int) -> str:
    return f"MOTS20-{k + 2:02d}"


def write_benchmark(
    root, sequences: dict[str, Sequence], *, benchmark: str, trackers=("trk",), formats=("txt",)
):
    """TrackEval's folders for these sequences, and PNG folders beside them.

    Returns the (gt folder, trackers folder) to give TrackEval's dataset config. The PNG
    instance maps go to ``<gt folder>/instances/<seq>/`` and
    ``<trackers folder>/<tracker>/instances/<seq>/``.
    """
    root = os.fspath(root)
    gt_root = os.path.join(root, "gt")
    trackers_root = os.path.join(root, "trackers")
    kitti = benchmark == "KITTI-MOTS"
    first = 0 if kitti else 1
    if kitti:
        seqmap = os.path.join(gt_root, "evaluate_mots.seqmap.val")
        os.makedirs(gt_root, exist_ok=True)
        with open(seqmap, "w") as f:
            for name, seq in sequences.items():
                f.write(f"{name} empty 000000 {len(seq.gt) - 1:06d}\n")
    else:
        gt_root_split = os.path.join(gt_root, "MOTS-train")
        os.makedirs(os.path.join(gt_root, "seqmaps"), exist_ok=True)
        with open(os.path.join(gt_root, "seqmaps", "MOTS-train.txt"), "w") as f:
            f.write("name\n" + "".join(f"{name}\n" for name in sequences))
    for name, seq in sequences.items():
        if kitti:
            gt_txt = os.path.join(gt_root, "label_02", f"{name}.txt")
        else:
            seq_dir = os.path.join(gt_root_split, name)
            gt_txt = os.path.join(seq_dir, "gt", "gt.txt")
            os.makedirs(seq_dir, exist_ok=True)
            with open(os.path.join(seq_dir, "seqinfo.ini"), "w") as f:
                f.write(f"[Sequence]\nname={name}\nseqLength={len(seq.gt)}\n")
        outputs = [(gt_txt, seq.gt, True)]
        for tracker in trackers:
            base = os.path.join(trackers_root, "" if kitti else "MOTS-train", tracker)
            outputs.append((os.path.join(base, "data", f"{name}.txt"), seq.tracker, False))
        for txt, stack, is_gt in outputs:
            if "txt" in formats:
                write_txt(txt, stack, first_frame=first, is_gt=is_gt)
            if "png" in formats:
                write_pngs(txt[:-4], stack, first_frame=first)
    return gt_root, trackers_root
