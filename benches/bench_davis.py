"""The DAVIS 2017 semi-supervised evaluation, end to end: segconsist against the official path.

Two synthetic DAVIS-sized sets, each made once from a fixed seed and written as palette PNGs
in the DAVIS layout (moving ellipses, some with holes, with void bands; results shifted by
a few pixels, resized, sometimes missed for a frame, with stray blobs):

* many objects: 30 sequences × 70 frames of 480×854, 1 to 5 objects each;
* one object: 4 sequences × 70 frames of 480×854, one object each, where the per-frame
  costs that do not grow with the objects (decoding the PNGs, the tables) weigh most.

Timed for each, from the PNGs to the metrics:

* the reference, ``tests/davis_reference.py``: the official code path (float64 stacks,
  one boolean stack per object, ``_seg2bmap`` and a full-frame ``cv2.dilate`` by
  ``skimage.morphology.disk`` per object and frame), one process, run once;
* ``segconsist.compat.davis.evaluate_semisupervised`` on 1 and 2 threads, the median
  of ``--repeat`` runs.

The metrics are compared (they must agree to 1e-12) and the ratios printed with the
machine's load. Each run's CPU time (user + system, all threads) is printed beside its
wall time: on a shared machine the CPU time is what a run cost and the wall time what
the scheduler gave it, so the one-thread ratio is also given on CPU time.

    python benches/bench_davis.py                   # both sets (a few minutes on 2 cores)
    python benches/bench_davis.py --quick           # 4 sequences × 20 frames each, to try it out
    python benches/bench_davis.py --keep /tmp/davis # keep (and reuse) the generated sets
    python benches/bench_davis.py --case one        # only the one-object set
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import davis_reference as ref
from segconsist.compat import davis


def load() -> str:
    return "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg())


def cpu_seconds() -> float:
    """User + system time of this process, all threads."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def timed(fn):
    """(wall seconds, CPU seconds, result): on a shared machine the CPU time is what a
    run cost, the wall time what it got."""
    c0, t0 = cpu_seconds(), time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, cpu_seconds() - c0, out


#: The sets timed: (sequences, frames, most objects per sequence), full and --quick.
CASES = {
    "many": {"full": (30, 70, 5), "quick": (4, 20, 5)},
    "one": {"full": (4, 70, 1), "quick": (4, 20, 1)},
}


def make(folder: Path, n_sequences: int, n_frames: int, max_objects: int) -> tuple[Path, Path]:
    root, results = folder / "DAVIS", folder / "results"
    stamp = folder / f"made-{n_sequences}x{n_frames}x{max_objects}"
    if not stamp.exists():
        t0 = time.perf_counter()
        ref.make_dataset(
            root,
            results,
            n_sequences=n_sequences,
            n_frames=n_frames,
            shape=(480, 854),
            max_objects=max_objects,
            seed=2017,
        )
        stamp.touch()
        print(f"made {n_sequences} × {n_frames} frames in {time.perf_counter() - t0:.0f} s")
    return root, results


def run_case(name: str, folder: Path, size: tuple[int, int, int], repeat: int) -> dict | None:
    """Time one set: the reference once, segconsist on 1 and 2 threads; None on a mismatch."""
    n_seq, n_frames, max_objects = size
    folder.mkdir(parents=True, exist_ok=True)
    root, results = make(folder, n_seq, n_frames, max_objects)
    print(f"[{name}] before: {load()}")
    ours = {}
    for threads in (1, 2):
        davis.evaluate_semisupervised(results, root, threads=threads)  # warm the file cache
        runs = [
            timed(lambda t=threads: davis.evaluate_semisupervised(results, root, threads=t))
            for _ in range(repeat)
        ]
        wall = statistics.median(r[0] for r in runs)
        cpu = statistics.median(r[1] for r in runs)
        ours[threads] = (wall, cpu, runs[-1][2])
        print(
            f"[{name}] segconsist, {threads} thread(s): median wall {wall:.2f} s, CPU {cpu:.2f} s "
            f"(walls {[round(r[0], 2) for r in runs]}), {load()}"
        )
    n_objects = len(ours[1][2].metrics["J"]["M"])
    print(f"[{name}] {n_seq} sequences × {n_frames} frames of 480×854, {n_objects} objects")
    t_ref, c_ref, want = timed(lambda: ref.evaluate(str(results), str(root), "semi-supervised"))
    print(f"[{name}] reference (official code path): wall {t_ref:.1f} s, CPU {c_ref:.1f} s")
    print(f"[{name}] after: {load()}")
    for m in "JF":
        for s in "MRD":
            for threads in (1, 2):
                got = np.asarray(ours[threads][2].metrics[m][s])
                if not np.allclose(got, want[m][s], rtol=0, atol=1e-12, equal_nan=True):
                    print(f"[{name}] MISMATCH in {m}-{s} ({threads} threads)")
                    return None
    print(f"[{name}] metrics equal to 1e-12")
    return {
        "name": f"{name}: {n_seq} seq × {n_frames} frames, {n_objects} objects",
        "ref": (t_ref, c_ref),
        "ours": {t: ours[t][:2] for t in ours},
    }


def table(rows: list[dict]) -> None:
    print("\n| set | run | wall | CPU | wall vs reference | CPU vs reference |")
    print("|---|---|---:|---:|---:|---:|")
    for row in rows:
        t_ref, c_ref = row["ref"]
        (w1, c1), (w2, c2) = row["ours"][1], row["ours"][2]
        print(
            f"| {row['name']} | reference (official code path) | {t_ref:.1f} s "
            f"| {c_ref:.1f} s | 1× | 1× |"
        )
        print(
            f"| | segconsist, 1 thread | {w1:.2f} s | {c1:.2f} s | {t_ref / w1:.1f}× "
            f"| {c_ref / c1:.1f}× |"
        )
        print(
            f"| | segconsist, 2 threads | {w2:.2f} s | {c2:.2f} s | {t_ref / w2:.1f}× "
            f"({w1 / w2:.2f}× 1 thread) | {c_ref / c2:.1f}× |"
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 sequences × 20 frames a set")
    parser.add_argument("--keep", type=Path, help="make (or reuse) the sets in this folder")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs of segconsist")
    parser.add_argument("--case", choices=[*CASES, "both"], default="both", help="sets to time")
    args = parser.parse_args(argv)
    names = list(CASES) if args.case == "both" else [args.case]
    rows = []
    c0, t0 = time.process_time(), time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep if args.keep is not None else Path(tmp)
        for name in names:
            size = CASES[name]["quick" if args.quick else "full"]
            row = run_case(name, base / name, size, args.repeat)
            if row is None:
                return 1
            rows.append(row)
    table(rows)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(
        f"\nwhole run: wall {wall:.0f} s, CPU {cpu:.0f} s of this process "
        f"({cpu / wall:.2f} cores on average), {os.cpu_count()} cores, {load()}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
