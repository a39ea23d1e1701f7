"""The ``segconsist ctc`` command: py-ctcmetrics' ``ctc_evaluate`` on segconsist's measures.

The same flags (``--gt --res [-r] [--csv-file F] [-n N]`` and one flag per measure), the same
lines printed and the same CSV file, computed by :mod:`segconsist.compat.ctc`. ``add_parser``
adds the subcommand to the ``segconsist`` parser; ``run`` executes parsed arguments and
returns the exit status.
"""

from __future__ import annotations

import argparse
import sys

from ..compat import ctc
from .command_support import EXIT_OK, EXIT_USAGE, REPORTED, error_status

#: (flag, measure) in the order ``ctc_evaluate`` lists the measures it was asked for.
_FLAGS = [
    ("valid", "Valid"), ("det", "DET"), ("seg", "SEG"), ("tra", "TRA"), ("ct", "CT"),
    ("tf", "TF"), ("bc", "BC"), ("cca", "CCA"), ("mota", "MOTA"), ("hota", "HOTA"),
    ("chota", "CHOTA"), ("idf1", "IDF1"), ("mtml", "MTML"), ("faf", "FAF"), ("lnk", "LNK"),
]  # fmt: skip

_EPILOG = """\
layout:
  RES/mask*.tif + RES/res_track.txt                 the result (-r: ROOT/<challenge>/0N_RES)
  GT/TRA/man_track*.tif + GT/TRA/man_track.txt      the reference markers and lineage
  GT/SEG/man_seg*.tif (or man_seg_T_Z.tif slices)   the reference segmentations

Without a measure flag every measure is computed. The numbers are py-ctcmetrics' (except
where it wraps uint8 / large uint16 labels: segconsist counts them exactly).

exit status: 0 done, 1 bad input (one message naming the folder or file), 2 bad command
line, 130 interrupted.

example:
  segconsist ctc --res Fluo-N2DH-GOWT1/01_RES --gt Fluo-N2DH-GOWT1/01_GT --csv-file scores.csv"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``ctc`` subcommand to an ``add_subparsers()`` object; returns its parser."""
    parser = subparsers.add_parser(
        "ctc",
        help="the Cell Tracking Challenge measures (DET, SEG, TRA, ...) of a CTC result",
        description="Evaluate Cell Tracking Challenge sequences as py-ctcmetrics' "
        "ctc_evaluate does: the same measures, printed lines and CSV file.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--res", required=True, help="the result folder (or root with -r)")
    parser.add_argument("--gt", required=True, help="the ground-truth folder (or root with -r)")
    parser.add_argument(
        "-r",
        "--recursive",
        action="store_true",
        help="evaluate every <challenge>/0N_RES under --res",
    )
    parser.add_argument(
        "--csv-file", default=None, help="also write the results here (;-separated)"
    )
    parser.add_argument(
        "-n", "--num-threads", type=int, default=0, help="threads (default 0: every core)"
    )
    for flag, measure in _FLAGS:
        if flag == "bc":
            parser.add_argument(
                "--bc", type=int, default=0, metavar="I", help="BC(i) up to this i (at least 3)"
            )
        else:
            parser.add_argument(f"--{flag}", action="store_true", help=f"compute {measure}")
    return parser


def _metrics(args) -> list | None:
    chosen = []
    for flag, measure in _FLAGS:
        value = getattr(args, flag)
        if value:
            chosen.append(f"BC({value})" if flag == "bc" else measure)
    return chosen or None


def run(args) -> int:
    """Evaluate as parsed by :func:`add_parser`; print, write the CSV file, return the status."""
    if args.num_threads < 0:
        print(
            f"segconsist ctc: error: -n {args.num_threads}: must be 0 (every core) or more",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        if args.recursive:
            results = ctc.evaluate_all(args.res, args.gt, _metrics(args), args.num_threads)
        else:
            results = ctc.evaluate_sequence(args.res, args.gt, _metrics(args), args.num_threads)
        ctc.print_results(results)
        if args.csv_file is not None:
            ctc.store_results(args.csv_file, results)
    except REPORTED as error:
        # A CSV file is written only after every sequence was evaluated.
        return error_status(error, interrupted="interrupted, nothing written")
    return EXIT_OK
