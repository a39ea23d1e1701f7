"""The Cell Tracking Challenge measures of one sequence: segconsist against py-ctcmetrics.

Input: a generated CTC-layout sequence (tests/ctc_sequences.py, fixed seed): by default 100
frames of 512 x 512 with about 150 cells that move and divide, a result with misses, false
positives, splits, merges, identity switches, late divisions and wrong parents, SEG on every
third frame. Written once as TIFF files (``--keep DIR`` keeps and reuses them).

Timed, from the files to the dictionary, in one run:

* ``segconsist.compat.ctc.evaluate_sequence(res, gt, threads=1)`` (every measure), the
  median of ``--repeat`` runs;
* py-ctcmetrics' ``ctc_metrics.evaluate_sequence(res, gt, threads=1)``, run once;
* for DET, TRA and LNK only: traccuracy's CTC matcher and metrics (``load_ctc_data`` +
  ``run_metrics(CTCMatcher, CTCMetrics)``) against segconsist's
  ``evaluate_sequence(metrics=["DET", "TRA", "LNK"])``, on the first ``--traccuracy-frames``
  frames (25; traccuracy needs minutes for the whole sequence); skipped if traccuracy fails.

Prints the ratios, whether the numbers agree, the machine's load and each run's CPU time
beside its wall time (on a shared machine the CPU time is what a run cost).

    python benches/bench_ctc.py            # the full sequence (a few minutes on one core)
    python benches/bench_ctc.py --quick    # 20 frames of 256 x 256, 40 cells
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import ctc_sequences
from segconsist.compat import ctc


def load() -> str:
    return "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg())


def timed(fn):
    """(wall seconds, CPU seconds of this process, result)."""
    c0, t0 = time.process_time(), time.perf_counter()
    quiet = contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO())
    with warnings.catch_warnings(), quiet[0], quiet[1]:
        warnings.simplefilter("ignore")
        out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def agree(ours: dict, theirs: dict) -> str:
    """'all N keys agree' or the first keys that differ (to 1e-9 relative)."""
    bad = []
    for key, want in theirs.items():
        got = ours.get(key, "missing")
        if want is None or got is None:
            same = want is got
        elif isinstance(got, str):
            same = False
        else:
            same = math.isclose(float(got), float(want), rel_tol=1e-9, abs_tol=1e-12) or (
                math.isnan(float(got)) and math.isnan(float(want))
            )
        if not same:
            bad.append(f"{key}: {got} vs {want}")
    return f"all {len(theirs)} keys agree" if not bad else "DIFFER " + "; ".join(bad[:5])


def traccuracy_ctc(res: str, gt: str):
    from traccuracy import run_metrics
    from traccuracy.loaders import load_ctc_data
    from traccuracy.matchers import CTCMatcher
    from traccuracy.metrics import CTCMetrics

    truth = load_ctc_data(os.path.join(gt, "TRA"), os.path.join(gt, "TRA", "man_track.txt"))
    result = load_ctc_data(res, os.path.join(res, "res_track.txt"))
    out, _ = run_metrics(truth, result, matcher=CTCMatcher(), metrics=[CTCMetrics()])
    return out[0]["results"]


def first_frames(res: str, gt: str, frames: int, into: str) -> tuple[str, str]:
    """A copy of the sequence cut after ``frames`` frames (lineages cut to match)."""
    import shutil

    import numpy as np

    out_res, out_gt = os.path.join(into, "01_RES"), os.path.join(into, "01_GT")
    for source, target, track_file in (
        (res, out_res, "res_track.txt"),
        (os.path.join(gt, "TRA"), os.path.join(out_gt, "TRA"), "man_track.txt"),
    ):
        os.makedirs(target)
        masks = sorted(name for name in os.listdir(source) if name.endswith(".tif"))
        for name in masks[:frames]:
            shutil.copy(os.path.join(source, name), target)
        tracks = np.loadtxt(os.path.join(source, track_file), dtype=np.int64, ndmin=2)
        tracks = tracks[tracks[:, 1] < frames]
        tracks[:, 2] = np.minimum(tracks[:, 2], frames - 1)
        np.savetxt(os.path.join(target, track_file), tracks, fmt="%d")
    return out_res, out_gt


def report(name: str, ours, theirs) -> None:
    (w1, c1, _), (w2, c2, _) = ours, theirs
    print(
        f"  {name}: segconsist {w1:.2f} s wall ({c1:.2f} s CPU), peer {w2:.2f} s wall "
        f"({c2:.2f} s CPU): {w2 / w1:.1f}x on wall, {c2 / max(c1, 1e-9):.1f}x on CPU"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a small sequence, to try it out")
    parser.add_argument("--repeat", type=int, default=3, help="segconsist runs (median)")
    parser.add_argument("--keep", help="write (or reuse) the sequence here")
    parser.add_argument("--no-traccuracy", action="store_true")
    parser.add_argument("--traccuracy-frames", type=int, default=25)
    args = parser.parse_args(argv)
    size = (
        dict(frames=20, shape=(256, 256), cells=40)
        if args.quick
        else dict(frames=100, shape=(512, 512), cells=150)
    )
    with tempfile.TemporaryDirectory() as scratch:
        root = args.keep or scratch
        res, gt = os.path.join(root, "01_RES"), os.path.join(root, "01_GT")
        if not os.path.isdir(res):
            t0 = time.perf_counter()
            ctc_sequences.write_sequence(root, seed=2026, seg_every=3, **size)
            print(f"generated {size} in {time.perf_counter() - t0:.1f} s")
        import ctc_metrics

        print(load())
        # One untimed run first: the imports of scipy and tifffile and the file cache are
        # then paid before either side is timed.
        timed(lambda: ctc.evaluate_sequence(res, gt, threads=1))
        runs = [
            timed(lambda: ctc.evaluate_sequence(res, gt, threads=1))
            for _ in range(max(args.repeat, 1))
        ]
        ours = sorted(runs, key=lambda run: run[0])[len(runs) // 2]

        theirs = timed(lambda: ctc_metrics.evaluate_sequence(res, gt, threads=1))
        print(f"every measure, threads=1 ({size['frames']} frames of {size['shape']}):")
        report("py-ctcmetrics", ours, theirs)
        print(f"  values: {agree(ours[2], theirs[2])}")
        print(
            f"  segconsist runs (wall s): {[round(run[0], 2) for run in runs]}, "
            f"median {statistics.median(run[0] for run in runs):.2f}"
        )
        if not args.no_traccuracy:
            part_res, part_gt = first_frames(
                res, gt, args.traccuracy_frames, os.path.join(scratch, "part")
            )
            try:
                peer = timed(lambda: traccuracy_ctc(part_res, part_gt))
            except Exception as error:  # an optional peer; its failure is reported, not fatal
                print(f"traccuracy skipped: {type(error).__name__}: {error}")
            else:
                three = ["DET", "TRA", "LNK"]
                mine = timed(lambda: ctc.evaluate_sequence(part_res, part_gt, three, threads=1))
                n_part = min(args.traccuracy_frames, size["frames"])
                print(f"DET, TRA and LNK only, first {n_part} frames:")
                report("traccuracy", mine, peer)
                same = {k: peer[2][k] for k in three if k in peer[2]}
                print(f"  values, segconsist vs traccuracy: {agree(mine[2], same)}")
        print(load())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
