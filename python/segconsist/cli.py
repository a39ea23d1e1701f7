"""The ``segconsist`` command: the command line over :func:`segconsist.compare`.

``segconsist compare A B --out DIR`` parses its flags into the keywords of
:func:`segconsist.compare` (the job, in :mod:`segconsist.harness`), prints the summary and maps
exceptions to the exit status documented in ``--help``. ``segconsist demo`` calls the same
function on the bundled CDnet highway sequence. ``segconsist davis`` is the DAVIS 2017
evaluation of :mod:`segconsist.compat.davis` (its parser and runner are in ``_job.davis_command``).
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import threading
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from ._core import __version__
from ._job import ctc_command, mots_command
from ._job import davis_command as _davis_command
from ._job.command_support import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK
from ._job.command_support import EXIT_USAGE as EXIT_USAGE  # the status of a bad flag, for callers
from ._job.settings import CHUNK_FRAMES, DECODERS, DRAW_ORDERS, FORMATS, Settings
from ._report.page import plural
from ._shared.errors import ComparisonError, FrameReadError
from .analysis import MIN_FRAMES, THRESHOLD
from .harness import Comparison, Interrupted, compare, say
from .objects import LINK_MIN_IOU

_TRACEBACK = "SEGCONSIST_TRACEBACK"


def _frames_argument(text: str):
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected START:STOP (frame numbers START <= n < STOP; either may be "
            "left out) or START:STOP:STEP"
        )
    try:
        values = tuple(int(part) if part.strip() else None for part in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: START, STOP and STEP must be integers"
        ) from None
    if len(values) == 3 and values[2] is not None and values[2] <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: the step must be positive")
    return values + (None,) * (3 - len(values))


def _int_at_least(minimum: int):
    """An argparse type: an integer no smaller than `minimum`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} must be {minimum} or more")
        return value

    return parse


_positive_int = _int_at_least(1)
_count_int = _int_at_least(0)


def _failure(text: str) -> float:
    value = _fraction(text)
    if value == 0.0:
        raise argparse.ArgumentTypeError("0 must not be used: no IoU is below it")
    return value


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{value} must lie in [0, 1]")
    return value


# ----------------------------------------------------------------------------------------------
# The command line

_DESCRIPTION = """\
How well two pixel-wise segmentations of the same video frames agree, and where they stop
agreeing. For every frame and every object of A, the consistency |A_i & B_j| / |A_i | B_j|
with its best-matching segment of B (and the weak test over unions of segments); then the
stretches of frames where the two agree, the critical stretches where they do not, and the
paper's Table 1, written as tables, figures and one self-contained report.html."""

_COMPARE_EPILOG = """\
inputs:
  A and B are each a folder of label images, one per frame (PNG 8- or 16-bit grey, palette PNG
  read as palette indices, single-page TIFF; the frame number is the last run of digits in the
  file name), a multi-page TIFF, a .npy or .npz stack (T, H, W), or a zarr array. A may also be
  tracker output: MOT-challenge boxes (.txt/.csv: frame, id, left, top, width, height, ...) or
  polygons (.json), drawn into frames of B's size. Frames are paired by number; frames on one
  side only are reported and skipped (or fail the run with --strict).

output (in DIR):
  table.parquet, table.csv   one row per (frame, object): consistency, weak test, category
  summary.csv                the paper's Table 1: per object and in total
  review.csv                 the critical stretches, longest first
  figures/object-N.png       consistency over time per object (best segment, best two, unions)
  crops/                     overlays for the worst frames of the longest critical stretches
  report.html                all of it in one file: summary first, then the review list
  parts/, segconsist-run.json  the per-chunk tables and the journal that lets a run resume

resuming:
  Ctrl-C (or a crash) keeps every finished chunk of frames; running the same command again
  resumes after them. Options that only change the analysis of the whole sequence (--threshold,
  --min-frames, --speeds, crops) reuse the stored tables. --restart starts over. A folder that
  holds a different comparison, or files segconsist did not write, is refused (--restart,
  --force).

calibration (with --truth):
  calibration_curves.csv     precision, recall, F1 and counts of the flag at every threshold
  calibration_summary.csv    per column and min frames: average precision, best threshold
  calibration_steps.csv      per (frame, object): truth IoU of A (and of B), failure
  calibration_missed.csv     truth objects no object of A matches
  calibration-pr.png         the precision-recall figure; report.html gains its section

exit status: 0 done, 1 bad input or refused output folder (one message, no traceback),
2 bad command line, 130 interrupted (the finished chunks are kept).

examples:
  segconsist compare results/tracker results/flow --out review/
  segconsist compare gt/ motion/ --out out/ --components --link --foreground-a 255 \\
      --ignore-a 85 170 --frames 470:1000
  segconsist compare tracks.txt motion/ --out out/ --mot-origin 1
  segconsist compare tracks/ motion/ --out out/ --truth gt/ --truth-b gt/ \\
      --truth-foreground 255 --ignore-truth 85 170"""

