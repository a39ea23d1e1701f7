"""The dask path (segconsist.dask) against the in-memory path on one machine, with default chunks.

Two inputs, each written to zarr stores (zarr's default chunks and compressor) in a temporary
folder:

1. **volume**: ``bench_core.huge_ids_volume()``, one 128x512x512 uint64 volume with ~48,700
   supervoxels and random 40-bit ids in A and in B (``overlap``);
2. **frames**: 2,000 traffic-like frames from ``synthetic.traffic_frames`` (``overlap_frames`` and
   ``consistency``), 288x384 by default, a quarter of the 576x768 of the core benchmark, so that
   both stacks and their stores stay under a GiB beside other jobs (``--height 576 --width 768``
   for the full size).

Timed, interleaved, medians of ``--repeats`` runs, each result checked equal to the in-memory one:

- ``in memory``: ``segconsist.overlap(a, b, threads=2)`` / ``overlap_frames(..., threads=2)`` on
  numpy arrays already in RAM;
- ``in memory, read zarr``: reading both stores into numpy (``store[...]``), then the same call:
  what one machine does with the stores;
- ``dask, numpy input``: ``segconsist.dask.overlap(a, b)`` on the numpy arrays, cut into
  ``segconsist.dask.default_chunks``; dask's threaded scheduler (2 threads here);
- ``dask, zarr path``: ``segconsist.dask.overlap(path_a, path_b)``: the stores read lazily in
  ``default_chunks`` (whole multiples of zarr's chunks);
- ``dask, da.from_zarr``: ``segconsist.dask.overlap(da.from_zarr(path_a), ...)``: zarr's own
  default chunks, as they are;
- ``LocalCluster, ...``: the last two on ``distributed.LocalCluster(n_workers=2,
  threads_per_worker=1, processes=True)`` (its start-up time is printed, not counted).

The per-task overhead is the time of N tiny tasks (4x4 frames one per task; one image cut into N
4x4 blocks, with the tree reduction) less the in-memory time of the same pixels, divided by N.

    python benches/bench_dask.py                    # the full run, a few minutes
    python benches/bench_dask.py --quick            # small inputs, a smoke test
    python benches/bench_dask.py --only volume --repeats 5 --no-cluster
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import dask.array as da
import zarr

import dask
import segconsist
import segconsist.dask
from synthetic import traffic_frames

try:  # the core benchmark's generator, so that both benchmarks time the same volume
    from bench_core import huge_ids_volume
except ImportError:  # pragma: no cover - bench_core.py is absent or broken

    def huge_ids_volume(shape=(128, 512, 512), n_supervoxels=50_000, seed=0):
        """Box-like supervoxels: products of random 1-D partitions, random 40-bit ids."""
        rng = np.random.default_rng(seed)

        def labels(rng):
            per_axis = max(1, round(n_supervoxels ** (1 / 3)))
            cells = [
                np.sort(rng.choice(np.arange(1, n), min(n - 1, per_axis - 1), replace=False))
                for n in shape
            ]
            index = np.ix_(
                *[np.searchsorted(c, np.arange(n), side="right") for c, n in zip(cells, shape)]
            )
            counts = [len(c) + 1 for c in cells]
            flat = (index[0] * counts[1] + index[1]) * counts[2] + index[2]
            return rng.integers(1, 2**40, int(np.prod(counts)), dtype=np.uint64)[flat]

        return labels(rng), labels(rng)


def store(folder, name, array):
    """``array`` in a new zarr store with zarr's default chunks and compressor."""
    path = os.path.join(folder, f"{name}.zarr")
    created = zarr.create_array(path, shape=array.shape, dtype=array.dtype)
    created[...] = array
    return path


def describe_chunks(array, stored):
    default = segconsist.dask.default_chunks(array.shape, array.dtype, storage_chunks=stored.chunks)
    print(
        f"  zarr's default chunks {stored.chunks} ({np.prod(da.from_zarr(stored).numblocks)} "
        f"blocks); segconsist.dask's default chunks for a numpy array or a zarr path "
        f"{tuple(c[0] for c in default)} ({np.prod([len(c) for c in default])} blocks)"
    )


