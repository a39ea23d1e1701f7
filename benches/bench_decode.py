"""How fast label PNGs decode: the Rust decoder against Pillow, on one thread and on two.

Writes N pairs of deterministic 576x768 uint16 label PNGs (benches/synthetic.py's
traffic_frames, saved by Pillow as ``segconsist compare``'s inputs would be: A vehicles, B
motion segments) into a temporary folder, then times, chunk by chunk (every way decodes every
chunk, back to back, in alternating order, so that load from elsewhere hits all alike):

- ``read_frames(decoder="pillow", threads=1)``: Pillow's single-core rate, the reference;
- ``read_frames(decoder="rust")`` with one thread and with two;
- ``read_pairs`` over A and B with two threads (the reader ``compare`` uses today), through
  Pillow and through the Rust decoder (``open_frames(decoder=...)``);
- ``count_files`` (decode and count each pair in Rust, one call per chunk) with one thread and
  two, against ``read_pairs`` + ``overlap_frames`` through Pillow.

It prints frames/s (medians over chunks), CPU ms per frame (all threads of this process), the
ratios against the targets (Rust >= 2x Pillow's single-core rate; two threads >= 1.8x one) and
the load average. Other work on the machine shows in the CPU column less than in the rates;
"cores used" (CPU over wall time) tells whether two threads got two cores.

    python benches/bench_decode.py [--frames 1000] [--chunk 100]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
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
from segconsist.io import count_files, open_frames, read_frames, read_pairs  # noqa: E402
from synthetic import traffic_frames  # noqa: E402

HEIGHT, WIDTH = 576, 768


def generate(folder: Path, pairs: int, batch: int = 100) -> None:
    """Write ``a/a000000.png ...`` and ``b/b000000.png ...`` as bench_harness.py does."""
    from PIL import Image

    (folder / "a").mkdir(parents=True, exist_ok=True)
    (folder / "b").mkdir(parents=True, exist_ok=True)

    def write(item):
        number, frame_a, frame_b = item
        Image.fromarray(frame_a).save(folder / "a" / f"a{number:06d}.png")
        Image.fromarray(frame_b).save(folder / "b" / f"b{number:06d}.png")

    with concurrent.futures.ThreadPoolExecutor(os.cpu_count() or 1) as pool:
        for start in range(0, pairs, batch):
            count = min(batch, pairs - start)
            a, b = traffic_frames(count, HEIGHT, WIDTH, seed=start // batch)
            list(pool.map(write, ((start + k, a[k], b[k]) for k in range(count))))


def timed(run, numbers) -> tuple[float, float]:
    """Wall and CPU seconds (every thread of this process) of ``run(numbers)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    run(numbers)
    return time.perf_counter() - wall, time.process_time() - cpu


def ways(folder: Path) -> dict:
    """name -> (frames decoded per call, function of a chunk of frame numbers)."""
    pillow_a = open_frames(folder / "a", decoder="pillow")
    pillow_b = open_frames(folder / "b", decoder="pillow")
    rust_a = open_frames(folder / "a", decoder="rust")
    rust_b = open_frames(folder / "b", decoder="rust")

    def stack(source, threads):
        return lambda numbers: read_frames(source, frames=numbers, threads=threads)

    def pairs(a, b, threads):
        def run(numbers):
            for _ in read_pairs(a, b, numbers, threads=threads):
                pass

        return run

    def fused(threads):
        return lambda numbers: count_files(
            [rust_a.path(n) for n in numbers], [rust_b.path(n) for n in numbers], threads=threads
        )

    def pillow_counted(numbers):
        frames = list(read_pairs(pillow_a, pillow_b, numbers, threads=2))
        segconsist.overlap_frames([f[1] for f in frames], [f[2] for f in frames], threads=2)

    return {
        "pillow, 1 thread": (1, stack(pillow_a, 1)),
        "rust, 1 thread": (1, stack(rust_a, 1)),
        "rust, 2 threads": (1, stack(rust_a, 2)),
        "read_pairs pillow, 2 threads": (2, pairs(pillow_a, pillow_b, 2)),
        "read_pairs rust, 2 threads": (2, pairs(rust_a, rust_b, 2)),
        "read_pairs+overlap_frames pillow, 2 threads": (2, pillow_counted),
        "count_files, 1 thread": (2, fused(1)),
        "count_files, 2 threads": (2, fused(2)),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000, help="pairs of PNGs to write (1000)")
    parser.add_argument("--chunk", type=int, default=100, help="frames per timed chunk (100)")
    parser.add_argument("--keep", type=Path, help="write into (or reuse) this folder")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="segconsist-decode-") as scratch:
        folder = args.keep or Path(scratch)
        if not (folder / "a").is_dir() or len(list((folder / "a").iterdir())) != args.frames:
            start = time.perf_counter()
            generate(folder, args.frames)
            print(f"wrote {args.frames} pairs in {time.perf_counter() - start:.0f} s")
        size = sum(p.stat().st_size for p in (folder / "a").iterdir()) / args.frames / 1e3
        print(
            f"{args.frames} pairs of {WIDTH}x{HEIGHT} uint16 PNGs (A: {size:.0f} kB a file); "
            f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
        )
        chosen = ways(folder)
        numbers = open_frames(folder / "a").numbers
        chunks = [numbers[i : i + args.chunk] for i in range(0, len(numbers), args.chunk)]
        for run in chosen.values():  # warm the page cache, imports and pools
            run[1](chunks[0][:4])
        rates = {name: [] for name in chosen}
        cpu = {name: 0.0 for name in chosen}
        walls = {name: 0.0 for name in chosen}
        decoded = {name: 0 for name in chosen}
        for index, chunk in enumerate(chunks):
            names = list(chosen) if index % 2 == 0 else list(chosen)[::-1]
            for name in names:
                per_call, run = chosen[name]
                wall, seconds = timed(run, chunk)
                rates[name].append(per_call * len(chunk) / wall)
                cpu[name] += seconds
                walls[name] += wall
                decoded[name] += per_call * len(chunk)
        median = {name: statistics.median(values) for name, values in rates.items()}
        print(
            f"{'':44s} {'frames/s':>9s} {'CPU ms/frame':>13s} {'cores used':>11s}   "
            f"(median of {len(chunks)} chunks)"
        )
        for name in chosen:
            print(
                f"{name:44s} {median[name]:9.0f} {1e3 * cpu[name] / decoded[name]:13.2f} "
                f"{cpu[name] / walls[name]:11.2f}"
            )
        pillow, one, two = (
            median[k] for k in ("pillow, 1 thread", "rust, 1 thread", "rust, 2 threads")
        )
        cpu_ratio = (cpu["pillow, 1 thread"] / decoded["pillow, 1 thread"]) / (
            cpu["rust, 1 thread"] / decoded["rust, 1 thread"]
        )
        print(
            f"rust 1 thread / pillow 1 thread: {one / pillow:.2f}x (target >= 2), "
            f"{cpu_ratio:.2f}x in CPU per frame"
        )
        print(f"rust 2 threads / 1 thread: {two / one:.2f}x (target >= 1.8)")
        fused = (
            median["count_files, 2 threads"] / median["read_pairs+overlap_frames pillow, 2 threads"]
        )
        print(f"count_files / read_pairs+overlap_frames (pillow), 2 threads: {fused:.2f}x")
        print(f"load average after: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
