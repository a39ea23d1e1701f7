"""The ``segconsist`` command: compare two segmentations on disk, and the bundled demo.

``segconsist compare A B --out DIR`` reads two sequences of label frames (folders of PNG/TIFF,
multi-page TIFF, .npy/.npz stacks, zarr arrays, or tracker output as MOT boxes or polygons),
pairs them by frame number, computes the consistency test frame by frame and writes a report
that sends a person to the critical stretches. ``segconsist demo`` runs it on the bundled CDnet
highway sequence.

The run is incremental: the per-frame contingency tables are written in chunks of frames (one
``parts/part-NNNNNN.npz`` per chunk, written under a temporary name and renamed into place),
and a journal (``segconsist-run.json``, the folder's manifest) lists the finished chunks under
a hash of everything the tables depend on. Ctrl-C or a crash leaves the finished chunks; the
same command run again resumes after them. Everything that spans frames (stretches, Table 1,
figures, the report) is computed from all the chunks at the end, so a resumed run writes
exactly what an uninterrupted one would. Linking components over frames carries state from
frame to frame: each chunk stores the linker's state after its last frame, and a resumed run
starts the linker from it.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import functools
import hashlib
import json
import os
import shlex
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .report import atomic_path as _atomic
from .report import write_bytes_atomically as _write_bytes

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

MANIFEST = "segconsist-run.json"
LOCK = ".segconsist.lock"
PARTS = "parts"
SCHEMA = 1
TOOL = "segconsist compare"
#: Frames per part file: small enough that an interruption loses little, large enough that the
#: journal stays short.
CHUNK_FRAMES = 100
#: With --components or --link, pixels of A holding an ``--ignore-a`` value get this label,
#: which the kernel then leaves out of every count.
_IGNORED = np.uint32(np.iinfo(np.uint32).max)

# Test hooks (hidden): stop with KeyboardInterrupt after N chunks written by this process; die
# by SIGKILL after writing the next chunk's temporary file but before renaming it; sleep this
# many seconds after each chunk (so that a test can send a real signal mid-run).
_STOP_AFTER = "SEGCONSIST_TEST_STOP_AFTER"
_CRASH_AFTER = "SEGCONSIST_TEST_CRASH_AFTER"
_CHUNK_DELAY = "SEGCONSIST_TEST_CHUNK_DELAY"
_TRACEBACK = "SEGCONSIST_TRACEBACK"


class CommandError(Exception):
    """Something the user can fix; printed as one message, without a traceback."""


def _say(message: str, *, quiet: bool = False) -> None:
    if not quiet:
        print(f"segconsist: {message}", file=sys.stderr, flush=True)


def _write_json(path: Path, value: Any) -> None:
    _write_bytes(path, (json.dumps(value, indent=1, sort_keys=True) + "\n").encode())


# ----------------------------------------------------------------------------------------------
# Settings


@dataclass
class Settings:
    """Everything a comparison depends on, resolved from the command line."""

    a: str
    b: str
    out: Path
    format_a: str | None = None
    format_b: str | None = None
    pattern_a: str | None = None
    pattern_b: str | None = None
    offset_a: int = 0
    offset_b: int = 0
    mot_origin: int = 0
    mot_min_conf: float | None = None
    draw_order: str = "file"
    ignore_a: tuple[int, ...] = ()
    ignore_b: tuple[int, ...] = ()
    background_a: int = 0
    background_b: int = 0
    foreground_a: tuple[int, ...] = ()
    components: bool = False
    link: bool = False
    min_size: int = 0
    connectivity: int = 2
    link_min_iou: float = 0.1
    link_min_overlap: float = 0.0
    mask: str | None = None
    frames: tuple[int | None, int | None, int | None] | None = None
    strict: bool = False
    chunk_frames: int = CHUNK_FRAMES
    # analysis of the whole sequence (does not touch the per-frame tables)
    threshold: float = 0.33
    min_frames: int = 5
    speeds: str | None = None
    review_crops: int = 40
    crops_per_stretch: int = 2
    object_figures: int = 200
    # how to run
    threads: int | None = None
    scheduler: str | None = None  # a dask.distributed scheduler address
    dask: bool = False  # a local dask.distributed cluster of --threads worker processes
    quiet: bool = False
    restart: bool = False
    force: bool = False
    command: str = ""
    title: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def mode(self) -> str:
        if self.link:
            return "link-components" if self.components else "link-labels"
        return "components" if self.components else "labels"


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

exit status: 0 done, 1 bad input or refused output folder (one message, no traceback),
2 bad command line, 130 interrupted (the finished chunks are kept).

examples:
  segconsist compare results/tracker results/flow --out review/
  segconsist compare gt/ motion/ --out out/ --components --link --foreground-a 255 \\
      --ignore-a 85 170 --frames 470:1000
  segconsist compare tracks.txt motion/ --out out/ --mot-origin 1"""

_DEMO_EPILOG = """\
The demo compares the CDnet 2014 "highway" ground truth (A: the vehicles, value 255, as
connected components linked over frames into persistent ids; 85 and 170 ignored, 50 shadow
counted as background) with an optical-flow motion segmentation of the same 1231 frames
(B: data/highway/motion, made by examples/make_demo_motion.py). It is exactly a
`segconsist compare` command, printed at the start. Data: CDnet 2014 (changedetection.net),
see data/highway/SOURCE.txt for the attribution and citation."""

_FORMATS = ("folder", "tiff", "npy", "npz", "zarr", "mot", "polygons")


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    run = parser.add_argument_group("running")
    run.add_argument(
        "--threads",
        type=_positive_int,
        metavar="N",
        help="threads for decoding frames (default: every core)",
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
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="segconsist",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"segconsist {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.required = True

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
        default=0.1,
        metavar="X",
        help="linking: least IoU of a component with the previous object (default 0.1)",
    )
    objects.add_argument(
        "--link-min-overlap",
        type=_fraction,
        default=0.0,
        metavar="X",
        help="linking: least share of the smaller of the two that overlaps (default 0)",
    )

    formats = compare.add_argument_group("reading")
    formats.add_argument(
        "--format-a", choices=_FORMATS, help="format of A (default: told from the path)"
    )
    formats.add_argument(
        "--format-b", choices=_FORMATS, help="format of B (default: told from the path)"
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
        choices=("file", "smaller", "bottom"),
        default="file",
        help="MOT boxes and polygons: which object is drawn on top where they "
        "overlap (default: the later in the file)",
    )

    analysis = compare.add_argument_group("analysis")
    analysis.add_argument(
        "--threshold",
        type=_fraction,
        default=0.33,
        metavar="X",
        help="consistency a frame must exceed to be good (default 0.33)",
    )
    analysis.add_argument(
        "--min-frames",
        type=_positive_int,
        default=5,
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
        "--object-figures",
        type=_count_int,
        default=200,
        metavar="N",
        help="draw the curves of at most N objects, those present in most "
        "frames first (default 200)",
    )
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
    _add_run_options(demo)
    return parser


