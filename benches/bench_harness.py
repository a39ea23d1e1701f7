"""Is ``segconsist compare`` bound by decoding files? Its time against decoding alone.

Generates N pairs of 576 x 768 16-bit label PNGs (benches/synthetic.py's traffic_frames, in
batches, written with Pillow on the same number of threads), then times, interleaved and
repeated (medians), everything on the same threads:

- decode only, Rust: ``read_frames`` of both folders, a chunk of 100 frames at a time (the
  decoder ``compare`` uses by default), and the same on one thread, for its own scaling;
- decode only, Pillow: ``read_pairs`` over both folders opened with ``decoder="pillow"``
  (the reader ``compare`` used before the Rust decoder);
- ``segconsist.compare(A, B, out)`` (the job the command runs) with ``decoder="pillow"``
  (today's path) and with the Rust decoder (the default), everything included: pairing,
  scoring, the chunked part files and journal, the analysis, the tables, the figures and
  the report;
- with the Rust decoder, the same without figures (``figures=False``) and without the
  report (``report=False``: the journal and its tables only), to show what the fixed cost
  of tables, figures and crops adds.

Targets (the issues'): compare with the Rust decoder >= 2.5 x compare with Pillow, and
<= 1.2 x Rust decode-only; decoding on two threads >= 1.8 x one (also in CPU time); compare
with the full report <= 2.5 x Rust decode-only (issue 23).

With ``--demo`` it times the demo's writing step instead: ``segconsist demo`` is computed once
into a scratch folder, then ``Comparison.report(out)`` (tables, curves, crops, strips and the
page, nothing computed) is timed into fresh folders. With ``--before DIR`` the same is timed
in the same run with another checkout's package (``DIR/python``, its compiled core built in
place), and the ratio printed (issue 23's target: at most half the time of the code before
its second round, commit 7dab6af). To build that checkout without touching this one's::

    git worktree add --detach /tmp/before 7dab6af
    cd /tmp/before && CARGO_TARGET_DIR=/tmp/before-target cargo build --release --lib
    cp /tmp/before-target/release/lib_core.so python/segconsist/_core.abi3.so

    python benches/bench_harness.py [--frames 2000] [--threads 2] [--repeat 1] [--keep DIR]
    python benches/bench_harness.py --demo [--repeat 3] [--before /tmp/before]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import resource
import statistics
import subprocess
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
from segconsist.io import open_frames, pair_frames, read_frames, read_pairs  # noqa: E402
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


def _load() -> str:
    """The load averages over 1, 5 and 15 minutes, as uptime prints them."""
    return ", ".join(f"{value:.2f}" for value in os.getloadavg())


def decode_pillow(folder: Path, threads: int):
    """Both folders through Pillow, pair by pair, as ``compare(decoder="pillow")`` reads."""
    start, cpu = time.perf_counter(), _cpu()
    source_a = open_frames(folder / "a", decoder="pillow")
    source_b = open_frames(folder / "b", decoder="pillow")
    numbers, _, _ = pair_frames(source_a, source_b)
    checksum = 0
    for _, frame_a, frame_b in read_pairs(source_a, source_b, numbers, threads=threads):
        checksum += int(frame_a[0, 0]) + int(frame_b[-1, -1])
    return time.perf_counter() - start, _cpu() - cpu


def decode_rust(folder: Path, threads: int, chunk: int = 100):
    """Both folders through the Rust decoder, a stack of ``chunk`` frames at a time."""
    start, cpu = time.perf_counter(), _cpu()
    source_a, source_b = open_frames(folder / "a"), open_frames(folder / "b")
    numbers, _, _ = pair_frames(source_a, source_b)
    checksum = 0
    for k in range(0, len(numbers), chunk):
        part = numbers[k : k + chunk]
        stack_a = read_frames(source_a, frames=part, threads=threads)
        stack_b = read_frames(source_b, frames=part, threads=threads)
        checksum += int(stack_a[:, 0, 0].sum()) + int(stack_b[:, -1, -1].sum())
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


def demo_writing(repeat: int, threads: int, keep: Path | None) -> tuple[float, float]:
    """The demo's writing step: ``Comparison.report`` into fresh folders, ``repeat`` times;
    returns the medians (wall, CPU seconds).

    With ``keep`` the demo is computed into that folder once and read back on later runs."""
    from segconsist import cli

    print(f"segconsist from {Path(segconsist.__file__).parent}; load average: {_load()}")
    with tempfile.TemporaryDirectory(prefix="segconsist-demo-") as scratch:
        out = keep or Path(scratch) / "demo"
        argv = ["demo", "--out", str(out), "--quiet", "--threads", str(threads)]
        start = time.perf_counter()
        comparison = cli._demo_command(cli.build_parser().parse_args(argv))
        print(f"demo computed (or read back) in {time.perf_counter() - start:.1f} s")
        walls, cpus = [], []
        for k in range(repeat):
            start, cpu = time.perf_counter(), _cpu()
            comparison.report(Path(scratch) / f"again-{k}")
            walls.append(time.perf_counter() - start)
            cpus.append(_cpu() - cpu)
        wall, cpu = statistics.median(walls), statistics.median(cpus)
        print(
            f"demo writing step (Comparison.report), median of {repeat}: {wall:.2f} s wall, "
            f"{cpu:.2f} s CPU ({cpu / wall:.2f} cores); load average after: {_load()}"
        )
    return wall, cpu


def demo_before(before: Path, repeat: int, threads: int) -> tuple[float, float]:
    """:func:`demo_writing` with the package of the checkout ``before``, in a child process
    (its own demo folder: an older tree may not read this one's)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(before / "python"), str(HERE)]))
    argv = [sys.executable, str(Path(__file__).resolve()), "--demo", "--json"]
    argv += ["--repeat", str(repeat), "--threads", str(threads)]
    done = subprocess.run(argv, env=env, check=True, capture_output=True, text=True)
    print("\n".join("  before: " + line for line in done.stdout.splitlines()[:-1]))
    result = json.loads(done.stdout.splitlines()[-1])
    return result["wall"], result["cpu"]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000, help="pairs to generate (2000)")
    parser.add_argument("--threads", type=int, default=2, help="threads for every step (2)")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each timing (1)")
    parser.add_argument("--batch", type=int, default=100, help="frames generated at once (100)")
    parser.add_argument("--keep", type=Path, help="generate into (or reuse) this folder")
    parser.add_argument("--demo", action="store_true", help="time the demo's writing step")
    parser.add_argument(
        "--before", type=Path, help="with --demo: also time this checkout's package (DIR/python)"
    )
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # for --before
    args = parser.parse_args(argv)
    if args.demo:
        wall, cpu = demo_writing(args.repeat, args.threads, args.keep)
        if args.json:
            print(json.dumps({"wall": wall, "cpu": cpu}))
        if args.before is not None:
            old_wall, old_cpu = demo_before(args.before, args.repeat, args.threads)
            print(
                f"demo writing step, this tree / {args.before}: {wall / old_wall:.2f}x wall "
                f"({wall:.2f} s vs {old_wall:.2f} s), {cpu / old_cpu:.2f}x CPU ({cpu:.2f} s vs "
                f"{old_cpu:.2f} s; issue 23's target <= 0.5); load average: {_load()}"
            )
        return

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
            f"{_load()} on {os.cpu_count()} cores"
        )

        runs = {
            "decode_rust": lambda: decode_rust(folder, args.threads),
            "decode_pillow": lambda: decode_pillow(folder, args.threads),
            "compare_pillow": lambda: compare(folder, args.threads, decoder="pillow"),
            "compare_rust": lambda: compare(folder, args.threads),
            "compare_nofig": lambda: compare(folder, args.threads, figures=False),
            "compare_noreport": lambda: compare(folder, args.threads, report=False),
            "decode_rust1": lambda: decode_rust(folder, 1),
        }
        decode_rust(folder, args.threads)  # warm the page cache and the imports
        decode_pillow(folder, args.threads)
        times: dict[str, list] = {name: [] for name in runs}
        for _ in range(args.repeat):
            for name, run in runs.items():
                times[name].append(run())
        wall = {name: statistics.median(r[0] for r in values) for name, values in times.items()}
        cpu = {name: statistics.median(r[1] for r in values) for name, values in times.items()}

        n = args.frames
        rows = (
            (f"decode only, Rust, {args.threads} threads", "decode_rust"),
            ("decode only, Rust, 1 thread", "decode_rust1"),
            (f"decode only, Pillow, {args.threads} threads", "decode_pillow"),
            ("compare, Pillow, everything", "compare_pillow"),
            ("compare, Rust, everything", "compare_rust"),
            ("compare, Rust, no figures", "compare_nofig"),
            ("compare, Rust, no report", "compare_noreport"),
        )
        print(f"{'':32s} {'wall s':>8s} {'pairs/s':>8s} {'CPU s':>8s} {'cores':>6s}")
        for label, name in rows:
            print(
                f"{label:32s} {wall[name]:8.2f} {n / wall[name]:8.1f} {cpu[name]:8.2f} "
                f"{cpu[name] / wall[name]:6.2f}"
            )
        speedup = wall["compare_pillow"] / wall["compare_rust"]
        print(f"compare Rust vs Pillow, wall: {speedup:.2f}x faster (target >= 2.5)")
        for label, name in (
            ("everything", "compare_rust"),
            ("no figures", "compare_nofig"),
            ("no report", "compare_noreport"),
        ):
            print(
                f"compare Rust, {label} / Rust decode-only, wall: "
                f"{wall[name] / wall['decode_rust']:.2f}x (target <= 1.2); CPU: "
                f"{cpu[name] / cpu['decode_rust']:.2f}x"
            )
        print(
            f"compare Rust, everything / Rust decode-only, wall: "
            f"{wall['compare_rust'] / wall['decode_rust']:.2f}x (issue 23's target <= 2.5)"
        )
        print(
            f"fixed cost of the report (everything - no report): "
            f"{wall['compare_rust'] - wall['compare_noreport']:.2f} s, of which figures and "
            f"crops {wall['compare_rust'] - wall['compare_nofig']:.2f} s"
        )
        one, two = wall["decode_rust1"], wall["decode_rust"]
        print(
            f"Rust decode, {args.threads} threads vs 1, wall: {one / two:.2f}x (target >= 1.8); "
            f"CPU per pair {1e3 * cpu['decode_rust1'] / n:.2f} ms on 1 thread, "
            f"{1e3 * cpu['decode_rust'] / n:.2f} ms on {args.threads}"
        )
        print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