_DEMO_EPILOG = """\
The demo compares the CDnet 2014 "highway" ground truth (A: the vehicles, value 255, as
connected components linked over frames into persistent ids; 85 and 170 ignored, 50 shadow
counted as background) with an optical-flow motion segmentation of the same 1231 frames
(B: data/highway/motion, made by examples/make_demo_motion.py). It is exactly a
`segconsist compare` command, printed at the start; the crops are drawn over the video
frames of data/highway/input (--video).

With --calibrate it is the second demo: A is an independent segmentation, background-
subtraction tracks (OpenCV MOG2, linked over frames: data/highway/mog2, made by
examples/make_demo_mog2.py), B the same motion segmentation, and the CDnet ground truth
(vehicles 255 cut into connected components; 85 and 170 not scored) judges both: the report's
calibration section says how many real failures the flag finds (recall), how many flags are
false alarms (precision), and which threshold and run length serve best.

Data: CDnet 2014 (changedetection.net), see data/highway/SOURCE.txt for the attribution and
citation."""


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    run = parser.add_argument_group("running")
    run.add_argument(
        "--threads",
        type=_positive_int,
        metavar="N",
        help="threads for decoding frames (default: every core)",
    )
    run.add_argument(
        "--decoder",
        choices=DECODERS,
        default="auto",
        help="who decodes PNG and TIFF files: segconsist's Rust decoder, with Pillow and "
        "tifffile for what it does not read (auto, the default), only it (rust), or Pillow "
        "and tifffile (pillow); the results are the same",
    )
    run.add_argument(
        "--max-pixels",
        type=_positive_int,
        metavar="N",
        default=None,
        help="the most pixels a frame file may have, checked on its header before it is "
        "decoded (default 178956970, Pillow's decompression-bomb threshold)",
    )
    run.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bar and no progress messages (the summary is still "
        "printed to standard output)",
    )
    run.add_argument(
        "--restart",
        action="store_true",
        help="start over instead of resuming, replacing the results segconsist wrote in DIR before",
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="write into DIR even if it holds files segconsist did not write (they are left alone)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``segconsist`` command."""

    parser = argparse.ArgumentParser(
        prog="segconsist",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"segconsist {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.required = True

    _add_compare_parser(commands)
    _add_demo_parser(commands)
    _davis_command.add_parser(commands)
    mots_command.add_parser(commands)
    ctc_command.add_parser(commands)
    return parser


def _add_compare_parser(commands) -> None:
    """The ``compare`` subcommand: its arguments, group by group."""
    compare = commands.add_parser(
        "compare",
        help="compare two segmentations on disk and write the report",
        description="Compare segmentation A (objects with persistent ids) with segmentation B\n"
        "(segments; their labels need not persist), frame by frame.",
        epilog=_COMPARE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    compare.add_argument("a", metavar="A", help="segmentation A: the objects")
    compare.add_argument("b", metavar="B", help="segmentation B: the segments")
    compare.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="DIR",
        help="output folder (created; resumed if it holds this comparison)",
    )
    _add_label_options(compare)
    _add_object_options(compare)
    _add_reading_options(compare)
    _add_analysis_options(compare)
    _add_truth_options(compare)
    _add_running_options(compare)


def _add_label_options(compare: argparse.ArgumentParser) -> None:
    """The compare flags of labels: what in A and B is an object, a segment, ignored."""
    labels = compare.add_argument_group("labels")
    labels.add_argument(
        "--ignore-a",
        type=int,
        nargs="+",
        default=[],
        metavar="V",
        help="values of A whose pixels take part in no count",
    )
    labels.add_argument(
        "--ignore-b",
        type=int,
        nargs="+",
        default=[],
        metavar="V",
        help="values of B whose pixels take part in no count",
    )
    labels.add_argument(
        "--background-a",
        type=int,
        default=0,
        metavar="V",
        help="the value of A that is no object (default 0)",
    )
    labels.add_argument(
        "--background-b",
        type=int,
        default=0,
        metavar="V",
        help="the value of B that is no segment, e.g. unsegmented pixels: they "
        "count in an object's area but match no segment (default 0)",
    )
    labels.add_argument(
        "--mask",
        metavar="FILE",
        help="region of interest: an image or .npy of the frames' size, non-zero "
        "inside; pixels outside take part in no count, and its edge counts "
        "as the border of the view",
    )
    labels.add_argument(
        "--frames",
        type=_frames_argument,
        metavar="START:STOP",
        help="only frame numbers START <= n < STOP (either may be left out)",
    )
    labels.add_argument(
        "--strict",
        action="store_true",
        help="fail when a frame is in A or B only, instead of skipping it",
    )


def _add_object_options(compare: argparse.ArgumentParser) -> None:
    """The compare flags of objects from foreground masks: components, linking."""
    objects = compare.add_argument_group("objects from foreground masks")
    objects.add_argument(
        "--components",
        action="store_true",
        help="A is a foreground mask: its connected components are the objects",
    )
    objects.add_argument(
        "--link",
        action="store_true",
        help="give A's objects persistent ids by best overlap with the previous "
        "frame (with --components: the components; else A's per-frame "
        "labels)",
    )
    objects.add_argument(
        "--foreground-a",
        type=int,
        nargs="+",
        default=[],
        metavar="V",
        help="with --components: the values of A that are foreground (default: "
        "every value but the background and the ignored ones)",
    )
    objects.add_argument(
        "--min-size",
        type=_count_int,
        default=0,
        metavar="PX",
        help="with --components/--link: drop components smaller than this",
    )
    objects.add_argument(
        "--connectivity",
        type=int,
        choices=(1, 2),
        default=2,
        help="components: 1 for 4-neighbours, 2 for 8-neighbours (default)",
    )
    objects.add_argument(
        "--link-min-iou",
        type=_fraction,
        default=LINK_MIN_IOU,
        metavar="X",
        help="linking: least IoU of a component with the previous object "
        f"(default {LINK_MIN_IOU:g})",
    )
    objects.add_argument(
        "--link-min-overlap",
        type=_fraction,
        default=0.0,
        metavar="X",
        help="linking: least share of the smaller of the two that overlaps (default 0)",
    )


def _add_reading_options(compare: argparse.ArgumentParser) -> None:
    """The compare flags of reading: formats, patterns, offsets, frames, decoders."""
    formats = compare.add_argument_group("reading")
    formats.add_argument(
        "--format-a", choices=FORMATS, help="format of A (default: told from the path)"
    )
    formats.add_argument(
        "--format-b", choices=FORMATS, help="format of B (default: told from the path)"
    )
    formats.add_argument("--pattern-a", metavar="GLOB", help="folders: which files of A are frames")
    formats.add_argument("--pattern-b", metavar="GLOB", help="folders: which files of B are frames")
    formats.add_argument(
        "--offset-a", type=int, default=0, metavar="N", help="add N to every frame number of A"
    )
    formats.add_argument(
        "--offset-b", type=int, default=0, metavar="N", help="add N to every frame number of B"
    )
    formats.add_argument(
        "--mot-origin",
        type=int,
        choices=(0, 1),
        default=0,
        help="MOT boxes: pixel coordinate of the first row and column (the MOT "
        "devkit counts from 1; default 0)",
    )
    formats.add_argument(
        "--mot-min-conf", type=float, metavar="X", help="MOT boxes: skip rows whose conf is below X"
    )
    formats.add_argument(
        "--draw-order",
        choices=DRAW_ORDERS,
        default="file",
        help="MOT boxes and polygons: which object is drawn on top where they "
        "overlap (default: the later in the file)",
    )


def _add_analysis_options(compare: argparse.ArgumentParser) -> None:
    """The compare flags of analysis: thresholds, stretches, crops, figures."""
    analysis = compare.add_argument_group("analysis")
    analysis.add_argument(
        "--threshold",
        type=_fraction,
        default=THRESHOLD,
        metavar="X",
        help=f"consistency a frame must exceed to be good (default {THRESHOLD:g})",
    )
    analysis.add_argument(
        "--min-frames",
        type=_positive_int,
        default=MIN_FRAMES,
        metavar="N",
        help="shortest run of good frames that counts as a good stretch (default 5)",
    )
    analysis.add_argument(
        "--speeds",
        metavar="FILE",
        help="CSV with columns frame, object, speed (pixels per frame), for "
        "the standing and stopping/starting categories",
    )
    analysis.add_argument(
        "--review-crops",
        type=_count_int,
        default=40,
        metavar="N",
        help="draw crops for the N longest critical stretches (default 40)",
    )
    analysis.add_argument(
        "--crops-per-stretch",
        type=_count_int,
        default=2,
        metavar="N",
        help="worst frames drawn per critical stretch (default 2)",
    )
    analysis.add_argument(
        "--strip-frames",
        type=_count_int,
        default=1000,
        metavar="N",
        help="the frame-by-frame review holds at most N frames in all: stretches in the "
        "page's order get theirs while they fit (default 1000)",
    )
    analysis.add_argument(
        "--object-figures",
        type=_count_int,
        default=200,
        metavar="N",
        help="draw the curves of at most N objects, those present in most "
        "frames first (default 200)",
    )
    analysis.add_argument(
        "--video",
        metavar="DIR",
        help="the original video frames (JPEG, PNG or WebP, paired by the number in the file "
        "name like the label frames): the report's crops are drawn over them (a frame "
        "without one is drawn on grey)",
    )


def _add_truth_options(compare: argparse.ArgumentParser) -> None:
    """The compare flags of calibration against ground truth."""
    truth = compare.add_argument_group(
        "calibration against ground truth",
        "Score the flag (a step not in a good stretch) against failures seen in ground truth: "
        "precision, recall and the best threshold and run length (segconsist.calibrate).",
    )
    truth.add_argument(
        "--truth",
        metavar="DIR",
        help="ground truth of A's objects (any form A may take but tracker output), holding "
        "every frame compared; matched to A's objects by best IoU per frame",
    )
    truth.add_argument(
        "--truth-b",
        metavar="DIR",
        help="ground truth to judge B's best segments by (usually the same as --truth); "
        "without it only A's failures count",
    )
    truth.add_argument(
        "--truth-foreground",
        type=int,
        nargs="+",
        default=[],
        metavar="V",
        help="truth values that are objects, cut into connected components (default: the "
        "truth's labels are the objects)",
    )
    truth.add_argument(
        "--ignore-truth",
        type=int,
        nargs="+",
        default=[],
        metavar="V",
        help="truth values whose pixels take part in no count (CDnet: 85 170)",
    )
    truth.add_argument(
        "--failure-below",
        type=_failure,
        default=0.5,
        metavar="X",
        help="a step fails when its truth IoU is below X (default 0.5)",
    )


def _add_running_options(compare: argparse.ArgumentParser) -> None:
    """The compare flags of how to run: chunks, threads, resuming, scaling out."""
    compare.add_argument(
        "--chunk-frames", type=_positive_int, default=CHUNK_FRAMES, help=argparse.SUPPRESS
    )
    _add_run_options(compare)
    scale = compare.add_argument_group(
        "scaling out (needs pip install 'segconsist[dask]')",
        "Read and count the frames as dask.distributed tasks, one per chunk of frames; the "
        "results are the same as without. Not with --link (linking over frames is sequential).",
    )
    where = scale.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on the dask.distributed scheduler at ADDRESS (e.g. "
        "tcp://host:8786); its workers must be able to read A, B at the "
        "same paths",
    )
    where.add_argument(
        "--dask",
        action="store_true",
        help="start a local dask.distributed cluster for the run, with --threads "
        "single-threaded worker processes (default: one per core)",
    )


def _add_demo_parser(commands) -> None:
    """The ``demo`` subcommand."""
    demo = commands.add_parser(
        "demo",
        help="run the comparison on the bundled CDnet highway sequence",
        description="Compare the bundled CDnet 2014 highway ground truth with a motion\n"
        "segmentation of the same frames and write the report.",
        epilog=_DEMO_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    demo.add_argument(
        "--out",
        type=Path,
        default=Path("segconsist-demo"),
        metavar="DIR",
        help="output folder (default ./segconsist-demo)",
    )
    demo.add_argument(
        "--data",
        type=Path,
        metavar="DIR",
        help="the demo data folder with groundtruth/ and motion/ (default: "
        "$SEGCONSIST_DEMO_DATA, else data/highway of the source tree or of "
        "the current folder)",
    )
    demo.add_argument(
        "--frames",
        type=_frames_argument,
        metavar="START:STOP",
        help="only frame numbers START <= n < STOP",
    )
    demo.add_argument(
        "--calibrate",
        action="store_true",
        help="the second demo: MOG2 tracks (data/highway/mog2) against the motion "
        "segmentation, both judged by the ground truth; the report answers how well the flag "
        "finds their failures",
    )
    _add_run_options(demo)


#: The keywords of compare() that the compare command takes as flags of the same name (the
#: others are how to run and what to record, set below).
_OPTIONS = tuple(
    item.name
    for item in fields(Settings)
    if item.name
    not in ("a", "b", "out", "report", "figures", "progress", "command", "title", "notes")
)


def _run(a: str, b: str, out: Path, options: dict[str, Any], *, quiet: bool) -> Comparison:
    return compare(a, b, out, progress=False if quiet else None, **options)


def _compare_command(args: argparse.Namespace, argv: Sequence[str]) -> Comparison:
    missing = [name for name in _OPTIONS if not hasattr(args, name)]
    if missing:  # a Settings field without its flag is a bug here, never a silent None
        raise RuntimeError(f"segconsist compare has no flag for {', '.join(missing)}")
    options = {name: getattr(args, name) for name in _OPTIONS}
    options["dask"] = bool(options["dask"])
    options["command"] = shlex.join(["segconsist", *argv])
    return _run(args.a, args.b, args.out, options, quiet=args.quiet)


# ----------------------------------------------------------------------------------------------
# The demo

#: The demo's options: the CDnet highway ground truth against the bundled motion segmentation.
DEMO_OPTIONS: dict[str, Any] = dict(
    components=True, link=True, foreground_a=(255,), ignore_a=(85, 170), min_size=30
)
DEMO_TITLE = "segconsist demo: CDnet 2014 highway, ground truth against motion segmentation"
DEMO_NOTES = [
    "A: the vehicles of the CDnet 2014 highway ground truth (value 255), connected components "
    "of at least 30 pixels linked over frames into persistent object ids; 85 (outside the "
    "region of interest) and 170 (unknown) are ignored, 50 (shadow) is background.",
    "B: an optical-flow motion segmentation of the same frames (OpenCV Farneback flow cut at "
    "flow discontinuities; label 1 the stationary segment, 2.. moving segments, 0 "
    "unsegmented), made by examples/make_demo_motion.py.",
    "Data: CDnet 2014 (changedetection.net): N. Goyette et al., CVPRW 2012; Y. Wang et al., "
    "CDW-2014. See data/highway/SOURCE.txt.",
    "No speeds are given, so no step is classed standing or stopping/starting.",
]


#: The second demo (``demo --calibrate``): MOG2 tracks against the motion segmentation, judged by
#: the ground truth.
CALIBRATE_OPTIONS: dict[str, Any] = dict(truth_foreground=(255,), ignore_truth=(85, 170))
CALIBRATE_TITLE = "segconsist demo: CDnet 2014 highway, MOG2 tracks against motion segmentation"
CALIBRATE_NOTES = [
    "A: background-subtraction tracks (OpenCV MOG2, cleaned and linked over frames into "
    "persistent ids), made by examples/make_demo_mog2.py; it never saw the ground truth.",
    DEMO_NOTES[1],
    "Truth: the CDnet 2014 highway ground truth, its vehicles (255) cut into 8-connected "
    "components, one truth object each, matched to A's tracks by best IoU per frame; 85 "
    "(outside the region of interest) and 170 (unknown) are not scored. A step fails when A's "
    "track or B's best segment for it covers its vehicle with IoU below 0.5.",
    DEMO_NOTES[2],
]


def _demo_data(explicit: Path | None, need: Sequence[str] = ("groundtruth", "motion")) -> Path:
    candidates = []
    if explicit is not None:
        candidates.append(explicit)
    elif os.environ.get("SEGCONSIST_DEMO_DATA"):
        candidates.append(Path(os.environ["SEGCONSIST_DEMO_DATA"]))
    else:
        # a source checkout (editable install, or running from the tree), then the current folder
        candidates.append(Path(__file__).resolve().parents[2] / "data" / "highway")
        candidates.append(Path.cwd() / "data" / "highway")
    for folder in candidates:
        if all((folder / name).is_dir() for name in need):
            return folder
    tried = ", ".join(str(folder) for folder in candidates)
    holding = " and ".join(f"{name}/" for name in need)
    raise ComparisonError(
        f"cannot find the demo data (a folder with {holding}; looked in {tried}); "
        "run from a clone of segconsist, or pass --data DIR or set SEGCONSIST_DEMO_DATA"
    )


def _flags(options: dict[str, Any]) -> list[str]:
    """The flags of the compare command that give these keywords."""
    flags: list[str] = []
    for name, value in options.items():
        flag = "--" + name.replace("_", "-")
        if value is None:
            continue
        if value is True:
            flags.append(flag)
        elif name == "frames" and value is not None:
            start, stop, step = value
            text = f"{'' if start is None else start}:{'' if stop is None else stop}"
            flags += [flag, text + ("" if step is None else f":{step}")]
        elif isinstance(value, (tuple, list)):
            flags += [flag, *map(str, value)]
        elif value is not None and value is not False:
            flags += [flag, str(value)]
    return flags


def _demo_command(args: argparse.Namespace) -> Comparison:
    if args.calibrate:
        data = _demo_data(args.data, ("groundtruth", "motion", "mog2"))
        a, b, truth = str(data / "mog2"), str(data / "motion"), str(data / "groundtruth")
        options = dict(truth=truth, truth_b=truth, **CALIBRATE_OPTIONS)
        title, notes = CALIBRATE_TITLE, CALIBRATE_NOTES
    else:
        data = _demo_data(args.data)
        a, b = str(data / "groundtruth"), str(data / "motion")
        options, title, notes = dict(DEMO_OPTIONS), DEMO_TITLE, DEMO_NOTES
    options.update(frames=args.frames, threads=args.threads)
    if args.decoder != "auto":
        options["decoder"] = args.decoder
    if args.max_pixels is not None:
        options["max_pixels"] = args.max_pixels
    if (data / "input").is_dir():  # the video frames of the demo's range, for the crops
        options["video"] = str(data / "input")
    run_flags = {name: getattr(args, name) for name in ("quiet", "restart", "force")}
    argv = ["compare", a, b, "--out", str(args.out), *_flags(options), *_flags(run_flags)]
    options.update(restart=args.restart, force=args.force)
    options.update(command=shlex.join(["segconsist", *argv]), title=title, notes=notes)
    say("the demo is this command:", quiet=args.quiet)
    say(f"  {options['command']}", quiet=args.quiet)
    return _run(a, b, args.out, options, quiet=args.quiet)


# ----------------------------------------------------------------------------------------------
# The summary on the terminal


def _print_summary(comparison: Comparison) -> None:
    summary = comparison.summary
    numbers, settings = comparison.frames, comparison.settings
    n_steps = summary.attrs.get("n_steps", 0)
    objects = [index for index in summary.index if not isinstance(index, str)]
    lines = [
        f"compared {len(numbers)} frames ({numbers[0]}–{numbers[-1]}): "
        f"{len(objects)} objects, {n_steps} potential tracking steps "
        f"(threshold {settings.threshold:g}, good stretches of at least {settings.min_frames} "
        "frames)",
        "",
        "Table 1 (per object; counts of steps per category)",
    ]
    shown = summary.loc[objects[:25]] if len(objects) > 25 else summary.loc[objects]
    body = summary.loc[list(shown.index) + ["total", "percent", "percent without standing"]]
    body = body.rename(columns={name: _SHORT.get(name, name) for name in body.columns})
    body = body.map(_cell)
    text = body.to_string()
    lines += text.splitlines()
    if len(objects) > 25:
        lines.append(f"... {len(objects) - 25} more objects in summary.csv")
    lines += [""] + _review_lines(comparison, objects)
    calibration = comparison.calibration
    if calibration is not None:
        lines += ["", f"calibration against ground truth: {calibration}"]
    lines.append(f"report: {settings.out / 'report.html'}")
    print("\n".join(lines), flush=True)


def _review_lines(comparison: Comparison, objects: Sequence[Any]) -> list[str]:
    """What the review list holds: the critical stretches, or the test they had to fail, and
    the other patterns seen."""
    review, settings = comparison.review, comparison.settings
    if len(review):
        top = {name: review[name].iloc[0] for name in review.columns}
        lines = [
            f"{plural(len(review), 'critical stretch', 'critical stretches')} to review; the "
            f"longest: object {int(top['object'])}, frames {int(top['first_frame'])}–"
            f"{int(top['last_frame'])} ({plural(int(top['n_frames']), 'frame')}, mean "
            f"consistency {top['mean_consistency']:.2f})"
        ]
    elif not objects:
        return ["A has no objects in these frames: nothing to review"]
    else:
        lines = [
            f"no critical stretches: every step is good (best segment above "
            f"{settings.threshold:g} in at least "
            f"{plural(settings.min_frames, 'consecutive frame')})"
        ]
    patterns = comparison.patterns
    kinds = {} if patterns is None else patterns["kind"].value_counts().to_dict()
    for kind, count in kinds.items():
        top = patterns[patterns["kind"] == kind].iloc[0]
        lines.append(
            f"{plural(int(count), kind + ' stretch', kind + ' stretches')} outside the critical "
            f"ones; {'the longest: ' if count > 1 else ''}object {int(top['object'])}, "
            f"frames {int(top['first_frame'])}–"
            f"{int(top['last_frame'])} ({plural(int(top['n_frames']), 'frame')}, best segment "
            f"{top['mean_consistency']:.2f}, best union {top['mean_best_union']:.2f})"
        )
    if not len(review) and not kinds:
        lines.append("and no over-segmented or spill-over stretch was seen either")
    return lines


def _cell(value: Any) -> Any:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return ""
    return f"{value:.1f}" if isinstance(value, float) else value


_SHORT = {
    "first_frame": "first",
    "last_frame": "last",
    "n_frames": "frames",
    "good": "A good",
    "standing": "B standing",
    "stopping_starting": "C stop/start",
    "segmentation_problem": "D segm.",
    "other": "E other",
}


# ----------------------------------------------------------------------------------------------
# Entry point


def _on_sigterm(signum, frame):  # pragma: no cover - exercised by a subprocess test
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``segconsist`` command; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)
    if args.command == "davis":  # handles its own errors and interruption
        return _davis_command.run(args)
    if args.command == "mots":  # handles its own errors and interruption
        return mots_command.run(args)
    if args.command == "ctc":  # likewise
        return ctc_command.run(args)
    previous_handler = None
    if threading.current_thread() is threading.main_thread():
        previous_handler = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        if args.command == "demo":
            comparison = _demo_command(args)
        else:
            comparison = _compare_command(args, argv)
        _print_summary(comparison)
        return EXIT_OK
    except ComparisonError as error:
        print(f"segconsist: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    except Interrupted as error:
        print(f"\nsegconsist: {error}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print("\nsegconsist: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as error:
        if os.environ.get(_TRACEBACK):
            raise
        if isinstance(error, FrameReadError):
            print(f"segconsist: error: {error}", file=sys.stderr)
        elif isinstance(error, OSError):
            where = f": {error.filename}" if error.filename else ""
            print(f"segconsist: error: {error.strerror or error}{where}", file=sys.stderr)
        elif isinstance(error, ImportError):
            print(f"segconsist: error: {error} (pip install 'segconsist[cli]')", file=sys.stderr)
        elif isinstance(error, MemoryError):
            print("segconsist: error: out of memory", file=sys.stderr)
        else:
            print(
                f"segconsist: error: internal error, {type(error).__name__}: {error} (a bug "
                f"in segconsist; set {_TRACEBACK}=1 to see where)",
                file=sys.stderr,
            )
        return EXIT_ERROR
    finally:
        if previous_handler is not None:
            signal.signal(signal.SIGTERM, previous_handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
