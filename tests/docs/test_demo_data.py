"""The bundled demo data (data/highway) is complete, consistent and agrees with itself.

Reads with Pillow and checks with numpy only; nothing here imports segconsist. See
data/highway/SOURCE.txt for what the files are and examples/make_demo_motion.py for how B was made.
"""

from __future__ import annotations

import hashlib
import re
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "data" / "highway"
# the SHA256 sums the CDnet source lists for the files copied unchanged into data/highway
SOURCE_SUMS = DATA / "SHA256SUMS"

FIRST, LAST = 470, 1700
FRAMES = range(FIRST, LAST + 1)
SHAPE = (240, 320)
BORDER = 4  # px the motion segmentation never segments
VEHICLE, IGNORED = 255, (85, 170)
SAMPLE_FRAMES = (800, 1000, 1200, 1400, 1600)


def frame_numbers(folder: Path, prefix: str) -> list[int]:
    pattern = re.compile(rf"{prefix}(\d{{6}})\.png")
    numbers = []
    for path in folder.iterdir():
        match = pattern.fullmatch(path.name)
        assert match, f"unexpected file {path}"
        numbers.append(int(match.group(1)))
    return sorted(numbers)


def read(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path))


def motion(number: int) -> np.ndarray:
    return read(DATA / "motion" / f"mo{number:06d}.png")


def groundtruth(number: int) -> np.ndarray:
    return read(DATA / "groundtruth" / f"gt{number:06d}.png")


@cache
def motion_facts() -> dict[int, tuple]:
    """One pass over B: (shape, dtype, labels present, border all zero) per frame."""
    facts = {}
    for number in FRAMES:
        labels = motion(number)
        border = (labels[:BORDER], labels[-BORDER:], labels[:, :BORDER], labels[:, -BORDER:])
        present = frozenset(np.flatnonzero(np.bincount(labels.ravel())).tolist())
        facts[number] = (
            labels.shape,
            labels.dtype,
            present,
            not any(side.any() for side in border),
        )
    return facts


def components(mask: np.ndarray) -> np.ndarray:
    """4-connected components of a boolean image (numpy only); labels are each component's "
    "smallest index."""
    big = np.iinfo(np.int64).max
    index = np.where(mask, np.arange(1, mask.size + 1).reshape(mask.shape), big)
    while True:
        smallest = index.copy()
        smallest[1:, :] = np.minimum(smallest[1:, :], index[:-1, :])
        smallest[:-1, :] = np.minimum(smallest[:-1, :], index[1:, :])
        smallest[:, 1:] = np.minimum(smallest[:, 1:], index[:, :-1])
        smallest[:, :-1] = np.minimum(smallest[:, :-1], index[:, 1:])
        smallest[~mask] = big
        if np.array_equal(smallest, index):
            return np.where(mask, index, 0)
        index = smallest


def test_both_sides_hold_exactly_the_frames_with_ground_truth():
    assert (DATA / "temporalROI.txt").read_text().split() == [str(FIRST), str(LAST)]
    assert frame_numbers(DATA / "motion", "mo") == list(FRAMES)
    assert frame_numbers(DATA / "groundtruth", "gt") == list(FRAMES)


def test_source_keeps_the_attribution():
    text = (DATA / "SOURCE.txt").read_text()
    needed = (
        "changedetection.net",
        "Goyette",
        "CDnet 2014",
        "make_demo_motion.py",
        "UNCHANGED",
        "DERIVED",
    )
    for phrase in needed:
        assert phrase in text, phrase


@pytest.mark.parametrize("number", [FIRST, 1000, LAST])
def test_groundtruth_is_the_cdnet_palette_image(number):
    image = Image.open(DATA / "groundtruth" / f"gt{number:06d}.png")
    values = read(DATA / "groundtruth" / f"gt{number:06d}.png")
    assert image.mode in ("P", "L")
    assert values.shape == SHAPE and values.dtype == np.uint8
    assert set(np.unique(values).tolist()) <= {0, 50, 85, 170, 255}


@pytest.mark.slow
def test_every_groundtruth_frame_has_the_frame_shape():
    for number in FRAMES:
        assert groundtruth(number).shape == SHAPE, number


@pytest.mark.slow
def test_motion_is_uint16_with_frame_shape_and_unsegmented_border():
    for number, (shape, dtype, _, border_empty) in motion_facts().items():
        assert shape == SHAPE, number
        assert dtype == np.uint16, number
        assert border_empty, number


def test_motion_labels_are_unsegmented_stationary_and_moving():
    facts = motion_facts()
    for number, (_, _, present, _) in facts.items():
        assert {0, 1} <= present, number
        # moving segments are numbered 2, 3, ... without gaps in every frame
        assert present == set(range(max(present) + 1)), number
    with_moving = sum(max(present) >= 2 for _, _, present, _ in facts.values())
    assert with_moving >= 0.95 * len(facts)


def test_groundtruth_bytes_match_the_sums_of_the_source():
    listed = {}
    for line in SOURCE_SUMS.read_text().splitlines():
        digest, name = line.split(maxsplit=1)
        listed[name.lstrip("*").removeprefix("./")] = digest
    for number in FRAMES:
        name = f"groundtruth/gt{number:06d}.png"
        assert hashlib.sha256((DATA / name).read_bytes()).hexdigest() == listed[name], name
    assert (
        hashlib.sha256((DATA / "temporalROI.txt").read_bytes()).hexdigest()
        == listed["temporalROI.txt"]
    )


@pytest.mark.parametrize("number", SAMPLE_FRAMES)
def test_moving_segments_agree_with_the_vehicles(number):
    vehicles, labels = groundtruth(number), motion(number).astype(np.int64)
    scored = ~np.isin(vehicles, IGNORED)
    vehicle = (vehicles == VEHICLE) & scored
    moving = (labels >= 2) & scored
    assert (vehicle & moving).sum() / (vehicle | moving).sum() > 0.4
    # moving cars are not in the stationary segment
    assert (vehicle & (labels == 1)).sum() < 0.1 * vehicle.sum()


def test_large_vehicles_have_a_matching_segment():
    best = []
    for number in SAMPLE_FRAMES:
        vehicles, labels = groundtruth(number), motion(number).astype(np.int64)
        labels = np.where(np.isin(vehicles, IGNORED), 0, labels)
        segment_area = np.bincount(labels.ravel())
        blobs = components(vehicles == VEHICLE)
        for blob in np.unique(blobs[blobs > 0]):
            inside = blobs == blob
            if inside.sum() < 500:
                continue
            overlap = np.bincount(labels[inside], minlength=segment_area.size)
            iou = overlap / (inside.sum() + segment_area - overlap)
            best.append(iou[1:].max())
    assert len(best) >= 10
    assert np.median(best) > 0.4
    assert np.mean(np.asarray(best) > 0.3) >= 2 / 3
