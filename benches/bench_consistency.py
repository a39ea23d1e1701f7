"""How much the analysis adds to the kernel: ``consistency()`` end to end vs ``overlap_frames()``.

Both run on the same 200 deterministic traffic-like 576 x 768 uint16 frames (benches/synthetic.py),
interleaved so that a noisy neighbour slows both alike; medians of several runs. The issue's target
is a ratio of at most 1.5.

    python benches/bench_consistency.py [--frames 200] [--repeat 7] [--threads N]
"""

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import segconsist  # noqa: E402
from segconsist.analysis import consistency, consistency_from_overlaps  # noqa: E402
from synthetic import traffic_frames  # noqa: E402


def timed(function):
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--height", type=int, default=576)
    parser.add_argument("--width", type=int, default=768)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)

    start = time.perf_counter()
    a, b = traffic_frames(args.frames, args.height, args.width)
    print(f"generated {a.shape} {a.dtype} stacks in {time.perf_counter() - start:.2f} s")

    kernel = lambda: segconsist.overlap_frames(a, b, threads=args.threads)  # noqa: E731
    end_to_end = lambda: consistency(a, b, threads=args.threads)  # noqa: E731
    tables = kernel()
    analysis = lambda: consistency_from_overlaps(tables)  # noqa: E731
    kernel(), end_to_end(), analysis()  # warm up: imports, page faults, thread pool

    times = {"overlap_frames": [], "consistency": [], "analysis only": []}
    for _ in range(args.repeat):
        times["overlap_frames"].append(timed(kernel))
        times["consistency"].append(timed(end_to_end))
        times["analysis only"].append(timed(analysis))
    medians = {name: statistics.median(values) for name, values in times.items()}
    result = end_to_end()
    print(f"{len(result.table)} (frame, object) rows, {len(tables.intersections)} pairs")
    for name, value in medians.items():
        spread = ", ".join(f"{v * 1e3:.0f}" for v in sorted(times[name]))
        print(f"{name:>15}: median {value * 1e3:7.1f} ms   (runs: {spread} ms)")
    ratio = medians["consistency"] / medians["overlap_frames"]
    print(f"ratio consistency / overlap_frames: {ratio:.2f} (target <= 1.5)")
    return ratio


if __name__ == "__main__":
    main()