def _settings_from_compare(args: argparse.Namespace, argv: Sequence[str]) -> Settings:
    if args.foreground_a and not args.components:
        raise CommandError("--foreground-a needs --components (A is then a foreground mask)")
    if (args.min_size or args.connectivity != 2) and not (args.components or args.link):
        raise CommandError("--min-size and --connectivity need --components or --link")
    scheduler, local = getattr(args, "scheduler", None), getattr(args, "dask", False)
    if scheduler is not None or local:
        flag = "--dask" if local else "--scheduler"
        if args.link:
            raise CommandError(
                f"--link cannot run with {flag}: linking objects over frames is sequential "
                "(each frame needs the one before) and cannot be split into tasks; leave out "
                f"{flag} or --link"
            )
        if scheduler is not None and ":" not in scheduler:
            raise CommandError(
                f"--scheduler {scheduler}: not a dask.distributed address (e.g. tcp://host:8786)"
            )
        _import_dask(flag)
    return Settings(
        a=args.a,
        b=args.b,
        out=args.out,
        format_a=args.format_a,
        format_b=args.format_b,
        pattern_a=args.pattern_a,
        pattern_b=args.pattern_b,
        offset_a=args.offset_a,
        offset_b=args.offset_b,
        mot_origin=args.mot_origin,
        mot_min_conf=args.mot_min_conf,
        draw_order=args.draw_order,
        ignore_a=tuple(args.ignore_a),
        ignore_b=tuple(args.ignore_b),
        background_a=args.background_a,
        background_b=args.background_b,
        foreground_a=tuple(args.foreground_a),
        components=args.components,
        link=args.link,
        min_size=args.min_size,
        connectivity=args.connectivity,
        link_min_iou=args.link_min_iou,
        link_min_overlap=args.link_min_overlap,
        mask=args.mask,
        frames=args.frames,
        strict=args.strict,
        chunk_frames=args.chunk_frames,
        threshold=args.threshold,
        min_frames=args.min_frames,
        speeds=args.speeds,
        review_crops=args.review_crops,
        crops_per_stretch=args.crops_per_stretch,
        object_figures=args.object_figures,
        threads=args.threads,
        quiet=args.quiet,
        restart=args.restart,
        force=args.force,
        scheduler=scheduler,
        dask=local,
        command=shlex.join(["segconsist", *argv]),
    )


# ----------------------------------------------------------------------------------------------
# The demo


def _demo_data(explicit: Path | None) -> Path:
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
        if (folder / "groundtruth").is_dir() and (folder / "motion").is_dir():
            return folder
    tried = ", ".join(str(folder) for folder in candidates)
    raise CommandError(
        f"cannot find the demo data (a folder with groundtruth/ and motion/; looked in {tried}); "
        "run from a clone of segconsist, or pass --data DIR or set SEGCONSIST_DEMO_DATA"
    )


