"""Make segmentation B of the bundled demo: optical-flow motion segmentation of CDnet highway.

`segconsist demo` compares two segmentations of the same frames. A is the CDnet ground truth
(vehicles, gt == 255). B is made here, the way the source paper's motion segmenter works: dense
optical flow, cut into segments at flow discontinuities, with one large stationary segment and
with pixels left unsegmented where the grey values are too uniform to estimate flow and along
the image border.

For every frame t in 470..1700 (the frames with ground truth):

1. Flow. OpenCV's Farneback dense flow from frame t to frame t - 2 (grey values), so the field lies
   on frame t's pixel grid. Two frames apart, because far cars move only ~0.3 px per frame, which is
   inside the noise of a single frame step; near cars then move ~15 px, which the pyramid handles.
2. Unsegmented pixels (label 0):
   - low texture: the smaller eigenvalue of the grey-value structure tensor is below TEXTURE_MIN
     (the aperture problem: no reliable flow there; most of the asphalt falls here);
   - flow discontinuities: the flow changes between neighbours by more than
     min(DISCONTINUITY_ABS, DISCONTINUITY_REL * |flow|) per pixel on moving pixels, or by more than
     DISCONTINUITY_ABS on stationary ones;
   - a BORDER-pixel frame around the image (never segmented, as in the paper).
3. Stationary segment (label 1): every remaining pixel whose flow magnitude is at most MOTION_MIN.
4. Moving segments (labels 2, 3, ... in raster order of their first pixel; new numbers every frame):
   4-connected components of the remaining moving pixels, dropping components smaller than
   MIN_SEGMENT pixels (they become label 0).

Farneback's polynomial expansion averages over a window, so a moving segment spills a few pixels
past the car into homogeneous road, far cars are too slow to leave the stationary segment, and
touching cars in a queue merge into one segment: the phenomena the consistency test is meant to
expose.

Outputs, under --out (default: data/highway of this repository):
    motion/moNNNNNN.png     16-bit single-channel PNG labels, one per frame 470..1700
    groundtruth/gtNNNNNN.png byte-for-byte copies of the source ground truth for the same frames
    temporalROI.txt         copy of the source file
(SOURCE.txt next to them is written by hand and kept under version control.)

Regenerate with:
    pip install opencv-python-headless scipy pillow
    python examples/make_demo_motion.py [--source DIR] [--out DIR] [--check]

The source is the CDnet 2014 "highway" folder (``--source DIR``, or the environment variable
CDNET_HIGHWAY; download it from changedetection.net). The output is
deterministic for a given OpenCV build (no randomness; the same labels with 1 or 2 threads); other
OpenCV or JPEG-decoder versions may move a few boundary pixels. ``--check`` reads the written files
back and prints how well each ground-truth vehicle is matched by its best segment.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from scipy import ndimage

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "data" / "highway"

FIRST_FRAME, LAST_FRAME = 470, 1700  # temporalROI.txt of the source: frames with ground truth

# Flow
FRAME_STEP = 2  # flow between t and t - FRAME_STEP
FARNEBACK = dict(
    pyr_scale=0.5, levels=3, winsize=11, iterations=3, poly_n=5, poly_sigma=1.1, flags=0
)

# Segmentation thresholds (flow in px per FRAME_STEP frames, grey values 0..255)
TEXTURE_SIGMA = 3.0  # Gaussian window of the structure tensor, px
TEXTURE_MIN = 2.0  # smaller eigenvalue, (grey levels / px)^2
MOTION_MIN = 0.6  # |flow| above this is moving
DISCONTINUITY_ABS = 0.4  # |d flow / d x|, px / px
DISCONTINUITY_REL = 0.1  # ... or this fraction of |flow| per px, on moving pixels
MIN_SEGMENT = 30  # px; smaller moving components are left unsegmented
BORDER = 4  # px around the image that are never segmented

UNSEGMENTED, STATIONARY, FIRST_MOVING = 0, 1, 2

# For --check (CDnet values): vehicles, and values that take part in no set
GT_VEHICLE = 255
GT_IGNORE = (85, 170)
MIN_VEHICLE = 50  # px; smaller ground-truth blobs are fragments, not vehicles


def read_grey(path: Path) -> np.ndarray:
    """Read a JPEG frame as a uint8 grey image; raise if it cannot be decoded."""
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        raise OSError(f"cannot read image {path}")
    return grey


def dense_flow(current: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Farneback flow on ``current``'s grid: where each pixel of ``current`` was in ``previous``."""
    return cv2.calcOpticalFlowFarneback(current, previous, None, **FARNEBACK)


