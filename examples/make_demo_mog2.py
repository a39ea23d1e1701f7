"""Make the calibration demo's segmentation A: background-subtraction tracks of CDnet highway.

The calibration demo needs a segmentation that can fail, checked against ground truth: A is made
here, independently of both the ground truth and the optical-flow segmentation B of
``make_demo_motion.py``. It is a plain background-subtraction pipeline of the kind a traffic
tracker would run: OpenCV's MOG2 model of the background, its foreground cleaned by morphology and
a minimum size, and the remaining blobs linked over frames into persistent ids.

1. Background model. ``cv2.createBackgroundSubtractorMOG2(history=HISTORY,
   varThreshold=VAR_THRESHOLD, detectShadows=True)`` is fed the grey frames in000001.jpg onward
   (the frames 1..469 without ground truth warm the model up, as CDnet intends) with OpenCV's
   default learning rate (1 / number of frames seen, until HISTORY). Pixels it marks as
   foreground (255) or as shadow (127) are kept, background (0) is not: MOG2 calls the dark
   parts of many cars "shadow", and dropping them cut the cars into pieces (so A now also takes
   in some real cast shadows, which the ground truth calls background: one of its failures).
2. Cleaning, per frame 470..1700: a closing with a CLOSE_SIZE x CLOSE_SIZE ellipse (joins the
   pieces of one car split by road-coloured windows), holes filled
   (``scipy.ndimage.binary_fill_holes``), then 8-connected components of fewer than MIN_SIZE
   pixels dropped (leaf flicker, noise). No opening: it erased the far, thin cars.
3. Tracks. ``segconsist.io.ComponentLinker(min_iou=LINK_MIN_IOU)`` links the components over
   frames (greedy one-to-one matching by IoU with the previous frame; an unmatched component gets
   a new id; see its docstring for splits and merges).

Outputs, under --out (default: data/highway of this repository):
    mog2/bsNNNNNN.png   16-bit single-channel PNG, one per frame 470..1700; 0 = background,
                        1, 2, ... = track ids (persistent over frames, never reused)
(SOURCE.txt next to it is written by hand and kept under version control.)

Regenerate with:
    pip install opencv-python-headless scipy pillow   # and segconsist itself
    python examples/make_demo_mog2.py --source DIR [--out DIR] [--check]

The source is the complete CDnet highway folder (input/in000001.jpg ...; see
data/highway/SOURCE.txt for where it comes from). MOG2 has no
randomness, so the output is deterministic for a given OpenCV build and JPEG decoder. ``--check``
reads the written frames back and prints how well each ground-truth vehicle (8-connected blob of
gt == 255 of at least 50 px; 85 and 170 take part in no set) is matched by its best track, and how
many tracks there are. The reading, writing and checking helpers are make_demo_motion.py's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from scipy import ndimage

# the sibling script in examples/ (run from there, it is on sys.path)
from make_demo_motion import MIN_VEHICLE, best_segment_iou, read_grey, write_png_atomically
from segconsist.io import ComponentLinker, label_components

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "data" / "highway"

FIRST_FRAME, LAST_FRAME = 470, 1700  # temporalROI.txt of the source: frames with ground truth
WARM_UP_FROM = 1  # the model sees every frame from here on

# Background model
HISTORY = 200  # frames the model remembers
VAR_THRESHOLD = 16.0  # squared Mahalanobis distance above which a pixel is foreground
MOG2_KEPT = 127  # MOG2's values at or above this are kept: 127 = shadow, 255 = foreground

# Cleaning
CLOSE_SIZE = 7  # px, ellipse
MIN_SIZE = 30  # px; smaller 8-connected blobs are dropped

# Linking
LINK_MIN_IOU = 0.1


def clean(foreground: np.ndarray) -> np.ndarray:
    """Closing, hole filling and the minimum size: a bool mask of the kept blobs."""
    closing = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (CLOSE_SIZE, CLOSE_SIZE))
    mask = foreground.astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, closing)
    mask = ndimage.binary_fill_holes(mask > 0)
    return label_components(mask, min_size=MIN_SIZE, connectivity=2) > 0


def make(source: Path, out: Path, first: int, last: int) -> int:
    """Write mog2/ for frames first..last under ``out``; return the number of tracks."""
    folder = out / "mog2"
    folder.mkdir(parents=True, exist_ok=True)
    model = cv2.createBackgroundSubtractorMOG2(
        history=HISTORY, varThreshold=VAR_THRESHOLD, detectShadows=True
    )
    linker = ComponentLinker(min_iou=LINK_MIN_IOU, min_size=MIN_SIZE, connectivity=2)
    start = time.perf_counter()
    largest = 0
    for number in range(WARM_UP_FROM, last + 1):
        foreground = model.apply(read_grey(source / "input" / f"in{number:06d}.jpg"))
        if number < first:
            continue
        labels = linker(clean(foreground >= MOG2_KEPT))
        largest = max(largest, int(labels.max()))
        if largest > np.iinfo(np.uint16).max:
            raise OverflowError(f"frame {number}: track id {largest} does not fit 16 bits")
        write_png_atomically(folder / f"bs{number:06d}.png", labels.astype(np.uint16))
        if (number - first) % 200 == 0 or number == last:
            done = number - first + 1
            rate = done / (time.perf_counter() - start)
            print(f"frame {number}: {done} written, {rate:.1f} frames/s", file=sys.stderr)
    return largest


def check(out: Path, first: int, last: int) -> np.ndarray:
    """Read the frames back; print the best-track IoU per ground-truth vehicle and track counts."""
    values = []
    tracks = set()
    for number in range(first, last + 1):
        labels = np.asarray(Image.open(out / "mog2" / f"bs{number:06d}.png"))
        if labels.dtype != np.uint16:
            raise TypeError(f"bs{number:06d}.png reads back as {labels.dtype}, expected uint16")
        tracks.update(np.unique(labels[labels > 0]).tolist())
        gt = np.asarray(Image.open(out / "groundtruth" / f"gt{number:06d}.png"))
        values.extend(best_segment_iou(gt, labels))
    values = np.asarray(values)
    q25, q50, q75 = np.percentile(values, [25, 50, 75])
    print(f"tracks: {len(tracks)}; vehicle-frames (blobs >= {MIN_VEHICLE} px): {values.size}")
    print(
        f"best-track IoU: median {q50:.3f}, quartiles {q25:.3f} / {q75:.3f}, mean "
        f"{values.mean():.3f}; fraction < 0.5: {(values < 0.5).mean():.3f}"
    )
    return values


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--source",
        type=Path,
        required=True,
        help="the complete CDnet highway folder (its input/ holds in000001.jpg ...)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help="where to write mog2/ (its groundtruth/ is read by --check)",
    )
    parser.add_argument("--first", type=int, default=FIRST_FRAME)
    parser.add_argument("--last", type=int, default=LAST_FRAME)
    parser.add_argument(
        "--check", action="store_true", help="afterwards, print best-track IoU of the vehicles"
    )
    parser.add_argument(
        "--check-only", action="store_true", help="only run the check on existing output"
    )
    args = parser.parse_args(argv)
    if not (args.source / "input").is_dir():
        parser.error(f"no input/ folder in {args.source}; pass --source")
    if not WARM_UP_FROM <= args.first <= args.last:
        parser.error(f"need {WARM_UP_FROM} <= --first <= --last, got {args.first}..{args.last}")
    if not args.check_only:
        largest = make(args.source, args.out, args.first, args.last)
        print(f"largest track id: {largest}", file=sys.stderr)
    if args.check or args.check_only:
        check(args.out, args.first, args.last)
    return 0


if __name__ == "__main__":
    sys.exit(main())