def _demo_settings(args: argparse.Namespace) -> Settings:
    data = _demo_data(args.data)
    argv = [
        "compare",
        str(data / "groundtruth"),
        str(data / "motion"),
        "--out",
        str(args.out),
        "--components",
        "--link",
        "--foreground-a",
        "255",
        "--ignore-a",
        "85",
        "170",
        "--min-size",
        "30",
    ]
    if args.frames is not None:
        start, stop, step = args.frames
        text = f"{'' if start is None else start}:{'' if stop is None else stop}"
        argv += ["--frames", text + ("" if step is None else f":{step}")]
    for flag in ("threads",):
        if getattr(args, flag) is not None:
            argv += [f"--{flag}", str(getattr(args, flag))]
    for flag in ("quiet", "restart", "force"):
        if getattr(args, flag):
            argv.append(f"--{flag}")
    parsed = build_parser().parse_args(argv)
    settings = _settings_from_compare(parsed, argv)
    settings.title = "segconsist demo: CDnet 2014 highway, ground truth against motion segmentation"
    settings.notes = [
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
    return settings


# ----------------------------------------------------------------------------------------------
# Opening the inputs


@dataclass
class Inputs:
    source_a: Any
    source_b: Any
    numbers: np.ndarray  # the paired frame numbers, in order
    only_a: np.ndarray
    only_b: np.ndarray
    shape: tuple[int, int]
    mask: np.ndarray | None
    speeds: Any  # pandas.DataFrame or None


def _open_options(
    path: str, *, format, pattern, offset, settings: Settings, shape=None
) -> dict[str, Any]:
    """The keywords of open_frames for one side (the dask workers open it with them too)."""
    options: dict[str, Any] = dict(format=format, offset=offset)
    if pattern is not None:
        options["pattern"] = pattern
    guessed = format
    if guessed is None:
        suffix = Path(path).suffix.lower()
        guessed = {".txt": "mot", ".csv": "mot", ".json": "polygons"}.get(suffix)
    if guessed in ("mot", "polygons"):
        options.update(shape=shape, order=settings.draw_order)
        if guessed == "mot":
            options.update(origin=settings.mot_origin, min_conf=settings.mot_min_conf)
    return options


def _open_source(path: str, *, format, pattern, offset, frames, settings: Settings, shape=None):
    from .io import open_frames

    options = _open_options(
        path, format=format, pattern=pattern, offset=offset, settings=settings, shape=shape
    )
    source = open_frames(path, **options)
    if frames is not None:
        source = source.select(slice(*frames))
    return source


def _read_mask(path: str, shape: tuple[int, int]) -> np.ndarray:
    file = Path(path)
    if not file.is_file():
        raise CommandError(f"--mask {path}: no such file")
    try:
        if file.suffix.lower() == ".npy":
            values = np.load(file, allow_pickle=False)
        else:
            from PIL import Image

            with Image.open(file) as image:
                plain = image.mode in ("1", "L", "P", "I", "I;16")
                values = np.asarray(image if plain else image.convert("L"))
    except Exception as error:  # any decoder error means the file is unreadable
        raise CommandError(f"--mask {path}: cannot read it as an image or .npy ({error})") from None
    if values.ndim == 3:
        values = values.any(axis=2)
    if values.shape != tuple(shape):
        raise CommandError(
            f"--mask {path} has shape {values.shape}, but the frames have shape {tuple(shape)}"
        )
    return np.ascontiguousarray(values != 0)


def _read_speeds(path: str):
    import pandas as pd

    file = Path(path)
    if not file.is_file():
        raise CommandError(f"--speeds {path}: no such file")
    try:
        speeds = pd.read_csv(file)
    except Exception as error:
        raise CommandError(f"--speeds {path}: cannot read it as CSV ({error})") from None
    missing = {"frame", "object", "speed"} - set(speeds.columns)
    if missing:
        raise CommandError(
            f"--speeds {path}: needs columns frame, object, speed; it has "
            f"{', '.join(map(str, speeds.columns)) or 'none'}"
        )
    for column in ("frame", "object", "speed"):
        if not pd.api.types.is_numeric_dtype(speeds[column]):
            raise CommandError(f"--speeds {path}: column {column} must hold numbers")
    return speeds[["frame", "object", "speed"]]


def _open_inputs(settings: Settings) -> Inputs:
    try:
        return _open_inputs_checked(settings)
    except (ValueError, TypeError) as error:  # FrameReadError, and options that do not apply
        raise CommandError(str(error)) from None


def _open_inputs_checked(settings: Settings) -> Inputs:
    from .io import pair_frames, read_pairs

    source_b = _open_source(
        settings.b,
        format=settings.format_b,
        pattern=settings.pattern_b,
        offset=settings.offset_b,
        frames=settings.frames,
        settings=settings,
    )
    source_a = _open_source(
        settings.a,
        format=settings.format_a,
        pattern=settings.pattern_a,
        offset=settings.offset_a,
        frames=settings.frames,
        settings=settings,
        shape=tuple(source_b.shape),
    )
    numbers, only_a, only_b = pair_frames(source_a, source_b, strict=settings.strict)
    # Read one pair now: a wrong dtype or shape fails before anything is written.
    first = int(numbers[0])
    for _, frame_a, _ in read_pairs(source_a, source_b, [first], threads=1):
        shape = tuple(int(size) for size in frame_a.shape)
    mask = None if settings.mask is None else _read_mask(settings.mask, shape)
    speeds = None if settings.speeds is None else _read_speeds(settings.speeds)
    return Inputs(source_a, source_b, numbers, only_a, only_b, shape, mask, speeds)


def _file_identity(path: Path) -> str:
    """Names, sizes and modification times of a file, or of every file under a folder."""
    entries = [path]
    if path.is_dir():
        entries = sorted(entry for entry in path.rglob("*") if entry.is_file())
    lines = []
    for entry in entries:
        stat = entry.stat()
        lines.append(f"{entry}\0{stat.st_size}\0{stat.st_mtime_ns}")
    return "\n".join(lines)


def _chunk_identities(inputs: Inputs, chunks: Sequence[np.ndarray]) -> list[str]:
    """Per chunk, a digest of the files its frames come from.

    A stored chunk is used again only while this digest is unchanged, so that fixing or
    replacing an input file recomputes exactly the chunks that read it.
    """
    shared: dict[Path, str] = {}

    def identity(source, number: int) -> str:
        path = source.path(number)
        if path is None:
            return "in memory"
        if source.format == "folder":
            return _file_identity(path)
        if path not in shared:  # one file (or zarr folder) for every frame
            shared[path] = hashlib.sha256(_file_identity(path).encode()).hexdigest()
        return shared[path]

    digests = []
    for numbers in chunks:
        digest = hashlib.sha256()
        for number in numbers:
            number = int(number)
            digest.update(identity(inputs.source_a, number).encode())
            digest.update(identity(inputs.source_b, number).encode())
        digests.append(digest.hexdigest())
    return digests


def _table_key(settings: Settings, inputs: Inputs) -> tuple[str, dict[str, Any]]:
    """The hash of everything the per-frame tables depend on, and what went into it."""
    from . import __version__

    described = {
        "schema": SCHEMA,
        "version": __version__,
        "a": str(Path(settings.a).resolve()),
        "b": str(Path(settings.b).resolve()),
        "frames": hashlib.sha256(inputs.numbers.astype("<i8").tobytes()).hexdigest(),
        "mask": None
        if inputs.mask is None
        else hashlib.sha256(np.packbits(inputs.mask).tobytes()).hexdigest(),
    }
    for name in (
        "format_a",
        "format_b",
        "pattern_a",
        "pattern_b",
        "offset_a",
        "offset_b",
        "mot_origin",
        "mot_min_conf",
        "draw_order",
        "ignore_a",
        "ignore_b",
        "background_a",
        "background_b",
        "foreground_a",
        "components",
        "link",
        "min_size",
        "connectivity",
        "link_min_iou",
        "link_min_overlap",
        "chunk_frames",
    ):
        value = getattr(settings, name)
        described[name] = list(value) if isinstance(value, tuple) else value
    text = json.dumps(described, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest(), described


def _final_key(settings: Settings) -> str:
    speeds = None
    if settings.speeds is not None:
        speeds = hashlib.sha256(Path(settings.speeds).read_bytes()).hexdigest()
    described = dict(
        threshold=settings.threshold,
        min_frames=settings.min_frames,
        speeds=speeds,
        review_crops=settings.review_crops,
        crops_per_stretch=settings.crops_per_stretch,
        object_figures=settings.object_figures,
        title=settings.title,
        notes=settings.notes,
    )
    return hashlib.sha256(json.dumps(described, sort_keys=True).encode()).hexdigest()


# ----------------------------------------------------------------------------------------------
# Objects of A: labels as read, connected components, or linked components


class ObjectsOfA:
    """Turns a frame of A as read into the object labels that are compared.

    ``labels``: A as read. ``components``: the connected components of A's foreground.
    ``link-*``: those components (or A's per-frame labels) linked over frames into persistent
    ids. Pixels to ignore get the label ``_IGNORED``, which the kernel leaves out. In the link
    modes each frame also gives a small mapping (component key -> object id) from which
    :meth:`replay` rebuilds the frame's objects later without running the linker again.
    """

    def __init__(self, settings: Settings):
        from .io import ComponentLinker

        self.mode = settings.mode
        self.ignore = np.array(settings.ignore_a, dtype=np.int64)
        self.foreground = np.array(settings.foreground_a, dtype=np.int64)
        self.background = settings.background_a
        self.min_size = settings.min_size
        self.connectivity = settings.connectivity
        self.linker = None
        if settings.link:
            self.linker = ComponentLinker(
                min_iou=settings.link_min_iou,
                min_overlap=settings.link_min_overlap,
                labelled=not settings.components,
                min_size=settings.min_size,
                connectivity=settings.connectivity,
            )

    @property
    def background_label(self) -> int:
        return self.background if self.mode == "labels" else 0

    @property
    def ignore_labels(self) -> list[int]:
        return [int(v) for v in self.ignore] if self.mode == "labels" else [int(_IGNORED)]

    def _ignored(self, raw: np.ndarray) -> np.ndarray | None:
        return np.isin(raw, self.ignore) if self.ignore.size else None

    def _foreground(self, raw: np.ndarray, ignored: np.ndarray | None) -> np.ndarray:
        if self.foreground.size:
            return np.isin(raw, self.foreground)
        foreground = raw != self.background
        if ignored is not None:
            foreground &= ~ignored
        return foreground

    def _instances(self, raw: np.ndarray, ignored: np.ndarray | None) -> np.ndarray:
        # per-frame labels for the linker: 0 is background (the linker's convention)
        keep = raw != self.background
        if ignored is not None:
            keep &= ~ignored
        return np.where(keep, raw, 0)

    def _components(self, foreground: np.ndarray) -> np.ndarray:
        from .io import label_components

        return label_components(foreground, min_size=self.min_size, connectivity=self.connectivity)

    @staticmethod
    def _mark_ignored(objects: np.ndarray, ignored: np.ndarray | None) -> np.ndarray:
        if ignored is not None and ignored.any():
            objects = objects.astype(np.uint32, copy=True)
            objects[ignored] = _IGNORED
        return objects

    def __call__(self, raw: np.ndarray):
        """Objects of one frame, and its (keys, ids) mapping in the link modes (else None)."""
        if self.mode == "labels":
            return raw, None
        ignored = self._ignored(raw)
        if self.mode == "components":
            components = self._components(self._foreground(raw, ignored))
            return self._mark_ignored(components, ignored), None
        if self.mode == "link-components":
            foreground = self._foreground(raw, ignored)
            linked = self.linker(foreground)
            # The linker numbers components as label_components does; recover which id each got.
            components = self._components(foreground)
            ids = np.zeros(int(components.max(initial=0)) + 1, dtype=np.int64)
            ids[components.ravel()] = linked.ravel()
            keys = np.arange(1, ids.size, dtype=np.int64)
            return self._mark_ignored(linked, ignored), (keys, ids[1:])
        instances = self._instances(raw, ignored)
        linked = self.linker(instances)
        keys, first = np.unique(instances.ravel(), return_index=True)
        ids = linked.ravel()[first].astype(np.int64)
        keep = keys != 0
        return self._mark_ignored(linked, ignored), (keys[keep].astype(np.int64), ids[keep])

    def replay(self, raw: np.ndarray, keys: np.ndarray | None, ids: np.ndarray | None):
        """A frame's objects from its raw labels and the mapping stored when it was linked."""
        if self.mode in ("labels", "components"):
            return self(raw)[0]
        ignored = self._ignored(raw)
        if self.mode == "link-components":
            components = self._components(self._foreground(raw, ignored))
            table = np.zeros(int(components.max(initial=0)) + 1, dtype=np.uint32)
            table[keys] = ids
            return self._mark_ignored(table[components], ignored)
        instances = self._instances(raw, ignored)
        position = np.clip(np.searchsorted(keys, instances), 0, max(len(keys) - 1, 0))
        found = (instances != 0) & (keys[position] == instances) if len(keys) else instances != 0
        objects = np.where(found, ids[position] if len(keys) else 0, 0).astype(np.uint32)
        return self._mark_ignored(objects, ignored)

    # The linker keeps its previous frame privately; these two are the adapter that stores and
    # restores it between runs (segconsist.io.ComponentLinker has no public state API yet).
    def state(self) -> dict[str, np.ndarray]:
        if self.linker is None or self.linker._previous is None:
            return {}
        return {
            "linker_previous": self.linker._previous,
            "linker_next_id": np.array(self.linker.next_id, dtype=np.int64),
        }

    def restore(self, state: dict[str, np.ndarray]) -> None:
        if self.linker is None:
            return
        if "linker_previous" in state:
            self.linker._previous = np.asarray(state["linker_previous"], dtype=np.uint32)
            self.linker.next_id = int(state["linker_next_id"])
        else:
            self.linker.reset()


# ----------------------------------------------------------------------------------------------
# Per-frame tables, gathered into chunks


_TABLE_FIELDS = (
    "labels_a",
    "areas_a",
    "touching",
    "labels_b",
    "areas_b",
    "pairs_a",
    "pairs_b",
    "intersections",
    "index_a",
    "index_b",
    "map_keys",
    "map_ids",
)


class FrameTables:
    """The contingency tables of consecutive frames, concatenated, with per-frame offsets.

    ``index_a``/``index_b`` point into the concatenated ``labels_a``/``labels_b``; the
    ``map_*`` arrays hold the link mapping of each frame (empty unless linking).
    """

    def __init__(self):
        self.numbers: list[int] = []
        self.columns: dict[str, list[np.ndarray]] = {name: [] for name in _TABLE_FIELDS}
        self.counts: dict[str, list[int]] = {"a": [], "b": [], "pairs": [], "map": []}
        self._base_a = 0
        self._base_b = 0

    def __len__(self) -> int:
        return len(self.numbers)

    def add(self, number: int, table, touching: np.ndarray, mapping) -> None:
        c = self.columns
        self.numbers.append(int(number))
        c["labels_a"].append(np.asarray(table.labels_a, dtype=np.int64))
        c["areas_a"].append(np.asarray(table.areas_a, dtype=np.int64))
        c["touching"].append(np.asarray(touching, dtype=bool))
        c["labels_b"].append(np.asarray(table.labels_b, dtype=np.int64))
        c["areas_b"].append(np.asarray(table.areas_b, dtype=np.int64))
        c["pairs_a"].append(np.asarray(table.pairs_a, dtype=np.int64))
        c["pairs_b"].append(np.asarray(table.pairs_b, dtype=np.int64))
        c["intersections"].append(np.asarray(table.intersections, dtype=np.int64))
        c["index_a"].append(np.asarray(table.index_a, dtype=np.int64) + self._base_a)
        c["index_b"].append(np.asarray(table.index_b, dtype=np.int64) + self._base_b)
        if mapping is None:
            mapping = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        keys, ids = mapping
        c["map_keys"].append(np.asarray(keys, dtype=np.int64))
        c["map_ids"].append(np.asarray(ids, dtype=np.int64))
        self.counts["a"].append(len(table.labels_a))
        self.counts["b"].append(len(table.labels_b))
        self.counts["pairs"].append(len(table.intersections))
        self.counts["map"].append(len(keys))
        self._base_a += len(table.labels_a)
        self._base_b += len(table.labels_b)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"numbers": np.array(self.numbers, dtype=np.int64)}
        for name, parts in self.columns.items():
            empty = np.zeros(0, bool if name == "touching" else np.int64)
            out[name] = np.concatenate(parts) if parts else empty
        for name, counts in self.counts.items():
            out[f"offsets_{name}"] = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)])
        return out