def texture_strength(grey: np.ndarray) -> np.ndarray:
    """Smaller eigenvalue of the structure tensor: small where flow cannot be estimated."""
    smooth = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), 1.0)
    # Sobel 3x3 sums 8 x the central difference; divide to get grey levels per pixel.
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3) / 8
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3) / 8
    jxx = cv2.GaussianBlur(gx * gx, (0, 0), TEXTURE_SIGMA)
    jyy = cv2.GaussianBlur(gy * gy, (0, 0), TEXTURE_SIGMA)
    jxy = cv2.GaussianBlur(gx * gy, (0, 0), TEXTURE_SIGMA)
    return 0.5 * (jxx + jyy - np.sqrt((jxx - jyy) ** 2 + 4 * jxy**2))


def flow_change(flow: np.ndarray) -> np.ndarray:
    """How fast the flow vector changes from pixel to pixel (Frobenius norm of its Jacobian)."""
    dx = cv2.Sobel(flow, cv2.CV_32F, 1, 0, ksize=3) / 8
    dy = cv2.Sobel(flow, cv2.CV_32F, 0, 1, ksize=3) / 8
    return np.sqrt((dx**2 + dy**2).sum(axis=-1))


def segment_motion(current: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Label image of one frame: 0 unsegmented, 1 stationary, 2.. moving segments (uint16)."""
    flow = dense_flow(current, previous)
    speed = np.hypot(flow[..., 0], flow[..., 1])
    moving = speed > MOTION_MIN
    change = flow_change(flow)
    discontinuity = (change > DISCONTINUITY_ABS) | (moving & (change > DISCONTINUITY_REL * speed))

    usable = (texture_strength(current) > TEXTURE_MIN) & ~discontinuity
    usable[:BORDER, :] = usable[-BORDER:, :] = False
    usable[:, :BORDER] = usable[:, -BORDER:] = False

    labels = np.zeros(current.shape, dtype=np.uint16)
    labels[usable & ~moving] = STATIONARY
    components, count = ndimage.label(usable & moving)  # 4-connected, raster order
    if count:
        sizes = np.bincount(components.ravel(), minlength=count + 1)
        keep = sizes >= MIN_SEGMENT
        keep[0] = False
        new_label = np.zeros(count + 1, dtype=np.uint16)
        new_label[keep] = np.arange(FIRST_MOVING, FIRST_MOVING + keep.sum(), dtype=np.uint16)
        moved = components > 0
        labels[moved] = new_label[components[moved]]
    return labels


def write_png_atomically(path: Path, labels: np.ndarray) -> None:
    """Write a 16-bit grey PNG under a temporary name, then rename, so no half file is left."""
    tmp = path.with_name(path.name + ".tmp")
    Image.fromarray(labels).save(tmp, format="PNG", compress_level=9)
    os.replace(tmp, path)


def copy_atomically(src: Path, dst: Path) -> None:
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def make(source: Path, out: Path, first: int, last: int) -> None:
    """Write motion/, groundtruth/ and temporalROI.txt for frames first..last under ``out``."""
    motion_dir, gt_dir = out / "motion", out / "groundtruth"
    motion_dir.mkdir(parents=True, exist_ok=True)
    gt_dir.mkdir(parents=True, exist_ok=True)
    frames: dict[int, np.ndarray] = {}
    start = time.perf_counter()
    for number in range(first, last + 1):
        for needed in (number - FRAME_STEP, number):
            if needed not in frames:
                frames[needed] = read_grey(source / "input" / f"in{needed:06d}.jpg")
        labels = segment_motion(frames[number], frames[number - FRAME_STEP])
        write_png_atomically(motion_dir / f"mo{number:06d}.png", labels)
        copy_atomically(
            source / "groundtruth" / f"gt{number:06d}.png", gt_dir / f"gt{number:06d}.png"
        )
        frames.pop(number - FRAME_STEP)
        if (number - first) % 100 == 0 or number == last:
            done = number - first + 1
            rate = done / (time.perf_counter() - start)
            print(f"frame {number}: {done} done, {rate:.1f} frames/s", file=sys.stderr)
    copy_atomically(source / "temporalROI.txt", out / "temporalROI.txt")


def best_segment_iou(gt: np.ndarray, labels: np.ndarray) -> list[float]:
    """Best IoU of each ground-truth vehicle blob with one segment of ``labels`` (labels >= 1).

    Vehicles are 8-connected components of gt == 255 with at least MIN_VEHICLE pixels; pixels with
    85 or 170 take part in no set (neither vehicle nor segment).
    """
    kept = np.where(np.isin(gt, GT_IGNORE), UNSEGMENTED, labels).astype(np.intp)
    segment_area = np.bincount(kept.ravel())
    blobs, count = ndimage.label(gt == GT_VEHICLE, structure=np.ones((3, 3)))
    result = []
    for blob in range(1, count + 1):
        inside = blobs == blob
        area = int(inside.sum())
        if area < MIN_VEHICLE:
            continue
        intersection = np.bincount(kept[inside], minlength=segment_area.size)
        iou = intersection / (area + segment_area - intersection)
        iou[UNSEGMENTED] = 0.0
        result.append(float(iou.max()))
    return result


def check(out: Path, first: int, last: int) -> np.ndarray:
    """Read the written frames back and print the distribution of best-segment IoU per vehicle."""
    values = []
    for number in range(first, last + 1):
        labels = np.asarray(Image.open(out / "motion" / f"mo{number:06d}.png"))
        if labels.dtype != np.uint16:
            raise TypeError(f"mo{number:06d}.png reads back as {labels.dtype}, expected uint16")
        gt = np.asarray(Image.open(out / "groundtruth" / f"gt{number:06d}.png"))
        values.extend(best_segment_iou(gt, labels))
    values = np.asarray(values)
    q25, q50, q75 = np.percentile(values, [25, 50, 75])
    print(f"vehicle-frames (blobs >= {MIN_VEHICLE} px): {values.size}")
    print(
        f"best-segment IoU: median {q50:.3f}, quartiles {q25:.3f} / {q75:.3f}, mean "
        f"{values.mean():.3f}"
    )
    print(
        f"fraction > 0.33: {(values > 0.33).mean():.3f}; > 0.5: {(values > 0.5).mean():.3f};"
        f" < 0.05: {(values < 0.05).mean():.3f}"
    )
    counts, edges = np.histogram(values, bins=10, range=(0.0, 1.0))
    for low, high, n in zip(edges[:-1], edges[1:], counts):
        print(f"  {low:.1f}-{high:.1f} {n:5d} {'#' * int(60 * n / values.size)}")
    return values


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--source",
        type=Path,
        default=os.environ.get("CDNET_HIGHWAY"),
        required="CDNET_HIGHWAY" not in os.environ,
        help="CDnet highway folder (input/, groundtruth/); default $CDNET_HIGHWAY",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help="where to write motion/, groundtruth/, temporalROI.txt",
    )
    parser.add_argument("--first", type=int, default=FIRST_FRAME)
    parser.add_argument("--last", type=int, default=LAST_FRAME)
    parser.add_argument(
        "--check", action="store_true", help="afterwards, print best-segment IoU of the vehicles"
    )
    parser.add_argument(
        "--check-only", action="store_true", help="only run the check on existing output"
    )
    args = parser.parse_args(argv)
    if not (args.source / "input").is_dir():
        parser.error(f"no input/ folder in {args.source}; pass --source")
    if args.first - FRAME_STEP < 1 or args.first > args.last:
        parser.error(f"need {1 + FRAME_STEP} <= --first <= --last, got {args.first}..{args.last}")
    if not args.check_only:
        make(args.source, args.out, args.first, args.last)
    if args.check or args.check_only:
        check(args.out, args.first, args.last)
    return 0


if __name__ == "__main__":
    sys.exit(main())
