"""Calibrate the consistency flag on the bundled highway frames, against the CDnet ground truth.

A is the background-subtraction tracks of ``data/highway/mog2`` (made by make_demo_mog2.py), B the
optical-flow motion segmentation of ``data/highway/motion`` (make_demo_motion.py); neither saw the
ground truth. The truth is ``data/highway/groundtruth``: its vehicles (255) cut into 8-connected
components, one truth object each; 85 and 170 are ignored, as CDnet scores them. A step (frame,
track of A) fails when A's track or B's best segment for it covers its truth vehicle with IoU
below 0.5.

Prints the average precision per consistency column, the paper's 0.33 over 5 frames and the best
operating point by F1, and saves the precision-recall figure (default docs/calibration-pr.png)::

    python examples/calibrate_highway.py [--data DIR] [--figure PATH] [--out DIR]

``--out`` also writes the calibration CSVs and the report's HTML fragment there.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import segconsist
from segconsist.io import open_frames
from segconsist.report import render_section

REPO = Path(__file__).resolve().parents[1]


def run(data: Path):
    """The calibration of the highway demo (A = mog2/, B = motion/, truth = groundtruth/)."""
    a = open_frames(data / "mog2")
    b = open_frames(data / "motion")
    c = segconsist.consistency(a, b, frame_numbers=a.numbers)
    truth = data / "groundtruth"
    return segconsist.calibrate(
        c,
        truth,
        a=a,
        b=b,
        truth_b=truth,
        truth_foreground=255,
        ignore_truth=(85, 170),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=REPO / "data" / "highway")
    parser.add_argument("--figure", type=Path, default=REPO / "docs" / "calibration-pr.png")
    parser.add_argument("--out", type=Path, help="write the CSVs and the HTML fragment here")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    cal = run(args.data)
    seconds = time.perf_counter() - start
    print(f"{cal!r}  ({seconds:.1f} s)")
    print(f"truth vehicles no track of A matches: {len(cal.missed)}")
    print(cal.summary.round(3).to_string(index=False))
    for point in cal.paper.values():
        print("paper   ", point.describe())
    print("best    ", cal.best.describe())
    cal.plot(args.figure)
    if args.out is not None:
        cal.write_csv(args.out)
        (args.out / "calibration.html").write_text(render_section(cal, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
