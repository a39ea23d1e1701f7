"""The Cell Tracking Challenge folder layout, read as py-ctcmetrics reads it.

A sequence is a result folder and a ground-truth folder::

    RES/mask000.tif ...            the result masks, one per frame
    RES/res_track.txt              the result lineage: ``L B E P`` per track
    GT/TRA/man_track000.tif ...    the reference markers, one per frame
    GT/TRA/man_track.txt           the reference lineage
    GT/SEG/man_seg000.tif ...      reference segmentations of some frames, or of single
                                   slices of 3-D frames: man_seg_T_Z.tif

The conventions kept from the reference: the masks of a folder are its ``*.tif`` files sorted
by name and a mask's position in that order is its frame number (the number in the name is
not read); a SEG file picks the result mask by the number in its own name (``man_seg_012.tif``
and ``man_seg012.tif`` are frame 12); a 3-D frame annotated on k slices is one SEG entry made
of those slices, and counts k times, as py-ctcmetrics lists the frame once per slice file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

__all__ = ["SegEntry", "Sequence", "mask_files", "read_sequence", "read_tracks", "seg_entries"]


@dataclass(frozen=True)
class SegEntry:
    """One reference segmentation: a frame, from a full file or from annotated slices.

    Attributes
    ----------
    frame : int
        The result mask it is compared with (its position among the result masks).
    path : str or None
        The file of a full annotation.
    slices : tuple of (int, str)
        For slice annotations: the z index and file of each slice, sorted by file name.
    weight : int
        How many times py-ctcmetrics counts the entry (1, or the number of slice files).
    """

    frame: int
    path: str | None
    slices: tuple = ()
    weight: int = 1


@dataclass(frozen=True)
class Sequence:
    """The files of one CTC sequence."""

    result_masks: list
    reference_masks: list
    result_tracks: np.ndarray | None
    reference_tracks: np.ndarray | None
    result_tracks_path: str
    reference_tracks_path: str
    volumes: bool


def mask_files(directory) -> list:
    """Every ``*.tif`` file of ``directory``, sorted by name (their order is the frame order)."""
    directory = os.fspath(directory)
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"{directory}: no such folder of masks")
    return [
        os.path.join(directory, name)
        for name in sorted(os.listdir(directory))
        if name.endswith(".tif")
    ]


def read_tracks(path) -> np.ndarray | None:
    """A lineage file as an (N, 4) int64 array of ``label, begin, end, parent``; None if absent.

    Fields are split on spaces if the first line has one, otherwise on tabs, as the
    reference does.

    Raises
    ------
    ValueError
        If a line does not hold four integers (the message names the file and line).
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        return None
    with open(path, encoding="utf-8") as handle:
        lines = handle.readlines()
    if not lines:
        return np.zeros((0, 4), np.int64)
    separator = " " if " " in lines[0] else "\t"
    rows = []
    for number, line in enumerate(lines, 1):
        fields = [field for field in line.strip().split(separator) if field != ""]
        try:
            values = [int(field) for field in fields]
        except ValueError:
            raise ValueError(
                f"{path}, line {number}: {line.strip()!r} is not four integers"
            ) from None
        if len(values) != 4:
            raise ValueError(f"{path}, line {number}: {len(values)} fields, not 4 (L B E P)")
        rows.append(values)
    return np.asarray(rows, dtype=np.int64).reshape(-1, 4)


def _seg_frame(name: str) -> int:
    digits = name.replace("man_seg", "").replace(".tif", "").replace("_", "")
    try:
        return int(digits)
    except ValueError:
        raise ValueError(
            f"{name}: a SEG file must be named man_seg<T>.tif or man_seg_<T>_<Z>.tif"
        ) from None


def seg_entries(directory) -> list[SegEntry]:
    """The reference segmentations of ``GT/SEG``: full frames and sliced 3-D frames."""
    entries, sliced = [], {}
    for path in mask_files(directory):
        name = os.path.basename(path)
        if name.count("_") == 3:
            stem, z = name[: -len(".tif")].rsplit("_", 1)
            sliced.setdefault(stem, []).append((int(z), path))
        else:
            entries.append(SegEntry(_seg_frame(name), path))
    for stem, slices in sliced.items():
        # The reference stacks every file whose name starts with the frame's stem, in name order.
        frame = _seg_frame(stem + ".tif")
        entries.append(SegEntry(frame, None, tuple(slices), weight=len(slices)))
    return sorted(entries, key=lambda entry: entry.frame)


def _is_volume(path: str) -> bool:
    import tifffile

    with tifffile.TiffFile(path) as tiff:
        return len(tiff.pages) > 1


def read_sequence(res, gt) -> Sequence:
    """The masks and lineages of a result folder and its ground truth.

    Raises
    ------
    ValueError
        If the ground truth has no TRA masks or the result has a different number of masks.
    """
    res, gt = os.fspath(res), os.fspath(gt)
    result_masks = mask_files(res)
    reference_masks = mask_files(os.path.join(gt, "TRA"))
    if not reference_masks:
        raise ValueError(f"{gt}: no ground-truth masks in TRA")
    if len(reference_masks) != len(result_masks):
        raise ValueError(
            f"{res}: {len(result_masks)} result masks but {len(reference_masks)} "
            f"ground-truth masks in {os.path.join(gt, 'TRA')}"
        )
    result_tracks_path = os.path.join(res, "res_track.txt")
    reference_tracks_path = os.path.join(gt, "TRA", "man_track.txt")
    return Sequence(
        result_masks,
        reference_masks,
        read_tracks(result_tracks_path),
        read_tracks(reference_tracks_path),
        result_tracks_path,
        reference_tracks_path,
        _is_volume(reference_masks[0]),
    )