def median_times(methods, repeats):
    """Run every method once to warm up, then ``repeats`` rounds in turn; medians in seconds."""
    results = {}
    for name, method in methods.items():
        results[name] = method()
    times = {name: [] for name in methods}
    for _ in range(repeats):
        for name, method in methods.items():
            start = time.perf_counter()
            method()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in times.items()}, results


def report(title, pixels, medians, baselines):
    print(f"\n{title}")
    print(f"  {'method':<34} {'time':>9} {'Mpx/s':>9}   ratio (throughput vs baseline)")
    for name, seconds in medians.items():
        baseline = baselines.get(name)
        ratio = f"{medians[baseline] / seconds:5.2f}x vs {baseline}" if baseline else ""
        print(f"  {name:<34} {seconds * 1e3:7.0f} ms {pixels / seconds / 1e6:9.1f}   {ratio}")


def check_equal(expected, got, name):
    columns = (
        "pairs_a",
        "pairs_b",
        "intersections",
        "labels_a",
        "areas_a",
        "labels_b",
        "areas_b",
        "index_a",
        "index_b",
    )
    for column in columns:
        left, right = getattr(expected, column), getattr(got, column)
        if left.dtype != right.dtype or not np.array_equal(left, right):
            raise SystemExit(f"{name}: {column} differs from the in-memory result")


def bench_volume(args, folder, client):
    start = time.perf_counter()
    a, b = huge_ids_volume(shape=args.volume_shape)
    print(f"volume: generated {a.shape} {a.dtype} in {time.perf_counter() - start:.1f} s")
    compare_paths(
        folder,
        "volume",
        a,
        b,
        segconsist.overlap,
        segconsist.dask.overlap,
        client,
        args.repeats,
        f"volume {a.shape} uint64, 40-bit ids (overlap)",
    )


def compare_paths(folder, name, a, b, in_memory, on_dask, client, repeats, title):
    """Time `on_dask` from numpy, a zarr path and da.from_zarr (and a cluster) against
    `in_memory` on two threads, check every result equals the in-memory one, report.
    Returns the two zarr paths and the stores opened on them."""
    path_a, path_b = store(folder, f"{name}_a", a), store(folder, f"{name}_b", b)
    store_a, store_b = zarr.open_array(path_a, mode="r"), zarr.open_array(path_b, mode="r")
    describe_chunks(a, store_a)
    methods = {
        "in memory": lambda: in_memory(a, b, threads=2),
        "in memory, read zarr": lambda: in_memory(store_a[...], store_b[...], threads=2),
        "dask, numpy input": lambda: on_dask(a, b),
        "dask, zarr path": lambda: on_dask(path_a, path_b),
        "dask, da.from_zarr": lambda: on_dask(da.from_zarr(path_a), da.from_zarr(path_b)),
    }
    baselines = {
        "dask, numpy input": "in memory",
        "dask, zarr path": "in memory, read zarr",
        "dask, da.from_zarr": "in memory, read zarr",
    }
    if client is not None:
        methods["LocalCluster, zarr path"] = lambda: on_dask(path_a, path_b, client=client)
        methods["LocalCluster, da.from_zarr"] = lambda: on_dask(
            da.from_zarr(path_a), da.from_zarr(path_b), client=client
        )
        baselines["LocalCluster, zarr path"] = "in memory, read zarr"
        baselines["LocalCluster, da.from_zarr"] = "in memory, read zarr"
    medians, results = median_times(methods, repeats)
    for method, result in results.items():
        check_equal(results["in memory"], result, method)
    print(
        f"  {len(results['in memory'].intersections)} overlapping pairs; every method gave the "
        "same table"
    )
    report(title, a.size, medians, baselines)
    return path_a, path_b, store_a, store_b


