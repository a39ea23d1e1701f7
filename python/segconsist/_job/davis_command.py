"""The ``segconsist davis`` command: the DAVIS 2017 evaluation of a results folder.

A replacement for davis2017-evaluation's ``evaluation_method.py``: the same two CSV
files with the same columns and numbers, the same tables printed, computed by
:mod:`segconsist.compat.davis`. ``add_parser`` adds the subcommand to the
``segconsist`` parser; ``run`` executes parsed arguments and returns the exit status.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from ..compat import davis
from .command_support import EXIT_OK, REPORTED, add_threads_option, error_status

_DESCRIPTION = """\
Evaluate video object segmentation results as the DAVIS 2017 benchmark does: region
similarity J and boundary accuracy F per object and frame, their mean, recall and decay,
in the semi-supervised protocol (result id k is object k) or the unsupervised one (up to
20 proposals assigned to the objects). Writes the official global_results-<set>.csv and
per-sequence_results-<set>.csv and prints both tables."""

_EPILOG = """\
layout:
  RESULTS/<sequence>/<frame id>.png           palette PNGs of object (or proposal) ids
  ROOT/Annotations/480p/<sequence>/*.png      the ground truth (Annotations_unsupervised
                                              for --task unsupervised)
  ROOT/ImageSets/2017/<set>.txt               the sequences of the set

The numbers are those of davis2017-evaluation; the CSV files are recomputed and replaced
on every run (the official script reuses them when they exist) and are written only when
the whole set is done.

exit status: 0 done, 1 bad input (one message naming the sequence, frame or file),
2 bad command line, 130 interrupted (nothing written).

example:
  segconsist davis results/osvos --davis-root DAVIS/2017/trainval --set val"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``davis`` subcommand to an ``add_subparsers()`` object; returns its parser."""
    parser = subparsers.add_parser(
        "davis",
        help="the DAVIS 2017 evaluation (J and F, both protocols) of a results folder",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("results", metavar="RESULTS", help="the folder of result sequences")
    parser.add_argument(
        "--davis-root",
        required=True,
        metavar="ROOT",
        help="the DAVIS folder (Annotations, ImageSets, ...)",
    )
    parser.add_argument(
        "--set", dest="gt_set", default="val", metavar="SET", help="the set (default: val)"
    )
    parser.add_argument(
        "--task",
        choices=("semi-supervised", "unsupervised"),
        default="semi-supervised",
        help="the protocol (default: semi-supervised; the official script defaults to "
        "unsupervised)",
    )
    parser.add_argument(
        "--sequences", nargs="+", metavar="SEQ", help="evaluate these sequences, not the set's"
    )
    parser.add_argument(
        "--resolution", default="480p", help="the annotations' resolution folder (default: 480p)"
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="write the CSV files here (default: RESULTS, as the official script does)",
    )
    add_threads_option(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no tables")
    parser.set_defaults(command="davis", handler=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """Evaluate, write the CSV files and print the tables; returns the exit status."""

    started = time.perf_counter()
    evaluate = (
        davis.evaluate_semisupervised
        if args.task == "semi-supervised"
        else davis.evaluate_unsupervised
    )
    try:
        out = evaluate(
            args.results,
            args.davis_root,
            gt_set=args.gt_set,
            sequences=args.sequences,
            resolution=args.resolution,
            threads=args.threads,
            progress=not args.quiet,
        )
        paths = out.write_csv(args.out if args.out is not None else args.results)
    except REPORTED as error:
        return error_status(error, interrupted="interrupted, nothing written")
    if not args.quiet:
        rule = "-" * 27
        print(f"{rule} Global results for {args.gt_set} {rule}")
        print(out.global_results.to_string(index=False))
        print(f"\n{'-' * 10} Per sequence results for {args.gt_set} {'-' * 10}")
        print(out.per_sequence_results.to_string(index=False))
        print(
            f"\n{args.task}, {len(out.per_frame)} sequences: {time.perf_counter() - started:.1f} s"
        )
    for path in paths:
        print(f"wrote {os.path.relpath(path)}", file=sys.stderr)
    return EXIT_OK
