"""MOTS sequences as segconsist reads them: masks, ids and classes per frame, and their overlaps.

A MOTS sequence comes as 16-bit PNG instance maps (KITTI-MOTS encoding: value = class id x
1000 + instance, 0 background, 10000 an ignore region), as a (T, H, W) array in that
encoding, or as TrackEval's text file (one run-length-encoded mask per line: ``time id class
height width rle``). Whatever the form, the frames of the ground truth and of the tracker
are counted pair by pair by the kernel (:func:`.frames.frame_tables`), and this module turns
the tables into :class:`SequenceTables`: each side's masks in input order, the overlapping
(ground truth, tracker) pairs with their IoU, and each tracker mask's overlap with the
ground truth's ignore region, all from the same table.

A text file is painted into label maps a few frames at a time (mask k of a frame becomes
label k + 1, the ignore regions one reserved label), so that TrackEval's own input goes
through the same kernel; its overlapping masks and repeated ids are errors, as in TrackEval.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._frames.decoding import read_image_file, rust_decode
from .._shared.threads import resolve_threads
from .frames import FrameObjects, frame_tables, object_pairs, objects_of

__all__ = [
    "IGNORE_CLASS",
    "Masks",
    "SequenceTables",
    "TextMasks",
    "read_text",
    "sequence_tables",
]

#: The class of TrackEval's ground-truth ignore regions (and 10000 // 1000 in a label map).
IGNORE_CLASS = 10
#: The label a text file's ignore regions are painted with (mask labels count from 1).
_PAINTED_IGNORE = np.iinfo(np.uint32).max
#: Frames of a text file painted and counted together.
FRAMES_PER_BATCH = 16


class MotsInputError(ValueError):
    """A MOTS input that TrackEval refuses too (overlapping masks, repeated ids, bad lines)."""


@dataclass(frozen=True)
class TextMasks:
    """The masks of a MOTS text file, line by line.

    Attributes
    ----------
    path : str
    frame : ndarray of int64
        Frame index of each line (its time column minus the first frame number).
    ident, cls : ndarray of int64
        The id and class columns.
    height, width : ndarray of int64
    counts : list of bytes
        The compressed RLE of each line (pycocotools' string form).
    """

    path: str
    frame: np.ndarray
    ident: np.ndarray
    cls: np.ndarray
    height: np.ndarray
    width: np.ndarray
    counts: list


def read_text(path, *, first_frame: int, num_frames: int | None, what: str) -> TextMasks:
    """Parse a MOTS text file as TrackEval does (space separated, frames from ``first_frame``).

    Raises
    ------
    MotsInputError
        For a line with too few columns or non-integer numbers, or a time outside the
        sequence's ``num_frames`` frames (the message names the file and line).
    """
    path = os.fspath(path)
    rows = []
    with open(path) as f:
        for number, line in enumerate(f, 1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) < 6:
                raise MotsInputError(
                    f"{what} {path}, line {number}: {len(fields)} columns, a MOTS line has 6 "
                    "(time id class height width rle)"
                )
            try:
                rows.append(
                    (
                        int(float(fields[0])),
                        int(fields[1]),
                        int(fields[2]),
                        int(fields[3]),
                        int(fields[4]),
                        fields[5].encode(),
                    )
                )
            except ValueError:
                raise MotsInputError(
                    f"{what} {path}, line {number}: the time, id, class, height and width "
                    f"must be integers: {line.strip()[:80]!r}"
                ) from None
    columns = list(zip(*rows)) if rows else [(), (), (), (), (), ()]
    frame = np.asarray(columns[0], np.int64) - first_frame
    if num_frames is not None:
        outside = (frame < 0) | (frame >= num_frames)
        if outside.any():
            times = sorted(set((frame[outside] + first_frame).tolist()))
            raise MotsInputError(
                f"{what} {path} has masks at times {times[:10]} outside the sequence's "
                f"{num_frames} frames (times {first_frame} to {first_frame + num_frames - 1})"
            )
    return TextMasks(
        path,
        frame,
        np.asarray(columns[1], np.int64),
        np.asarray(columns[2], np.int64),
        np.asarray(columns[3], np.int64),
        np.asarray(columns[4], np.int64),
        list(columns[5]),
    )


@dataclass(frozen=True)
class Masks:
    """One side's masks of every frame, frame after frame, in input order within a frame.

    Input order is ascending value for a label map and line order for a text file; it is the
    order of TrackEval's similarity matrices, which decides its matchings' ties.

    Attributes
    ----------
    frame, ident, cls, area : ndarray of int64
    label : ndarray of int64
        The mask's value in the label maps the kernel counted.
    offsets : ndarray of int64, length T + 1
    """

    frame: np.ndarray
    ident: np.ndarray
    cls: np.ndarray
    area: np.ndarray
    label: np.ndarray
    offsets: np.ndarray

    def __len__(self) -> int:
        return len(self.ident)


@dataclass(frozen=True)
class SequenceTables:
    """What every MOTS measure needs of one sequence, from one kernel call per frame pair.

    Attributes
    ----------
    num_frames : int
    gt, tracker : Masks
        The ground truth's masks without its ignore regions, and the tracker's masks.
    pair_gt, pair_tracker : ndarray of intp
        The overlapping pairs, as positions in ``gt`` and ``tracker``; sorted by frame.
    pair_frame : ndarray of int64
    pair_iou : ndarray of float64
        Each pair's IoU, ``|G ∩ R| / |G ∪ R|`` as pycocotools computes it.
    tracker_in_ignore : ndarray of int64
        Pixels of each tracker mask inside the ground truth's ignore region of its frame.
    """

    num_frames: int
    gt: Masks
    tracker: Masks
    pair_frame: np.ndarray
    pair_gt: np.ndarray
    pair_tracker: np.ndarray
    pair_iou: np.ndarray
    tracker_in_ignore: np.ndarray


def _offsets(frame: np.ndarray, num_frames: int) -> np.ndarray:
    counts = np.bincount(frame, minlength=num_frames)
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def _label_masks(
    objects: FrameObjects, num_frames: int, *, is_gt: bool
) -> tuple[Masks, np.ndarray]:
    """Masks of a label map side (id = value, class = value // 1000) and which are ignore."""
    label = objects.label.astype(np.int64)
    cls = label // 1000
    ignore = (cls == IGNORE_CLASS) if is_gt else np.zeros(len(label), bool)
    keep = ~ignore
    frame = objects.frame[keep]
    masks = Masks(
        frame, label[keep], cls[keep], objects.area[keep], label[keep], _offsets(frame, num_frames)
    )
    return masks, np.sort(np.unique(label[ignore]))


def _text_masks(text: TextMasks, num_frames: int, *, is_gt: bool) -> tuple[Masks, np.ndarray]:
    """Masks of a text side in line order (labels as :func:`_paint` gives them), and the
    line of each. Their areas are filled in from the kernel's tables (:func:`_with_areas`)."""
    keep = ~(text.cls == IGNORE_CLASS) if is_gt else np.ones(len(text.cls), bool)
    lines = np.argsort(text.frame, kind="stable")
    lines = lines[keep[lines]]
    frame = text.frame[lines]
    offsets = _offsets(frame, num_frames)
    label = np.arange(len(lines), dtype=np.int64) - np.repeat(offsets[:-1], np.diff(offsets)) + 1
    area = np.zeros(len(lines), np.int64)
    return Masks(frame, text.ident[lines], text.cls[lines], area, label, offsets), lines


def _with_areas(masks: Masks, objects: FrameObjects) -> Masks:
    """The masks with their areas as counted; an empty mask is in no table and keeps 0."""
    stride = np.int64(1) << np.int64(33)
    keys = objects.frame * stride + objects.label.astype(np.int64)
    wanted = masks.frame * stride + masks.label
    where = np.searchsorted(keys, wanted).clip(max=max(len(keys) - 1, 0))
    found = (keys[where] == wanted) if len(keys) else np.zeros(len(wanted), bool)
    area = np.where(found, objects.area[where] if len(keys) else 0, 0).astype(np.int64)
    return dataclasses.replace(masks, area=area)


def _check_unique(masks: Masks, what: str, where: str, first_frame: int) -> None:
    """TrackEval's rule: an id appears at most once in a frame (ignore regions aside)."""
    if len(masks) < 2:
        return
    key = np.stack([masks.frame, masks.ident])
    order = np.lexsort(key[::-1])
    same = (np.diff(masks.frame[order]) == 0) & (np.diff(masks.ident[order]) == 0)
    if same.any():
        k = order[np.flatnonzero(same)[0]]
        raise MotsInputError(
            f"{what} {where} has id {masks.ident[k]} more than once in frame "
            f"{masks.frame[k] + first_frame}: ids must be unique within a frame"
        )


def _rle_pixels(counts: bytes, n_pixels: int, where: str) -> np.ndarray:
    """The column-major pixel indices of a mask in pycocotools' compressed RLE string.

    The string holds run lengths (background first, alternating), each in 5-bit groups
    offset by 48 with a continuation bit, a sign bit in the last group, and from the third
    run on as the difference to the run two before.
    """
    runs, value, shift = [], 0, 0
    for char in counts:
        c = char - 48
        value |= (c & 0x1F) << shift
        shift += 5
        if c & 0x20:
            continue
        if c & 0x10:
            value -= 1 << shift
        if len(runs) > 2:
            value += runs[-2]
        runs.append(value)
        value, shift = 0, 0
    lengths = np.asarray(runs, np.int64)
    if (lengths < 0).any() or lengths.sum() != n_pixels:
        raise MotsInputError(f"{where}: the RLE does not describe {n_pixels} pixels")
    ends = np.cumsum(lengths)
    starts = ends - lengths
    starts, lengths = starts[1::2], lengths[1::2]  # the runs of the mask, not background
    total = int(lengths.sum())
    # Each run's pixels: its start plus 0, 1, ..., length - 1, for all runs at once.
    offsets = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.repeat(starts, lengths) + offsets


def _paint(
    text: TextMasks, masks: Masks, lines: np.ndarray, frames: range, shape, *, is_gt: bool
) -> np.ndarray:
    """Label maps of some frames of a text file; overlapping masks are an error."""
    n_pixels = int(np.prod(shape))
    # Painted column by column (RLE order): (W, H) arrays, transposed at the end.
    columns = np.zeros((len(frames), shape[1], shape[0]), np.uint32)
    regions = np.flatnonzero(text.cls == IGNORE_CLASS) if is_gt else np.zeros(0, np.intp)
    what = "ground truth" if is_gt else "tracker"
    for i, t in enumerate(frames):
        flat = columns[i].reshape(-1)
        for k in regions[text.frame[regions] == t].tolist():
            # The ignore masks are merged into one region first: they may overlap each other.
            _check_size(text, k, shape)
            flat[_rle_pixels(text.counts[k], n_pixels, text.path)] = _PAINTED_IGNORE
        frame_lines = lines[masks.offsets[t] : masks.offsets[t + 1]].tolist()
        for label, k in enumerate(frame_lines, 1):
            _check_size(text, k, shape)
            pixels = _rle_pixels(text.counts[k], n_pixels, text.path)
            if flat[pixels].any():
                raise MotsInputError(
                    f"{what} {text.path} has overlapping masks at time {t} (counted from the "
                    "first frame): TrackEval refuses masks that share pixels"
                )
            flat[pixels] = label
    return np.ascontiguousarray(columns.transpose(0, 2, 1))


def _check_size(text: TextMasks, k: int, shape) -> None:
    size = (int(text.height[k]), int(text.width[k]))
    if size != tuple(shape):
        raise MotsInputError(
            f"{text.path}: a mask of frame {text.frame[k]} is {size[0]}x{size[1]} but the "
            f"frames are {shape[0]}x{shape[1]}"
        )


@dataclass(frozen=True)
class _Side:
    """One side of a sequence as given: a stack, a list of frame files, or a text file."""

    what: str
    stack: np.ndarray | None = None
    paths: list | None = None
    text: TextMasks | None = None
    text_path: str | None = None

    def frame_count(self) -> int | None:
        if self.stack is not None:
            return len(self.stack)
        if self.paths is not None:
            return len(self.paths)
        return None

    def shape(self, *, open_files: bool):
        if self.stack is not None:
            return self.stack.shape[1:]
        if self.paths is not None and self.paths and open_files:
            from PIL import Image  # the header only

            with Image.open(self.paths[0]) as image:
                return (image.height, image.width)
        if self.text is not None and len(self.text.height):
            return (int(self.text.height[0]), int(self.text.width[0]))
        return None

    def where(self) -> str:
        if self.text is not None:
            return self.text.path
        if self.paths is not None:
            return os.path.dirname(os.fspath(self.paths[0])) if self.paths else "(no files)"
        return f"array {self.stack.shape}"


def _side(source, what: str) -> _Side:
    """Classify an input: a label stack, a folder of PNG files, a list of files, a txt file."""
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        if os.path.isdir(path):
            names = sorted(n for n in os.listdir(path) if n.lower().endswith(".png"))
            if not names:
                raise MotsInputError(f"{what} folder {path} holds no PNG files")
            return _Side(what, paths=[os.path.join(path, n) for n in names])
        if not os.path.isfile(path):
            raise FileNotFoundError(f"{what} {path} is neither a folder nor a file")
        return _Side(what, text_path=path)  # parsed once the frame numbering is known
    if isinstance(source, (list, tuple)) and all(isinstance(p, (str, os.PathLike)) for p in source):
        return _Side(what, paths=list(source))
    stack = np.asarray(source)
    if stack.ndim != 3:
        raise ValueError(f"{what} must be a (T, H, W) label stack, not shaped {stack.shape}")
    if not (np.issubdtype(stack.dtype, np.integer) or stack.dtype == bool):
        raise TypeError(f"{what} labels must be integers, not {stack.dtype}")
    return _Side(what, stack=stack)


def sequence_tables(
    gt, tracker, *, first_frame: int = 0, num_frames: int | None = None, threads=None
) -> SequenceTables:
    """The masks and overlaps of one MOTS sequence, from label stacks, PNG folders or txt.

    Parameters
    ----------
    gt, tracker : ndarray, str or path, or list of paths
        A (T, H, W) label stack (KITTI-MOTS encoding), a folder of PNG instance maps (taken
        in name order), a list of PNG files, or a MOTS txt file.
    first_frame : int, default 0
        The time of the first frame in txt files (0 for KITTI-MOTS, 1 for MOTSChallenge).
    num_frames : int, optional
        The sequence length; by default the frames of a stack or folder, else one past the
        last time of the txt files.
    threads : int, optional
        Worker threads of the kernel and the PNG decoder.

    Returns
    -------
    SequenceTables

    Raises
    ------
    ValueError
        If the two sides differ in frame count or frame shape, a txt file has overlapping
        masks, an id twice in a frame or a time outside the sequence.
    """
    sides = [_side(gt, "ground truth"), _side(tracker, "tracker")]
    counts = [side.frame_count() for side in sides]
    if num_frames is None and None not in counts and counts[0] != counts[1]:
        raise ValueError(
            f"the ground truth {sides[0].where()} has {counts[0]} frames but the tracker "
            f"{sides[1].where()} has {counts[1]}"
        )
    if num_frames is None and set(counts) != {None}:
        num_frames = max(c for c in counts if c is not None)
    for side in sides:
        count = side.frame_count()
        if count is not None and count != num_frames:
            raise ValueError(
                f"{side.what} {side.where()} has {count} frames but the sequence has {num_frames}"
            )
    for k, side in enumerate(sides):
        if side.text_path is not None:
            text = read_text(
                side.text_path, first_frame=first_frame, num_frames=num_frames, what=side.what
            )
            sides[k] = _Side(side.what, text=text)
    if num_frames is None:
        num_frames = 1 + max(int(side.text.frame.max(initial=-1)) for side in sides)
    gt_side, tracker_side = sides
    # Files are opened for their size only when a txt side is painted to match them; between
    # two label sides the kernel checks the sizes itself.
    any_text = any(side.text is not None for side in sides)
    shapes = [side.shape(open_files=any_text) for side in sides]
    known = [shape for shape in shapes if shape is not None]
    shape = tuple(known[0]) if known else (1, 1)
    if any(tuple(s) != shape for s in known):
        raise ValueError(f"the ground truth frames are {shapes[0]} but the tracker's {shapes[1]}")
    text_lines = {}
    masks = {}
    for side, is_gt in ((gt_side, True), (tracker_side, False)):
        if side.text is not None:
            masks[is_gt], text_lines[is_gt] = _text_masks(side.text, num_frames, is_gt=is_gt)
            _check_unique(masks[is_gt], side.what, side.text.path, first_frame)
    tables = _tables(gt_side, tracker_side, masks, text_lines, num_frames, shape, threads)
    ignore_labels = np.array([_PAINTED_IGNORE], np.int64)
    for side, is_gt, name in ((gt_side, True, "reference"), (tracker_side, False, "result")):
        if side.text is not None:
            masks[is_gt] = _with_areas(masks[is_gt], objects_of(tables, name))
        else:
            masks[is_gt], ignored = _label_masks(objects_of(tables, name), num_frames, is_gt=is_gt)
            if is_gt:
                ignore_labels = ignored
    return _pairs(tables, masks[True], masks[False], ignore_labels, num_frames)


def _tables(gt_side, tracker_side, masks, text_lines, num_frames, shape, threads):
    """One kernel call per frame pair: at once for stacks and files, in batches for txt."""
    if gt_side.text is None and tracker_side.text is None:
        return frame_tables(
            _frames(tracker_side, slice(None)), _frames(gt_side, slice(None)), threads=threads
        )
    parts = []
    for start in range(0, max(num_frames, 1), FRAMES_PER_BATCH):
        frames = range(start, min(start + FRAMES_PER_BATCH, num_frames))
        batch = []
        for side, is_gt in ((tracker_side, False), (gt_side, True)):
            if side.text is not None:
                batch.append(
                    _paint(side.text, masks[is_gt], text_lines[is_gt], frames, shape, is_gt=is_gt)
                )
            elif side.stack is not None:
                batch.append(side.stack[frames.start : frames.stop])
            else:  # files beside painted frames: decoded here, in Rust, on the threads
                batch.append(_decode(side.paths[frames.start : frames.stop], threads))
        parts.append(frame_tables(batch[0], batch[1], threads=threads))
    return parts[0].concatenate(parts)


def _decode(paths: list, threads) -> np.ndarray:
    items = [(os.fspath(p), None, os.fspath(p)) for p in paths]
    stack = rust_decode(items, resolve_threads(threads), "auto")
    if stack is None:
        stack = np.stack([read_image_file(Path(p), k) for k, p in enumerate(paths)])
    return stack


def _frames(side: _Side, span: slice):
    return side.stack[span] if side.stack is not None else side.paths[span]


def _pairs(tables, gt: Masks, tracker: Masks, ignore_labels, num_frames) -> SequenceTables:
    pairs = object_pairs(tables)
    reference = pairs.reference.astype(np.int64)
    in_ignore = np.isin(reference, ignore_labels)
    where_tracker = _positions(tracker, pairs.frame, pairs.result.astype(np.int64))
    tracker_in_ignore = np.bincount(
        where_tracker[in_ignore], weights=pairs.intersection[in_ignore], minlength=len(tracker)
    ).astype(np.int64)
    keep = ~in_ignore
    where_gt = _positions(gt, pairs.frame[keep], reference[keep])
    intersection = pairs.intersection[keep]
    union = pairs.union[keep]
    return SequenceTables(
        num_frames=num_frames,
        gt=gt,
        tracker=tracker,
        pair_frame=pairs.frame[keep],
        pair_gt=where_gt,
        pair_tracker=where_tracker[keep],
        pair_iou=intersection / union,
        tracker_in_ignore=tracker_in_ignore,
    )


def _positions(masks: Masks, frame: np.ndarray, label: np.ndarray) -> np.ndarray:
    """Where each (frame, label) is among the masks (sorted by frame, then label)."""
    stride = np.int64(1) << np.int64(33)
    keys = masks.frame * stride + masks.label
    wanted = frame * stride + label
    where = np.searchsorted(keys, wanted)
    if len(wanted) and (where.max() >= len(keys) or (keys[where] != wanted).any()):
        raise AssertionError("a counted label is not among the masks")  # a bug, not input
    return where.astype(np.intp)