def bench_frames(args, folder, client):
    start = time.perf_counter()
    a, b = traffic_frames(args.frames, args.height, args.width)
    print(f"\nframes: generated {a.shape} {a.dtype} in {time.perf_counter() - start:.1f} s")
    path_a, path_b, store_a, store_b = compare_paths(
        folder,
        "frames",
        a,
        b,
        segconsist.overlap_frames,
        segconsist.dask.overlap_frames,
        client,
        args.repeats,
        f"frames {a.shape} uint16 (overlap_frames)",
    )

    methods = {
        "in memory": lambda: segconsist.consistency(a, b, threads=2),
        "dask, numpy input": lambda: segconsist.dask.consistency(a, b),
        "in memory, read zarr": lambda: segconsist.consistency(
            store_a[...], store_b[...], threads=2
        ),
        "dask, zarr path": lambda: segconsist.dask.consistency(path_a, path_b),
    }
    medians, results = median_times(methods, args.repeats)
    for name, result in results.items():
        if not result.table.equals(results["in memory"].table):
            raise SystemExit(f"consistency, {name}: the table differs from the in-memory one")
    report(
        f"frames {a.shape} uint16 (consistency, {len(results['in memory'].table)} rows)",
        a.size,
        medians,
        {"dask, numpy input": "in memory", "dask, zarr path": "in memory, read zarr"},
    )


def bench_overhead(args, client):
    n = args.tiny_tasks
    rng = np.random.default_rng(0)
    frames_a = rng.integers(0, 3, (n, 4, 4)).astype(np.uint8)
    frames_b = rng.integers(0, 3, (n, 4, 4)).astype(np.uint8)
    side = int(np.ceil(np.sqrt(n)))
    image_a = rng.integers(0, 3, (4 * side, 4 * side)).astype(np.uint8)
    image_b = rng.integers(0, 3, (4 * side, 4 * side)).astype(np.uint8)
    cases = {
        f"{n} frames of 4x4, one per task": (
            lambda **kw: segconsist.dask.overlap_frames(
                da.from_array(frames_a, chunks=(1, 4, 4)),
                da.from_array(frames_b, chunks=(1, 4, 4)),
                **kw,
            ),
            lambda: segconsist.overlap_frames(frames_a, frames_b, threads=2),
            n,
        ),
        f"one image in {side * side} blocks of 4x4": (
            lambda **kw: segconsist.dask.overlap(
                da.from_array(image_a, chunks=4), da.from_array(image_b, chunks=4), **kw
            ),
            lambda: segconsist.overlap(image_a, image_b, threads=2),
            side * side,
        ),
    }
    print("\nper-task overhead ((dask time - in-memory time) / tasks)")
    for name, (on_dask, in_memory, tasks) in cases.items():
        schedulers = {"threads": {}}
        if client is not None:
            schedulers["LocalCluster"] = {"client": client}
        for label, options in schedulers.items():
            medians, _ = median_times(
                {
                    "dask": lambda on_dask=on_dask, options=options: on_dask(**options),
                    "memory": in_memory,
                },
                args.repeats,
            )
            overhead = (medians["dask"] - medians["memory"]) / tasks
            print(
                f"  {name:<38} {label:<13} {medians['dask'] * 1e3:7.0f} ms in all, "
                f"{overhead * 1e6:6.0f} us per task"
            )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--only", default="volume,frames,overhead", help="comma-separated: volume, frames, overhead"
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--height", type=int, default=288)
    parser.add_argument("--width", type=int, default=384)
    parser.add_argument("--tiny-tasks", type=int, default=1000)
    parser.add_argument("--no-cluster", action="store_true", help="skip the LocalCluster runs")
    parser.add_argument("--quick", action="store_true", help="small inputs, one repeat")
    args = parser.parse_args(argv)
    args.volume_shape = (128, 512, 512)
    if args.quick:
        args.volume_shape, args.frames, args.repeats, args.tiny_tasks = (32, 128, 128), 100, 1, 200
    only = set(args.only.split(","))
    print(
        f"segconsist {segconsist.__version__}, dask {dask.__version__}, zarr {zarr.__version__}, "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; dask's threaded "
        f"scheduler uses {dask.system.CPU_COUNT} threads"
    )
    client = cluster = None
    if not args.no_cluster:
        import distributed

        start = time.perf_counter()
        cluster = distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
        client = distributed.Client(cluster, set_as_default=False)
        print(
            f"LocalCluster of 2 single-threaded worker processes started in "
            f"{time.perf_counter() - start:.1f} s (not counted below)"
        )
    try:
        with tempfile.TemporaryDirectory(prefix="bench_dask_") as folder:
            if "volume" in only:
                bench_volume(args, folder, client)
            if "frames" in only:
                bench_frames(args, folder, client)
        if "overhead" in only:
            bench_overhead(args, client)
    finally:
        if client is not None:
            client.close()
            cluster.close()


if __name__ == "__main__":
    main()
