"""How fast the frame readers decode 16-bit label PNGs, with one and with two threads.

Writes N deterministic 576x768 uint16 label PNGs (moving rectangles, as a segmentation of
traffic would look) into a temporary folder, then times ``read_pairs`` over the folder paired
with itself (two decodes per pair, as ``compare`` reads two folders) with threads=1 and
threads=2, and prints frames/s and the ratio. The issue's target is two threads >= 1.6x one.
Run it on an otherwise idle machine; the numbers are only as quiet as the machine.

    PYTHONPATH=python python benches/bench_decode.py [--frames 2000] [--threads 1 2]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

try:
    from segconsist.io import open_frames, read_pairs
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
    from segconsist.io import open_frames, read_pairs

HEIGHT, WIDTH = 576, 768


def label_frame(number: int, rng_seed: int = 0) -> np.ndarray:
    """Frame ``number`` of a deterministic scene: a background label and 40 moving boxes."""
    rng = np.random.default_rng(rng_seed)
    frame = np.full((HEIGHT, WIDTH), 1, dtype=np.uint16)
    tops = rng.integers(0, HEIGHT - 80, 40)
    lefts = rng.integers(0, WIDTH, 40)
    sizes = rng.integers(20, 80, (40, 2))
    speeds = rng.integers(1, 6, 40)
    for index in range(40):
        left = (lefts[index] + speeds[index] * number) % WIDTH
        height, width = sizes[index]
        # Labels above 255 so the file really needs 16 bits.
        frame[tops[index] : tops[index] + height, left : left + width] = 300 + index * 997
    return frame


def write_frames(folder: Path, count: int, threads: int) -> None:
    from PIL import Image

    def write(number: int) -> None:
        # compress_level 1: fast to write; reading cost is dominated by inflate either way.
        Image.fromarray(label_frame(number)).save(
            folder / f"frame{number:06d}.png", compress_level=1
        )

    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        list(pool.map(write, range(count)))


def decode_rate(source, numbers, threads: int) -> float:
    """Frames decoded per second reading ``numbers`` of the folder paired with itself."""
    start = time.perf_counter()
    checksum = 0
    for _, frame_a, frame_b in read_pairs(source, source, numbers, threads=threads):
        checksum += int(frame_a[0, 0]) + int(frame_b[-1, -1])
    return 2 * len(numbers) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000, help="PNGs to generate (2000)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument(
        "--chunk",
        type=int,
        default=100,
        help="frames per timed chunk; thread counts alternate chunk by chunk",
    )
    arguments = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="segconsist-bench-") as directory:
        folder = Path(directory)
        start = time.perf_counter()
        write_frames(folder, arguments.frames, threads=os.cpu_count() or 1)
        size = sum(path.stat().st_size for path in folder.iterdir()) / 1e6
        print(
            f"wrote {arguments.frames} PNGs {WIDTH}x{HEIGHT} uint16 ({size:.0f} MB) "
            f"in {time.perf_counter() - start:.1f} s"
        )
        source = open_frames(folder)
        chunks = [
            source.numbers[i : i + arguments.chunk] for i in range(0, len(source), arguments.chunk)
        ]
        # Every thread count decodes every chunk, back to back, in alternating order, so a
        # burst of load from elsewhere on the machine hits all of them alike; the median shrugs
        # off short bursts, the best chunk shows the uncontended speed on a busy machine.
        rates = {threads: [] for threads in arguments.threads}
        seconds = {threads: 0.0 for threads in arguments.threads}
        for index, numbers in enumerate(chunks):
            order = arguments.threads if index % 2 == 0 else arguments.threads[::-1]
            for threads in order:
                rate = decode_rate(source, numbers, threads)
                rates[threads].append(rate)
                seconds[threads] += 2 * len(numbers) / rate
        base = arguments.threads[0]
        medians = {threads: float(np.median(rates[threads])) for threads in arguments.threads}
        best = {threads: max(rates[threads]) for threads in arguments.threads}
        for threads in arguments.threads:
            overall = 2 * len(source) / seconds[threads]
            print(
                f"threads={threads}: {medians[threads]:.0f} frames/s median, "
                f"{best[threads]:.0f} best of {len(chunks)} chunks ({overall:.0f} frames/s "
                f"over all {2 * len(source)} decodes)"
            )
        for threads in arguments.threads[1:]:
            print(
                f"ratio threads={threads} / threads={base}: "
                f"{medians[threads] / medians[base]:.2f}x medians, "
                f"{best[threads] / best[base]:.2f}x best"
            )
        print(f"load average after: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
