"""Two or more builds of segconsist timed against each other, interleaved, on bench_core's inputs.

A kernel change of 5-10 % disappears in the spread of a busy 2-core machine (a neighbour's job,
VM steal, and, for the crowded volume, which physical pages the table lands on: the CPU time of
one process's calls is steady, that of the next process may be 30 % off). So each build runs in
its own fresh subprocess, the builds alternate (A B, then B A, ...), every process times a few
calls after a warm-up, and the medians and minima over the processes are compared as ratios to
the first build. Keep a copy of the package after each build:

    maturin develop --release && cp -r python/segconsist /tmp/build-a/
    # ... change the kernel, build again ...
    maturin develop --release && cp -r python/segconsist /tmp/build-b/
    python benches/ab_builds.py /tmp/build-a /tmp/build-b --cases huge,many --repeats 9

Each DIR holds a ``segconsist`` package with its ``_core`` extension. The inputs are generated
once by ``bench_core.case_inputs`` and kept as .npy files in ``--inputs`` (a temporary directory
by default). Volumes are counted with ``overlap``, stacks with ``overlap_frames``, on one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_core

#: The timed child: imports the package of one build, loads one case, times `inner` calls.
CHILD = """
import json, os, sys, time
sys.path.insert(0, {package_dir!r})
import numpy as np
import segconsist
assert segconsist.__file__.startswith({package_dir!r}), segconsist.__file__
a, b = np.load({a!r}), np.load({b!r})
count = segconsist.overlap_frames if {per_frame!r} else segconsist.overlap
count(a, b, threads=1, strategy={strategy!r})
cpu, wall = time.process_time(), time.perf_counter()
for _ in range({inner!r}):
    count(a, b, threads=1, strategy={strategy!r})
cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
print(json.dumps({{"cpu": cpu / {inner!r}, "wall": wall / {inner!r}, "load": os.getloadavg()[0]}}))
"""


def saved_inputs(case, *, quick, folder):
    """Paths of the case's two images as .npy files in `folder` (made on first use)."""
    paths = [folder / f"{case}{'-quick' if quick else ''}_{side}.npy" for side in "ab"]
    if not all(p.exists() for p in paths):
        a, b, _ = bench_core.case_inputs(case, quick)
        for path, image in zip(paths, (a, b)):
            np.save(path, image)
    return paths


def time_once(build, paths, *, per_frame, strategy, inner):
    """One fresh process of `build`: {cpu, wall, load} of one call, mean of `inner` calls."""
    code = CHILD.format(
        package_dir=str(Path(build).resolve()),
        a=str(paths[0]),
        b=str(paths[1]),
        per_frame=per_frame,
        strategy=strategy,
        inner=inner,
    )
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False
    )
    if done.returncode:
        raise SystemExit(f"the build in {build} failed:\n{done.stderr}")
    return json.loads(done.stdout)


def report(case, pixels, runs):
    """Print one line per build: CPU medians and minima, wall, load, ratios to the first."""
    first = None
    for build, times in runs.items():
        cpu = statistics.median(t["cpu"] for t in times)
        least = min(t["cpu"] for t in times)
        wall = statistics.median(t["wall"] for t in times)
        load = statistics.mean(t["load"] for t in times)
        first = first or (cpu, least)
        print(
            f"{case:8s} {build}: CPU median {cpu * 1e3:7.1f} ms ({pixels / cpu / 1e6:6.1f} Mpx "
            f"per CPU-s), min {least * 1e3:7.1f} ms, wall {wall * 1e3:7.1f} ms, CPU/wall "
            f"{cpu / wall:.2f}; over the first build: median {cpu / first[0]:.3f}, min "
            f"{least / first[1]:.3f}; load {load:.2f}"
        )
        print(f"{'':8s}   CPU of each process (ms): {[round(t['cpu'] * 1e3) for t in times]}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("builds", nargs="+", help="directories that each hold a segconsist copy")
    parser.add_argument("--cases", default="huge", help="bench_core cases, comma-separated")
    parser.add_argument("--repeats", type=int, default=7, help="processes per build and case")
    parser.add_argument("--inner", type=int, default=2, help="timed calls per process")
    parser.add_argument("--strategy", default="auto", help="the strategy every call forces")
    parser.add_argument("--quick", action="store_true", help="bench_core's smaller inputs")
    parser.add_argument("--inputs", type=Path, help="where the .npy inputs are kept")
    args = parser.parse_args(argv)
    folder = args.inputs or Path(tempfile.mkdtemp(prefix="segconsist-ab-"))
    folder.mkdir(parents=True, exist_ok=True)
    print(f"# interleaved builds, one thread; load at the start {os.getloadavg()[0]:.2f}")
    for case in args.cases.split(","):
        paths = saved_inputs(case, quick=args.quick, folder=folder)
        per_frame = case != "huge"  # as bench_core.case_inputs counts them
        runs = {build: [] for build in args.builds}
        for r in range(args.repeats):
            for build in args.builds if r % 2 == 0 else args.builds[::-1]:
                runs[build].append(
                    time_once(
                        build, paths, per_frame=per_frame, strategy=args.strategy, inner=args.inner
                    )
                )
        pixels = np.load(paths[0], mmap_mode="r").size
        report(case, pixels, runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