def _concatenate_parts(parts: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Join the arrays of consecutive chunks, shifting indices and offsets."""
    out: dict[str, list[np.ndarray]] = {}
    base = {"a": 0, "b": 0, "pairs": 0, "map": 0}
    for k, part in enumerate(parts):
        for name in ("numbers",) + _TABLE_FIELDS:
            value = part[name]
            if name == "index_a":
                value = value + base["a"]
            elif name == "index_b":
                value = value + base["b"]
            out.setdefault(name, []).append(value)
        for name in base:
            offsets = part[f"offsets_{name}"]
            # each part's offsets start at 0: drop that 0 after the first part
            shifted = (offsets if k == 0 else offsets[1:]) + base[name]
            out.setdefault(f"offsets_{name}", []).append(shifted)
            base[name] += int(offsets[-1])
    return {name: np.concatenate(values) for name, values in out.items()}


def _frame_overlaps(tables: dict[str, np.ndarray]):
    from .overlap import FrameOverlaps

    return FrameOverlaps(
        tables["pairs_a"],
        tables["pairs_b"],
        tables["intersections"],
        tables["index_a"].astype(np.intp),
        tables["index_b"].astype(np.intp),
        tables["offsets_pairs"],
        tables["labels_a"],
        tables["areas_a"],
        tables["offsets_a"],
        tables["labels_b"],
        tables["areas_b"],
        tables["offsets_b"],
    )


class Scorer:
    """The per-frame work: objects of A, the contingency table, which objects touch the edge."""

    def __init__(self, settings: Settings, inputs: Inputs):
        from .consistency import _edge_coordinates

        self.objects = ObjectsOfA(settings)
        self.mask = inputs.mask
        self.ignore_b = list(settings.ignore_b)
        # The edge of the view is the same in every frame: find its pixels once.
        self.edge = _edge_coordinates(inputs.shape, inputs.mask)

    def __call__(self, number: int, raw_a: np.ndarray, frame_b: np.ndarray, tables: FrameTables):
        from .overlap import overlap

        objects, mapping = self.objects(raw_a)
        table = overlap(
            objects,
            frame_b,
            ignore_a=self.objects.ignore_labels,
            ignore_b=self.ignore_b,
            mask=self.mask,
            threads=1,
        )
        on_edge = np.unique(objects[self.edge])
        touching = np.isin(np.asarray(table.labels_a), on_edge)
        tables.add(number, table, touching, mapping)


# ----------------------------------------------------------------------------------------------
# The output folder and its journal

_OUTPUT_NAMES = ("table.parquet", "table.csv", "summary.csv", "review.csv", "report.html")


class OutputFolder:
    """DIR, its manifest (the journal of finished chunks) and the lock that keeps runs apart."""

    def __init__(self, path: Path):
        self.path = path
        self.manifest_path = path / MANIFEST
        self.parts = path / PARTS
        self.manifest: dict[str, Any] = {}
        self._lock = None

    # -- claiming --------------------------------------------------------------------------

    def check(self, settings: Settings, key: str) -> str:
        """Decide what to do with DIR before touching it: "new", "resume" or "restart"."""
        path = self.path
        if path.exists() and not path.is_dir():
            raise CommandError(f"--out {path}: is a file, not a folder")
        if not path.exists():
            return "new"
        if not self.manifest_path.exists():
            foreign = [entry.name for entry in path.iterdir() if entry.name != LOCK]
            if foreign and not settings.force:
                shown = ", ".join(sorted(foreign)[:3]) + (", ..." if len(foreign) > 3 else "")
                raise CommandError(
                    f"--out {path}: the folder holds files segconsist did not write ({shown}); "
                    "choose another folder, or pass --force to write next to them"
                )
            return "new"
        try:
            manifest = json.loads(self.manifest_path.read_text())
            if manifest.get("tool") != TOOL:
                raise ValueError("not written by segconsist compare")
        except (OSError, ValueError) as error:
            if settings.restart:
                self.manifest = {}
                return "restart"
            raise CommandError(
                f"{self.manifest_path}: cannot read the manifest ({error}); pass --restart to "
                "replace the results in this folder"
            ) from None
        self.manifest = manifest
        if settings.restart:
            return "restart"
        if manifest.get("key") != key:
            before = manifest.get("inputs", {})
            raise CommandError(
                f"--out {path}: holds the results of another comparison (A {before.get('a')}, "
                f"B {before.get('b')}, or other options or files); pass --restart to replace "
                "them, or choose another folder"
            )
        return "resume"

    def lock(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        handle = open(self.path / LOCK, "a+")
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            self._lock = handle
            return
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            raise CommandError(
                f"--out {self.path}: another segconsist run is writing to this folder"
            ) from None
        self._lock = handle

    def unlock(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def clear(self) -> None:
        """Remove what segconsist wrote here before (never anything else)."""
        listed = set(self.manifest.get("outputs", [])) | set(_OUTPUT_NAMES)
        for chunk in self.manifest.get("chunks", {}).values():
            listed.add(chunk["file"])
        if self.parts.is_dir():
            listed.update(f"{PARTS}/{entry.name}" for entry in self.parts.glob("part-*.npz"))
        for name in sorted(listed):
            with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                (self.path / name).unlink()
        for folder in (self.parts, self.path / "figures", self.path / "crops"):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty: someone else's files stay
        with contextlib.suppress(FileNotFoundError):
            self.manifest_path.unlink()
        self.manifest = {}

    def remove_stale_temporaries(self) -> None:
        """Temporary files a crashed run left (``*.tmp-PID``); never under a final name."""
        for folder in (self.path, self.parts, self.path / "figures", self.path / "crops"):
            if folder.is_dir():
                for entry in folder.glob("*.tmp-*"):
                    with contextlib.suppress(OSError):
                        entry.unlink()

    # -- the journal -----------------------------------------------------------------------

    def start(
        self, key: str, described: dict[str, Any], settings: Settings, inputs: Inputs, n_chunks: int
    ) -> int:
        """Write (or update) the manifest at the start of a run; returns the attempt number."""
        manifest = self.manifest
        if not manifest:
            manifest.update(
                tool=TOOL,
                key=key,
                created=_now(),
                chunks={},
                complete=False,
                outputs=[],
                attempts=[],
            )
        manifest["inputs"] = described
        manifest["command"] = settings.command
        manifest["n_frames"] = int(len(inputs.numbers))
        manifest["n_chunks"] = n_chunks
        manifest["frame_shape"] = list(inputs.shape)
        manifest["only_a"] = _few_numbers(inputs.only_a)
        manifest["only_b"] = _few_numbers(inputs.only_b)
        manifest["attempts"].append({"started": _now(), "pid": os.getpid()})
        self.save()
        return len(manifest["attempts"])

    def save(self) -> None:
        _write_json(self.manifest_path, self.manifest)

    def done_chunks(self, identities: Sequence[str], *, prefix: bool) -> dict[int, dict[str, Any]]:
        """Finished chunks whose part file is whole and whose input files are unchanged.

        With ``prefix`` (linking carries state from chunk to chunk) only the chunks before the
        first one that must be computed again count.
        """
        done = {}
        chunks = self.manifest.get("chunks", {})
        for index, identity in enumerate(identities):
            entry = chunks.get(str(index))
            part = None if entry is None else self.path / entry["file"]
            valid = (
                entry is not None
                and entry.get("inputs") == identity
                and part.is_file()
                and part.stat().st_size == entry["bytes"]
            )
            if valid:
                done[index] = entry
            elif prefix:
                break
        return done

    def write_chunk(
        self, index: int, arrays: dict[str, np.ndarray], attempt: int, identity: str
    ) -> None:
        self.parts.mkdir(exist_ok=True)
        name = f"{PARTS}/part-{index:06d}.npz"
        path = self.path / name
        with _atomic(path) as tmp:
            with open(tmp, "wb") as handle:
                np.savez_compressed(handle, **arrays)
            if _hook(_CRASH_AFTER) is not None and _chunks_written >= _hook(_CRASH_AFTER):
                os.kill(os.getpid(), signal.SIGKILL)
        numbers = arrays["numbers"]
        self.manifest["chunks"][str(index)] = {
            "file": name,
            "first": int(numbers[0]),
            "last": int(numbers[-1]),
            "frames": int(len(numbers)),
            "bytes": path.stat().st_size,
            "attempt": attempt,
            "written": _now(),
            "inputs": identity,
        }
        self.save()

    def read_chunk(self, index: int) -> dict[str, np.ndarray]:
        entry = self.manifest["chunks"][str(index)]
        path = self.path / entry["file"]
        try:
            with np.load(path, allow_pickle=False) as archive:
                return {name: archive[name] for name in archive.files}
        except Exception as error:
            raise CommandError(
                f"{path}: cannot read this stored chunk ({error}); rerun with --restart"
            ) from None


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _few_numbers(numbers: np.ndarray, limit: int = 1000) -> dict[str, Any]:
    return {"count": int(len(numbers)), "numbers": [int(n) for n in numbers[:limit]]}


def _hook(name: str) -> int | None:
    value = os.environ.get(name)
    return int(value) if value else None


_chunks_written = 0


# ----------------------------------------------------------------------------------------------
# Running a comparison


def _chunks(numbers: np.ndarray, size: int) -> list[np.ndarray]:
    return [numbers[start : start + size] for start in range(0, len(numbers), size)]


def _bar_width() -> dict[str, Any]:
    """tqdm's width options: follow the terminal, or 100 columns where it reports none."""
    try:
        columns = os.get_terminal_size(sys.stderr.fileno()).columns
    except (OSError, ValueError, AttributeError):
        columns = 0
    return {"dynamic_ncols": True} if columns > 0 else {"ncols": 100, "nrows": 24}


def _progress(total: int, initial: int, quiet: bool):
    from tqdm import tqdm

    # disable=None: tqdm shows the bar only on a terminal
    return tqdm(
        total=total,
        initial=initial,
        unit="frame",
        desc="comparing",
        disable=True if quiet else None,
        file=sys.stderr,
        smoothing=0.1,
        **_bar_width(),
    )


def _compute(
    settings: Settings,
    inputs: Inputs,
    folder: OutputFolder,
    attempt: int,
    chunks: Sequence[np.ndarray],
    identities: Sequence[str],
) -> None:
    """Score every frame of the chunks not yet in the journal, writing each chunk as it ends."""
    from .io import read_pairs

    done = folder.done_chunks(identities, prefix=settings.link)
    todo = [index for index in range(len(chunks)) if index not in done]
    if not todo:
        return
    scorer = Scorer(settings, inputs)
    frames_done = sum(len(chunks[index]) for index in done)
    if done:
        _say(
            f"resuming: {len(done)} of {len(chunks)} chunks ({frames_done} frames) are done",
            quiet=settings.quiet,
        )
    wanted = np.concatenate([chunks[index] for index in todo])
    stop_after = _hook(_STOP_AFTER)

    def written() -> None:
        global _chunks_written
        _chunks_written += 1
        if stop_after is not None and _chunks_written >= stop_after:
            raise KeyboardInterrupt
        if os.environ.get(_CHUNK_DELAY):
            time.sleep(float(os.environ[_CHUNK_DELAY]))

    bar = _progress(len(inputs.numbers), frames_done, settings.quiet)
    if settings.dask or settings.scheduler is not None:
        try:
            _compute_on_dask(
                settings, inputs, folder, attempt, chunks, identities, todo, scorer, bar, written
            )
        finally:
            bar.close()
        return
    try:
        threads = _workers(settings.threads)
        # a deep read-ahead, so that decoding goes on while a chunk is written
        pairs = read_pairs(
            inputs.source_a, inputs.source_b, wanted, threads=threads, window=16 * threads
        )
        with contextlib.closing(pairs):
            computed = None  # the chunk this process scored last: the linker continues from it
            for index in todo:
                if scorer.objects.linker is not None and index > 0 and computed != index - 1:
                    scorer.objects.restore(folder.read_chunk(index - 1))
                tables = FrameTables()
                for number in chunks[index]:
                    got, frame_a, frame_b = next(pairs)
                    if got != number:  # read_pairs yields in the order asked
                        raise RuntimeError(f"read frame {got} where {number} was expected")
                    scorer(got, frame_a, frame_b, tables)
                    bar.update(1)
                arrays = tables.arrays()
                arrays.update(scorer.objects.state())
                folder.write_chunk(index, arrays, attempt, identities[index])
                computed = index
                written()
    finally:
        bar.close()


#: The dask tasks leave this label out of A's edge labels: no frame holds it (it lies outside
#: every integer dtype), so the edge labels, and what touches the edge, are the local path's.
_NO_LABEL = 2**64


def _import_dask(flag: str):
    """iter_overlaps_from_sources, or a CommandError if dask or distributed is missing."""
    try:
        import distributed  # noqa: F401  (needed for --dask and --scheduler)

        from .dask import iter_overlaps_from_sources
    except ImportError:
        raise CommandError(
            f"{flag} needs dask and dask.distributed: pip install 'segconsist[dask]'"
        ) from None
    return iter_overlaps_from_sources


def _objects_only(objects: ObjectsOfA, raw: np.ndarray) -> np.ndarray:
    """A's objects of one frame, for the dask tasks (module level, so that it pickles)."""
    return objects(raw)[0]


def _compute_on_dask(
    settings: Settings,
    inputs: Inputs,
    folder: OutputFolder,
    attempt: int,
    chunks: Sequence[np.ndarray],
    identities: Sequence[str],
    todo: Sequence[int],
    scorer: Scorer,
    bar,
    written,
) -> None:
    """The chunks in todo as dask.distributed tasks (one per chunk), written as they arrive."""
    flag = "--dask" if settings.dask else "--scheduler"
    if scorer.objects.linker is not None:
        raise CommandError(
            f"--link cannot run with {flag}: linking objects over frames is "
            "sequential and cannot be split into tasks"
        )
    iter_overlaps_from_sources = _import_dask(flag)
    # The workers open the sources themselves, from absolute paths and the same keywords;
    # --frames needs no selection there, the chunks name the frames.
    open_b = _open_options(
        settings.b,
        format=settings.format_b,
        pattern=settings.pattern_b,
        offset=settings.offset_b,
        settings=settings,
    )
    open_a = _open_options(
        settings.a,
        format=settings.format_a,
        pattern=settings.pattern_a,
        offset=settings.offset_a,
        settings=settings,
        shape=tuple(inputs.source_b.shape),
    )
    objects_a = (
        None if settings.mode == "labels" else functools.partial(_objects_only, scorer.objects)
    )
    parts = iter_overlaps_from_sources(
        str(Path(settings.a).resolve()),
        str(Path(settings.b).resolve()),
        [chunks[index] for index in todo],
        open_a=open_a,
        open_b=open_b,
        ignore_a=scorer.objects.ignore_labels,
        ignore_b=list(settings.ignore_b),
        mask=inputs.mask,
        background_a=_NO_LABEL,
        objects_a=objects_a,
        scheduler=settings.scheduler,
        local=settings.dask,
        workers=settings.threads,
    )
    with contextlib.closing(parts):
        for index, part in zip(todo, parts):
            expected = [int(number) for number in chunks[index]]
            if list(part.numbers) != expected:
                raise RuntimeError(f"dask returned frames {part.numbers[:3]}... for chunk {index}")
            tables = FrameTables()
            for t, number in enumerate(part.numbers):
                table = part.frame_overlaps[t]
                touching = np.isin(np.asarray(table.labels_a), part.border_labels[t])
                tables.add(number, table, touching, None)
                bar.update(1)
            folder.write_chunk(index, tables.arrays(), attempt, identities[index])
            written()


def _load_all(folder: OutputFolder, n_chunks: int) -> dict[str, np.ndarray]:
    return _concatenate_parts([folder.read_chunk(index) for index in range(n_chunks)])


def _analyse(settings: Settings, inputs: Inputs, folder: OutputFolder, n_chunks: int):
    from .consistency import consistency_from_overlaps

    tables = _load_all(folder, n_chunks)
    objects = ObjectsOfA(settings)
    result = consistency_from_overlaps(
        _frame_overlaps(tables),
        background_a=objects.background_label,
        background_b=settings.background_b,
        frame_numbers=tables["numbers"],
        frame_shape=inputs.shape,
        border_touch=tables["touching"],
    )
    return result, tables


@dataclass
class Analysis:
    consistency: Any
    table: Any  # the per-(frame, object) table with categories
    summary: Any
    review: Any


def _analysis(settings: Settings, inputs: Inputs, result) -> Analysis:
    options = dict(threshold=settings.threshold, min_frames=settings.min_frames)
    try:
        classes = result.classify(inputs.speeds, **options)
    except (ValueError, TypeError) as error:
        if inputs.speeds is None:
            raise
        raise CommandError(f"--speeds {settings.speeds}: {error}") from None
    table = result.table.copy()
    table["category"] = classes["category"].to_numpy()
    if inputs.speeds is not None:
        table["speed"] = classes["speed"].to_numpy()
    table["area_dropped"] = classes["area_dropped"].to_numpy()
    summary = result.summary(inputs.speeds, **options)
    review = result.review_list(**options)
    return Analysis(result, table, summary, review)


class FrameReader:
    """Reads frames again (for the crops): A's objects as compared, and B."""

    def __init__(self, settings: Settings, inputs: Inputs, tables: dict[str, np.ndarray]):
        self.inputs = inputs
        self.threads = settings.threads
        self.objects = ObjectsOfA(settings)
        self.tables = tables
        self.position = {int(n): k for k, n in enumerate(tables["numbers"])}
        self.ignore_b = np.array(settings.ignore_b, dtype=np.int64)
        self.background_b = settings.background_b

    def __call__(self, numbers: Sequence[int]):
        """Yield (number, A's objects, B) as the table saw them: uncounted pixels blanked."""
        from .io import read_pairs

        pairs = read_pairs(
            self.inputs.source_a, self.inputs.source_b, numbers, threads=self.threads
        )
        with contextlib.closing(pairs):
            for number, raw_a, frame_b in pairs:
                yield (number,) + self._as_compared(number, raw_a, frame_b)

    def _as_compared(self, number: int, raw_a: np.ndarray, frame_b: np.ndarray):
        k = self.position[number]
        offsets = self.tables["offsets_map"]
        keys = self.tables["map_keys"][offsets[k] : offsets[k + 1]]
        ids = self.tables["map_ids"][offsets[k] : offsets[k + 1]]
        objects = self.objects.replay(raw_a, keys, ids)
        counted = np.ones(objects.shape, dtype=bool)
        if self.inputs.mask is not None:
            counted &= self.inputs.mask
        ignore_a = self.objects.ignore_labels
        if ignore_a:
            counted &= ~np.isin(objects, ignore_a)
        if self.ignore_b.size:
            counted &= ~np.isin(frame_b, self.ignore_b)
        # Blank what the table did not count, so that the crop's |B_j| is the table's.
        objects = np.where(counted, objects, self.objects.background_label)
        frame_b = np.where(counted, frame_b, self.background_b)
        return objects, frame_b


def _finish(
    settings: Settings, inputs: Inputs, folder: OutputFolder, n_chunks: int, final_key: str
) -> Analysis:
    from . import report

    result, tables = _analyse(settings, inputs, folder, n_chunks)
    analysis = _analysis(settings, inputs, result)
    manifest = folder.manifest
    manifest["complete"] = False
    manifest["final_key"] = None
    folder.save()
    previous_outputs = set(manifest.get("outputs", []))
    _say("writing tables, figures and the report", quiet=settings.quiet)
    written = report.write_outputs(
        folder.path,
        analysis=analysis,
        read_frames=FrameReader(settings, inputs, tables),
        threshold=settings.threshold,
        min_frames=settings.min_frames,
        review_crops=settings.review_crops,
        crops_per_stretch=settings.crops_per_stretch,
        object_figures=settings.object_figures,
        background_b=settings.background_b,
        info=_run_info(settings, inputs, folder),
        workers=_workers(settings.threads),
        quiet=settings.quiet,
    )
    for name in sorted(previous_outputs - set(written)):
        with contextlib.suppress(OSError):
            (folder.path / name).unlink()
    manifest["outputs"] = sorted(written)
    manifest["complete"] = True
    manifest["final_key"] = final_key
    manifest["finished"] = _now()
    folder.save()
    return analysis


def _workers(threads: int | None) -> int:
    if threads is not None:
        return threads
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def _run_info(settings: Settings, inputs: Inputs, folder: OutputFolder) -> dict[str, Any]:
    from . import __version__

    numbers = inputs.numbers
    return {
        "title": settings.title or f"segconsist: {settings.a} against {settings.b}",
        "a": settings.a,
        "b": settings.b,
        "command": settings.command,
        "version": __version__,
        "n_frames": int(len(numbers)),
        "first_frame": int(numbers[0]),
        "last_frame": int(numbers[-1]),
        "frame_shape": tuple(inputs.shape),
        "only_a": [int(n) for n in inputs.only_a],
        "only_b": [int(n) for n in inputs.only_b],
        "threshold": settings.threshold,
        "min_frames": settings.min_frames,
        "speeds": settings.speeds,
        "notes": list(settings.notes),
        "created": folder.manifest.get("created"),
        "finished": _now(),
        "options": {
            "objects of A": settings.mode,
            "ignore A": list(settings.ignore_a),
            "ignore B": list(settings.ignore_b),
            "background A": settings.background_a,
            "background B": settings.background_b,
            "foreground A": list(settings.foreground_a),
            "min size": settings.min_size,
            "mask": settings.mask,
        },
    }


def compare(settings: Settings) -> int:
    """Run one comparison; returns the exit status. Raises CommandError for bad input."""
    inputs = _open_inputs(settings)
    key, described = _table_key(settings, inputs)
    final_key = _final_key(settings)
    folder = OutputFolder(settings.out)
    action = folder.check(settings, key)
    _say(
        f"{len(inputs.numbers)} frames to compare ({inputs.numbers[0]}–{inputs.numbers[-1]}), "
        f"{inputs.shape[1]}x{inputs.shape[0]} pixels",
        quiet=settings.quiet,
    )
    for side, numbers in (("A", inputs.only_a), ("B", inputs.only_b)):
        if len(numbers):
            shown = ", ".join(str(int(n)) for n in numbers[:10])
            more = f", ... ({len(numbers)} in all)" if len(numbers) > 10 else ""
            print(
                f"segconsist: warning: {len(numbers)} frames are only in {side} and are "
                f"skipped: {shown}{more}",
                file=sys.stderr,
            )
    folder.lock()
    try:
        if action == "restart":
            folder.clear()
        folder.remove_stale_temporaries()
        chunks = _chunks(inputs.numbers, settings.chunk_frames)
        identities = _chunk_identities(inputs, chunks)
        manifest = folder.manifest
        all_done = len(folder.done_chunks(identities, prefix=settings.link)) == len(chunks)
        if (
            action == "resume"
            and all_done
            and manifest.get("complete")
            and manifest.get("final_key") == final_key
            and all((folder.path / name).exists() for name in manifest.get("outputs", []))
        ):
            _say(
                f"{settings.out} already holds this comparison (pass --restart to compute it "
                "again)",
                quiet=settings.quiet,
            )
            result, _ = _analyse(settings, inputs, folder, len(chunks))
            analysis = _analysis(settings, inputs, result)
        else:
            attempt = folder.start(key, described, settings, inputs, len(chunks))

            def kept() -> int:
                done = folder.done_chunks(identities, prefix=settings.link)
                return sum(entry["frames"] for entry in done.values())

            try:
                _compute(settings, inputs, folder, attempt, chunks, identities)
            except KeyboardInterrupt:
                raise Interrupted(
                    f"interrupted: {kept()} of {len(inputs.numbers)} frames are kept in "
                    f"{settings.out}; run the same command again to resume"
                ) from None
            except Exception as error:
                from .io import FrameReadError

                if not isinstance(error, FrameReadError):
                    raise
                frames = kept()
                note = ""
                if frames:
                    note = (
                        f" ({frames} frames computed so far are kept in {settings.out}; fix "
                        "the input and run the same command again to resume)"
                    )
                raise CommandError(f"{error}{note}") from None
            try:
                analysis = _finish(settings, inputs, folder, len(chunks), final_key)
            except KeyboardInterrupt:
                raise Interrupted(
                    f"interrupted while writing the report; every frame is computed and kept in "
                    f"{settings.out}: run the same command again to write it"
                ) from None
    finally:
        folder.unlock()
    _print_summary(analysis, inputs, settings)
    return EXIT_OK


class Interrupted(Exception):
    """Ctrl-C: the finished chunks are kept."""


# ----------------------------------------------------------------------------------------------
# The summary on the terminal


def _print_summary(analysis: Analysis, inputs: Inputs, settings: Settings) -> None:
    summary = analysis.summary
    n_steps = summary.attrs.get("n_steps", 0)
    objects = [index for index in summary.index if not isinstance(index, str)]
    lines = [
        f"compared {len(inputs.numbers)} frames ({inputs.numbers[0]}–{inputs.numbers[-1]}): "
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
    review = analysis.review
    lines.append("")
    if len(review):
        top = {name: review[name].iloc[0] for name in review.columns}
        lines.append(
            f"{len(review)} critical stretches to review; the longest: object "
            f"{int(top['object'])}, frames {int(top['first_frame'])}–{int(top['last_frame'])} "
            f"({int(top['n_frames'])} frames, mean consistency {top['mean_consistency']:.2f})"
        )
    elif not objects:
        lines.append("A has no objects in these frames: nothing to review")
    else:
        lines.append("no critical stretches: the two segmentations agree everywhere")
    lines.append(f"report: {settings.out / 'report.html'}")
    print("\n".join(lines), flush=True)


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
    previous_handler = None
    if threading.current_thread() is threading.main_thread():
        previous_handler = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        if args.command == "demo":
            settings = _demo_settings(args)
            _say("the demo is this command:", quiet=args.quiet)
            _say(f"  {settings.command}", quiet=args.quiet)
        else:
            settings = _settings_from_compare(args, argv)
        return compare(settings)
    except CommandError as error:
        print(f"segconsist: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    except Interrupted as error:
        print(f"\nsegconsist: {error}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print("\nsegconsist: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as error:
        from .io import FrameReadError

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
