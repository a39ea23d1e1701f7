"""Make the demo's video frames: the CDnet highway input frames 470..1700, re-encoded small.

The report draws its crops over the original video when it is given (`--video DIR`). The CDnet
input frames of the demo's range take 18.4 MB as JPEG, more than the rest of the demo data, and
they carry sensor noise and JPEG artefacts that no per-frame codec compresses well. They are made
smaller here in two steps, each chosen by measuring the size of every 50th frame:

1. a Gaussian blur of BLUR_RADIUS px, which removes the noise but keeps every vehicle edge that a
   crop of a few dozen pixels shows;
2. lossy WebP at QUALITY (Pillow reads WebP like JPEG and PNG, and libwebp comes with its wheels).

Measured on frames 470, 520, ..., 1670 and extrapolated to the 1,231 frames: JPEG at quality 50
without the blur 14 MB, grey JPEG at quality 35 8.6 MB, JPEG at 40 after the blur 8.0 MB, WebP at
40 after the blur 5.0 MB (the choice).

Outputs: ``--out``/inNNNNNN.webp, one per frame, numbered as the source (default:
data/highway/input of this repository). The output is deterministic for a given Pillow/libwebp.

Regenerate with:
    pip install pillow
    python examples/make_demo_video.py --source PATH/TO/cdnet2014_highway
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from PIL import Image, ImageFilter

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "data" / "highway" / "input"

FIRST_FRAME, LAST_FRAME = 470, 1700  # the frames with ground truth (temporalROI.txt)
BLUR_RADIUS = 0.8  # px, Gaussian standard deviation
QUALITY = 40  # WebP quality, 0..100
METHOD = 6  # WebP effort, 0 (fast) .. 6 (smallest)


def convert(source: Path, target: Path) -> int:
    """Write one re-encoded frame atomically; returns its size in bytes."""
    with Image.open(source) as image:
        smooth = image.convert("RGB").filter(ImageFilter.GaussianBlur(BLUR_RADIUS))
    partial = target.with_name(target.name + ".tmp")
    smooth.save(partial, "WEBP", quality=QUALITY, method=METHOD)
    os.replace(partial, target)
    return target.stat().st_size


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--source", type=Path, required=True, help="CDnet highway folder (holding input/)"
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where to write the frames")
    parser.add_argument("--first", type=int, default=FIRST_FRAME)
    parser.add_argument("--last", type=int, default=LAST_FRAME)
    args = parser.parse_args(argv)
    frames = args.source / "input"
    if not frames.is_dir():
        parser.error(f"no input/ folder in {args.source}")
    args.out.mkdir(parents=True, exist_ok=True)
    total = 0
    for number in range(args.first, args.last + 1):
        source = frames / f"in{number:06d}.jpg"
        if not source.is_file():
            parser.error(f"{source} is missing")
        total += convert(source, args.out / f"in{number:06d}.webp")
    count = args.last - args.first + 1
    print(f"{count} frames, {total / 1e6:.1f} MB in {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
