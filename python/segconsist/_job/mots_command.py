"""The ``segconsist mots`` command: TrackEval's MOTS evaluation of a benchmark folder.

A replacement for TrackEval's ``scripts/run_kitti_mots.py`` and ``run_mots_challenge.py``:
the same ``<class>_summary.txt`` and ``<class>_detailed.csv`` files, byte for byte, computed
by :mod:`segconsist.compat.trackeval` from the txt files or from PNG instance maps.
``add_parser`` adds the subcommand to the ``segconsist`` parser; ``run`` executes parsed
arguments and returns the exit status.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ..compat.trackeval import evaluate_mots_benchmark
from .command_support import EXIT_OK, REPORTED, add_threads_option, error_status

_DESCRIPTION = """\
Evaluate multi-object tracking and segmentation as TrackEval does on KITTI-MOTS and
MOTSChallenge: HOTA (DetA, AssA, LocA over 19 IoU thresholds), CLEAR (MOTA, MOTP, IDSW,
MT/PT/ML, Frag), Identity (IDF1, IDP, IDR) and Count, per class, per sequence and combined.
Reads TrackEval's txt files or 16-bit PNG instance maps (class id x 1000 + instance, 10000
an ignore region) and writes TrackEval's summary and detailed files."""

_EPILOG = """\
layout (KITTI-MOTS; MOTSChallenge adds MOTS-<split>/ as TrackEval does):
  GT/evaluate_mots.seqmap.<split>         the sequences and their last frames
  GT/label_02/<seq>.txt                   or a folder GT/label_02/<seq>/ (or GT/instances/<seq>/)
                                          of PNG instance maps
  TRACKERS/<tracker>/data/<seq>.txt       or a folder TRACKERS/<tracker>/data/<seq>/ of PNGs

writes TRACKERS/<tracker>/<class>_summary.txt and <class>_detailed.csv (or under --out).

exit status: 0 done, 1 bad input (one message naming the tracker, sequence, file or
frame), 2 bad command line, 130 interrupted.

example:
  segconsist mots --gt data/gt/kitti/kitti_mots_val --trackers data/trackers/kitti/kitti_mots_val"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``mots`` subcommand to an ``add_subparsers()`` object; returns its parser."""
    parser = subparsers.add_parser(
        "mots",
        help="TrackEval's MOTS evaluation (HOTA, CLEAR, Identity) of KITTI-MOTS or "
        "MOTSChallenge folders",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--gt", required=True, metavar="GT", help="TrackEval's GT_FOLDER")
    parser.add_argument(
        "--trackers", required=True, metavar="TRACKERS", help="TrackEval's TRACKERS_FOLDER"
    )
    parser.add_argument(
        "--benchmark",
        choices=("KITTI-MOTS", "MOTSChallenge"),
        default="KITTI-MOTS",
        help="the dataset layout and classes (default: KITTI-MOTS)",
    )
    parser.add_argument(
        "--split",
        help="TrackEval's SPLIT_TO_EVAL (default: val for KITTI-MOTS, train for MOTSChallenge)",
    )
    parser.add_argument("--seqmap", metavar="FILE", help="TrackEval's SEQMAP_FILE")
    parser.add_argument(
        "--trackers-to-eval",
        nargs="+",
        metavar="NAME",
        help="these trackers (default: every folder in TRACKERS)",
    )
    parser.add_argument(
        "--classes",
        nargs="+",
        metavar="CLASS",
        help="car and/or pedestrian (default: the benchmark's)",
    )
    parser.add_argument(
        "--metrics",
        nargs="+",
        default=["HOTA", "CLEAR", "Identity"],
        choices=("HOTA", "CLEAR", "Identity"),
        help="the measures (default: all three; Count always runs)",
    )
    parser.add_argument(
        "--out", metavar="DIR", help="write the files to DIR/<tracker>/ (TrackEval's OUTPUT_FOLDER)"
    )
    add_threads_option(parser)
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    parser.set_defaults(command="mots", handler=run)
    return parser


def _print_summary(results: dict, metrics: list) -> None:
    columns = [
        ("HOTA", "HOTA", "HOTA"),
        ("HOTA", "DetA", "DetA"),
        ("HOTA", "AssA", "AssA"),
        ("CLEAR", "MOTA", "MOTA"),
        ("CLEAR", "IDSW", "IDSW"),
        ("Identity", "IDF1", "IDF1"),
    ]
    columns = [c for c in columns if c[0] in metrics]
    print(f"{'tracker':<20}{'class':<12}" + "".join(f"{c[2]:>9}" for c in columns))
    for tracker, res in results.items():
        for cls, fields in res["COMBINED_SEQ"].items():
            cells = []
            for metric, field, _ in columns:
                value = fields[metric][field]
                if field == "IDSW":
                    cells.append(f"{int(value):9d}")
                else:  # HOTA's fields are arrays over the thresholds: their mean, as TrackEval
                    cells.append(f"{100 * float(np.mean(value)):9.3f}")
            print(f"{tracker:<20}{cls:<12}" + "".join(cells))


def run(args: argparse.Namespace) -> int:
    """Evaluate, write TrackEval's files and print the combined scores; the exit status."""
    started = time.perf_counter()
    try:
        results = evaluate_mots_benchmark(
            args.gt,
            args.trackers,
            benchmark=args.benchmark,
            trackers=args.trackers_to_eval,
            split=args.split,
            seqmap_file=args.seqmap,
            classes=args.classes,
            metrics=args.metrics,
            output_folder=args.out,
            threads=args.threads,
        )
    except REPORTED as error:
        return error_status(error)
    if not args.quiet:
        _print_summary(results, args.metrics)
        n_seq = len(next(iter(results.values()))) - 1 if results else 0
        print(
            f"\n{len(results)} tracker(s), {n_seq} sequence(s): "
            f"{time.perf_counter() - started:.1f} s"
        )
        where = args.out or args.trackers
        print(
            f"wrote <class>_summary.txt and <class>_detailed.csv of each tracker under {where}",
            file=sys.stderr,
        )
    return EXIT_OK
