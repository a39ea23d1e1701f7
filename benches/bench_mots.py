"""MOTS evaluation (HOTA, CLEAR, Identity, Count): segconsist against TrackEval, same run.

Input: made-up KITTI-sized sequences (375 × 1242 frames; objects that move, occlude each
other and leave, ignore regions, id switches, fragments, swaps, class confusions, false
positives; ``tests/mots_sequences.py``), written once as TrackEval's KITTI-MOTS folder
(txt files, seqmap) and as 16-bit PNG instance folders.

Timed, each from its own input to every metric of every class and sequence:

* TrackEval 1.3 (``Evaluator``, ``USE_PARALLEL=False``, nothing printed or plotted, its
  summary and detailed files written) from its txt files: the reference;
* ``segconsist.compat.trackeval.evaluate_mots`` on the label stacks in memory, one call
  per sequence, on 1 thread and on every core;
* ``evaluate_mots_benchmark`` from the PNG folders and from the txt files (files written).

The numbers are compared (every HOTA, CLEAR, Identity field to 1e-9) and the ratios
printed with the machine's load and each run's CPU time beside its wall time (on a shared
machine the CPU time is what a run cost, the wall time what the scheduler gave it).
``--profile`` adds pyinstrument's view of where segconsist's and TrackEval's time goes.

    python benches/bench_mots.py                 # 4 sequences × 50 frames (a few minutes)
    python benches/bench_mots.py --quick         # 2 × 12, to try it out
    python benches/bench_mots.py --keep /tmp/m   # keep (and reuse) the generated folders
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import mots_sequences as ms
from segconsist.compat.trackeval import evaluate_mots, evaluate_mots_benchmark

SHAPE = (375, 1242)


def load() -> str:
    return "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg())


def timed(fn):
    """(wall seconds, CPU seconds of this process, result)."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def make(root: Path, n_seq: int, n_frames: int, n_objects: int):
    sequences = {
        # KITTI-like scenes: cars and pedestrians of tens to ~150 pixels moving a few pixels
        # a frame, most tracks lasting a good part of the sequence; no split-rectangle ties.
        ms.kitti_seq_name(k): ms.make_sequence(
            1000 + k,
            n_frames=n_frames,
            shape=SHAPE,
            n_objects=n_objects,
            n_ignore=2,
            split_object=False,
            size=1 / 16,
            speed=1 / 250,
        )
        for k in range(n_seq)
    }
    marker = root / f"made-v2-{n_seq}-{n_frames}-{n_objects}"
    if not marker.exists():
        ms.write_benchmark(root / "txt", sequences, benchmark="KITTI-MOTS", formats=("txt",))
        ms.write_benchmark(root / "png", sequences, benchmark="KITTI-MOTS", formats=("png",))
        marker.write_text("")
    return sequences


def trackeval_run(root: Path):
    import trackeval

    config = {
        "USE_PARALLEL": False,
        "PRINT_RESULTS": False,
        "PRINT_CONFIG": False,
        "TIME_PROGRESS": False,
        "PLOT_CURVES": False,
        "LOG_ON_ERROR": None,
    }
    dataset_config = {
        "GT_FOLDER": str(root / "txt" / "gt"),
        "PRINT_CONFIG": False,
        "TRACKERS_FOLDER": str(root / "txt" / "trackers"),
        "OUTPUT_FOLDER": str(root / "te_out"),
    }
    with contextlib.redirect_stdout(io.StringIO()):
        dataset = trackeval.datasets.KittiMOTS(dataset_config)
        metrics = [
            trackeval.metrics.HOTA(),
            trackeval.metrics.CLEAR({"PRINT_CONFIG": False}),
            trackeval.metrics.Identity({"PRINT_CONFIG": False}),
        ]
        res, _ = trackeval.Evaluator(config).evaluate([dataset], metrics)
    return res["KittiMOTS"]["trk"]


def arrays_run(sequences, threads):
    return {name: evaluate_mots(s.gt, s.tracker, threads=threads) for name, s in sequences.items()}


def worst_difference(ours: dict, theirs: dict) -> float:
    worst = 0.0
    for seq, classes in ours.items():
        for cls, metrics in classes.items():
            for metric in ("HOTA", "CLEAR", "Identity", "Count"):
                for field, value in metrics[metric].items():
                    diff = np.max(
                        np.abs(
                            np.asarray(value, float)
                            - np.asarray(theirs[seq][cls][metric][field], float)
                        )
                    )
                    worst = max(worst, float(diff))
    return worst


def profile(label: str, fn) -> None:
    from pyinstrument import Profiler

    profiler = Profiler(interval=0.002)
    profiler.start()
    fn()
    profiler.stop()
    print(f"\n--- where the time goes: {label} ---")
    print(profiler.output_text(unicode=False, color=False, show_all=False)[:6000])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=4)
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--objects", type=int, default=12)
    parser.add_argument("--quick", action="store_true", help="2 sequences x 12 frames")
    parser.add_argument("--keep", metavar="DIR", help="keep (and reuse) the folders here")
    parser.add_argument("--profile", action="store_true", help="pyinstrument profiles too")
    args = parser.parse_args()
    if args.quick:
        args.sequences, args.frames = 2, 12
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(args.keep or scratch)
        root.mkdir(parents=True, exist_ok=True)
        wall, _, sequences = timed(lambda: make(root, args.sequences, args.frames, args.objects))
        print(
            f"{args.sequences} sequences x {args.frames} frames of {SHAPE[0]}x{SHAPE[1]}, "
            f"{args.objects} objects each (made in {wall:.1f} s); {load()}"
        )
        runs = {}
        runs["TrackEval from txt"] = timed(lambda: trackeval_run(root))
        runs["segconsist, stacks, 1 thread"] = timed(lambda: arrays_run(sequences, 1))
        runs["segconsist, stacks, all cores"] = timed(lambda: arrays_run(sequences, None))
        runs["segconsist, PNG folders"] = timed(
            lambda: evaluate_mots_benchmark(root / "png" / "gt", root / "png" / "trackers")["trk"]
        )
        runs["segconsist, txt files"] = timed(
            lambda: evaluate_mots_benchmark(root / "txt" / "gt", root / "txt" / "trackers")["trk"]
        )
        reference_wall, reference_cpu, reference = runs["TrackEval from txt"]
        print(
            f"\n{'run':<32}{'wall s':>9}{'CPU s':>9}{'TrackEval/this (wall)':>24}"
            f"{'(CPU)':>8}{'max |diff|':>12}"
        )
        for label, (wall, cpu, result) in runs.items():
            per_seq = {k: v for k, v in result.items() if k != "COMBINED_SEQ"}
            diff = worst_difference(per_seq, reference)
            print(
                f"{label:<32}{wall:9.2f}{cpu:9.2f}{reference_wall / wall:24.1f}"
                f"{reference_cpu / max(cpu, 1e-9):8.1f}{diff:12.1e}"
            )
        print(f"\n{load()}")
        if args.profile:
            profile("TrackEval from txt", lambda: trackeval_run(root))
            profile(
                "segconsist, PNG folders",
                lambda: evaluate_mots_benchmark(root / "png" / "gt", root / "png" / "trackers"),
            )
            profile("segconsist, stacks, all cores", lambda: arrays_run(sequences, None))


if __name__ == "__main__":
    main()
