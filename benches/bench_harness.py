"""Is ``segconsist compare`` bound by decoding files? Its time against decoding alone.

Generates N pairs of 576 x 768 16-bit label PNGs (benches/synthetic.py's traffic_frames, in
batches, written with Pillow on the same number of threads), then times, interleaved and
repeated (medians):

- decode only: ``read_pairs`` over both folders, the reader the command uses, same threads;
- ``segconsist.compare(A, B, out)`` (the job the command runs) with the same threads,
  everything included: pairing, scoring, the chunked part files and journal, the analysis, the
  tables, the figures and the report;
- the same without figures (``figures=False``), to show what the fixed cost of drawing adds;
- decode only with one thread, for the decoder's own scaling.

Targets (the issue's): compare <= 1.2 x decode-only, and decoding on two threads >= 1.6 x one.

    python benches/bench_harness.py [--frames 2000] [--threads 2] [--repeat 3] [--keep DIR]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
try:
    import segconsist  # noqa: F401
except ImportError:  # a checkout without the package installed
    sys.path.insert(0, str(HERE.parent / "python"))

import segconsist  # noqa: E402
from segconsist.io import open_frames, pair_frames, read_pairs  # noqa: E402
from synthetic import traffic_frames  # noqa: E402

HEIGHT, WIDTH = 576, 768


def generate(folder: Path, n_frames: int, threads: int, batch: int) -> None:
    """Write A and B as ``a/a000000.png ...`` and ``b/b000000.png ...``."""
    from PIL import Image

    (folder / "a").mkdir(parents=True, exist_ok=True)
    (folder / "b").mkdir(parents=True, exist_ok=True)

    def write(item):
        number, frame_a, frame_b = item
        Image.fromarray(frame_a).save(folder / "a" / f"a{number:06d}.png")
        Image.fromarray(frame_b).save(folder / "b" / f"b{number:06d}.png")

    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        for start in range(0, n_frames, batch):
            count = min(batch, n_frames - start)
            # each batch is its own scene (seed), so generating stays bounded in memory
            a, b = traffic_frames(count, HEIGHT, WIDTH, seed=start // batch)
            list(pool.map(write, ((start + k, a[k], b[k]) for k in range(count))))


def _cpu() -> float:
    """CPU seconds used so far by this process and its finished children (figure workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def decode_only(folder: Path, threads: int):
    start, cpu = time.perf_counter(), _cpu()
    source_a, source_b = open_frames(folder / "a"), open_frames(folder / "b")
    numbers, _, _ = pair_frames(source_a, source_b)
    checksum = 0
    for _, frame_a, frame_b in read_pairs(source_a, source_b, numbers, threads=threads):
        checksum += int(frame_a[0, 0]) + int(frame_b[-1, -1])
    return time.perf_counter() - start, _cpu() - cpu


def compare(folder: Path, threads: int, **options):
    start, cpu = time.perf_counter(), _cpu()
    segconsist.compare(
        folder / "a",
        folder / "b",
        folder / "out",
        threads=threads,
        progress=False,
        restart=True,
        **options,
    )
    return time.perf_counter() - start, _cpu() - cpu


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000, help="pairs to generate (2000)")
    parser.add_argument("--threads", type=int, default=2, help="threads for every step (2)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each timing (3)")
    parser.add_argument("--batch", type=int, default=100, help="frames generated at once (100)")
    parser.add_argument("--keep", type=Path, help="generate into (or reuse) this folder")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="segconsist-harness-") as scratch:
        folder = args.keep or Path(scratch)
        if not (folder / "a").is_dir() or len(list((folder / "a").iterdir())) != args.frames:
            start = time.perf_counter()
            generate(folder, args.frames, args.threads, args.batch)
            print(
                f"generated {args.frames} pairs of {WIDTH}x{HEIGHT} uint16 PNGs in "
                f"{time.perf_counter() - start:.0f} s"
            )
        size = sum(p.stat().st_size for side in "ab" for p in (folder / side).iterdir())
        print(
            f"{2 * args.frames} files, {size / 1e6:.0f} MB; threads={args.threads}; "
            f"medians of {args.repeat} interleaved runs; load average before: "
            f"{os.getloadavg()[0]:.1f}"
        )

        runs = {"decode": [], "decode1": [], "compare": [], "compare_nofig": []}
        decode_only(folder, args.threads)  # warm the page cache and the imports
        for _ in range(args.repeat):
            runs["decode"].append(decode_only(folder, args.threads))
            runs["compare"].append(compare(folder, args.threads))
            runs["compare_nofig"].append(compare(folder, args.threads, figures=False))
            runs["decode1"].append(decode_only(folder, 1))
        wall = {name: statistics.median(r[0] for r in values) for name, values in runs.items()}
        cpu = {name: statistics.median(r[1] for r in values) for name, values in runs.items()}

        n = args.frames
        rows = (
            (f"decode only, {args.threads} threads", "decode"),
            ("decode only, 1 thread", "decode1"),
            ("compare, everything", "compare"),
            ("compare, no figures", "compare_nofig"),
        )
        print(f"{'':26s} {'wall s':>8s} {'pairs/s':>8s} {'CPU s':>8s}")
        for label, name in rows:
            print(f"{label:26s} {wall[name]:8.2f} {n / wall[name]:8.1f} {cpu[name]:8.2f}")
        print(
            f"compare / decode-only, wall: {wall['compare'] / wall['decode']:.2f}x "
            f"(target <= 1.2); CPU: {cpu['compare'] / cpu['decode']:.2f}x"
        )
        print(
            f"compare without figures / decode-only, wall: "
            f"{wall['compare_nofig'] / wall['decode']:.2f}x; CPU: "
            f"{cpu['compare_nofig'] / cpu['decode']:.2f}x"
        )
        print(
            f"decode, {args.threads} threads vs 1, wall: {wall['decode1'] / wall['decode']:.2f}x "
            "(target >= 1.6)"
        )
        print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
