"""segconsist's contingency-table kernel against the peers a user would otherwise use, in one run.

Four deterministic inputs, the ones of the kernel issues' targets:

1. traffic-like frames: 200 x 576x768 uint16 stacks (benches/synthetic.py);
2. many labels: 20 x 1024x1024 uint32 frames, ~3,000 cell-like instances in each image;
3. huge ids: one 128x512x512 uint64 volume, ~50,000 supervoxels with random 40-bit ids in A and B;
4. random noise: one 2048x2048 uint32 pair of uniform random labels at three cardinalities,
   256 (``noise256``: 65,536 possible pairs), 65,536 (``noise65536``) and 2^32 - 1 labels a
   side (``noise``: every pixel a new pair);
5. ``memory`` (not timed against the peers): noise with ~10^6 ids a side, every pixel a new pair,
   whose extra memory is compared with the size of the result (2000² by default, the issue's
   8000² with 64 M pairs behind ``--full-memory``).

Every case prints the strategy segconsist's "auto" chose for it (``--strategies`` also times each
strategy forced). Peers: the read-both limit, numba, np.bincount, scikit-image, np.unique of the
packed key, polars, bioimage-cpp (``bioimage_cpp.utils.segmentation_overlap``, the C++ count;
only its construction is timed, and a peer that is not installed is skipped). The noise cases also
time allocating and writing arrays of the lengths and dtypes of segconsist's result, counting
nothing: the floor of any method that returns that table, against which np.unique's rate is read;
and, where most pixels are pairs of their own, np.sort alone of the pixels' pair keys packed into
the fewest bits: the sort that a table in pair order then needs.

Each method is warmed up once (numba compiles then), then timed ``--repeats`` times; the table shows
the median as Mpx/s (pixels of one image per second) and as ratios to the read limit and to
segconsist on one thread. polars runs in a subprocess so that POLARS_MAX_THREADS=2 holds; the extra
memory (peak RSS over the RSS with the inputs loaded) is measured in fresh subprocesses, because
tracemalloc does not see Rust's allocations.

    pip install numba polars scikit-image
    python benches/bench_core.py                   # the full run, a few minutes
    python benches/bench_core.py --quick           # smaller inputs, a smoke test
    python benches/bench_core.py --only many,huge --repeats 3
    python benches/bench_core.py --only memory --full-memory   # the 8000² pair, ~8 GB of RAM
    # instruction counts of the kernel alone on one case, repeatable whatever the load:
    valgrind --tool=callgrind --collect-atstart=no --toggle-collect='*contingency_frames_with*' \
        python benches/bench_core.py --callgrind noise256
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from synthetic import traffic_frames

MIB = 1 << 20
#: Dense tables and sparse row pointers bigger than this are not attempted.
ALLOCATION_LIMIT = 2 << 30
#: A method whose warm-up run took longer than this many seconds is timed at most 3 times.
SLOW_SECONDS = 10.0

CASES = ("traffic", "many", "huge", "noise256", "noise65536", "noise", "memory")
#: One thread's rate as a share of the case's read limit, from the issue: (floor, aim or None).
TARGET_READ_SHARE = {"traffic": (0.49, 0.6), "many": (0.35, None), "huge": (0.25, None)}
#: Labels per side of each noise case, and how many times np.unique's rate segconsist must reach.
NOISE_LABELS = {"noise256": 256, "noise65536": 65_536, "noise": 2**32 - 1}
TARGET_OVER_UNIQUE = {"noise256": 10.0, "noise65536": 3.0, "noise": 3.0}
#: The memory case: extra memory at most this many times the result's own size.
TARGET_MEMORY_OVER_RESULT = 1.5
STRATEGIES = ("runs", "dense", "sort")
#: Two threads over one: never below the first on any row; at least the second in one call on
#: `TWO_THREAD_CASES` (the stack of cells and the volume) when the run got two cores, that is at
#: least `TWO_CORES` of CPU time over wall time.
TARGET_TWO_THREADS = (1.0, 1.7)
TWO_THREAD_CASES = ("many", "huge")
TWO_CORES = 1.8
TARGET_HUGE_MIB = 100.0
#: A single-thread run that got less than this share of a CPU was waiting for one.
BUSY_WARNING = 0.9


# ----------------------------------------------------------------------------- inputs


def _unique_random_ids(rng, n, high):
    """`n` distinct random ids in [1, high), in random order."""
    while True:
        ids = rng.integers(1, high, size=n, dtype=np.uint64)
        if len(np.unique(ids)) == n:
            return ids


def _grid(shape, n_cells):
    """Integer cell spacing (same on every axis) and cell counts for about `n_cells` cells."""
    spacing = max(2, round(float(np.prod(shape, dtype=np.float64) / n_cells) ** (1 / len(shape))))
    return spacing, tuple(-(-size // spacing) for size in shape)


def _jittered_seeds(rng, grid, spacing, jitter):
    """One seed per grid cell, displaced from the cell's centre by up to ±jitter/2 cells."""
    index = np.stack(np.meshgrid(*[np.arange(g) for g in grid], indexing="ij"), axis=-1)
    offset = rng.uniform(-jitter / 2, jitter / 2, size=index.shape)
    return ((index + 0.5 + offset) * spacing).astype(np.float32)


def nearest_seed_labels(shape, spacing, seeds, ids, reach=None, block_pixels=4 << 20):
    """Label every pixel with the id of its nearest seed (a Voronoi tessellation).

    Seeds sit one per cell of a grid with integer `spacing`, near their cell's centre, so the
    nearest seed is looked for among the 3**ndim cells around a pixel's own. Pixels are laid out
    as (position in cell per axis, cell per axis), which lets numpy broadcast each candidate seed
    over its cell without gathering, with long inner loops over cells. The running minimum keeps
    the candidate's number in the low 5 bits of the float32 distance (its bit pattern orders like
    the float), so the search is a chain of np.minimum rather than of slow masked copies; near-ties
    go to either seed. The image is done a slab of cell layers at a time, so memory stays small.
    Where `reach` (one radius per seed) is given, pixels farther than that from their seed get 0.
    """
    ndim = len(shape)
    grid = seeds.shape[:-1]
    inner = (slice(1, -1),) * ndim

    def padded(values, fill, dtype):  # a ring of cells outside the grid, whose seeds never win
        out = np.full([g + 2 for g in grid] + list(values.shape[ndim:]), fill, dtype=dtype)
        out[inner] = values
        return out

    seeds_p = padded(seeds, 1e9, np.float32)
    ids_p = padded(ids.reshape(grid), 0, ids.dtype).reshape(-1)
    reach_p = None if reach is None else padded(reach.reshape(grid), 0, np.float32).reshape(-1)
    strides = np.cumprod([1] + [g + 2 for g in grid[::-1]])[:-1][::-1]
    offsets = list(itertools.product((-1, 0, 1), repeat=ndim))
    offset_flat = np.array([int(np.dot(o, strides)) for o in offsets], dtype=np.intp)

    layers = max(1, block_pixels // (spacing**ndim * int(np.prod(grid[1:]))))
    within = np.arange(spacing, dtype=np.float32) + np.float32(0.5)
    out = np.empty(shape, dtype=ids.dtype)
    for first in range(0, grid[0], layers):
        cells = (min(layers, grid[0] - first),) + tuple(grid[1:])
        as_cells = (1,) * ndim + cells
        full = (spacing,) * ndim + cells
        coords = []  # coordinate along each axis, shaped to broadcast over `full`
        for axis in range(ndim):
            start = first if axis == 0 else 0
            view = [1] * (2 * ndim)
            view[axis], view[ndim + axis] = spacing, cells[axis]
            cell = np.arange(start, start + cells[axis], dtype=np.float32) * spacing
            coords.append((within[:, None] + cell[None, :]).reshape(view))
        best = np.full(full, np.iinfo(np.uint32).max, dtype=np.uint32)
        distance = np.empty(full, dtype=np.float32)
        key = distance.view(np.uint32)
        for number, offset in enumerate(offsets):
            window = tuple(
                slice(base + 1 + o, base + 1 + o + c)
                for base, o, c in zip((first,) + (0,) * (ndim - 1), offset, cells)
            )
            candidate = seeds_p[window]
            partial = 0
            for axis in range(ndim - 1):
                partial = partial + (coords[axis] - candidate[..., axis].reshape(as_cells)) ** 2
            last = (coords[-1] - candidate[..., -1].reshape(as_cells)) ** 2
            np.add(partial, last, out=distance)
            np.bitwise_and(key, np.uint32(~31 & 0xFFFFFFFF), out=key)
            np.bitwise_or(key, np.uint32(number), out=key)
            np.minimum(best, key, out=best)
        # flat index of each pixel's own cell in the padded grid, plus the winner's offset
        own = sum(
            (np.arange(base + 1, base + 1 + c) * stride).reshape(
                [c if d == axis else 1 for d in range(ndim)]
            )
            for axis, (base, c, stride) in enumerate(
                zip((first,) + (0,) * (ndim - 1), cells, strides)
            )
        )
        winner = own.reshape(as_cells) + offset_flat[best & np.uint32(31)]
        label = ids_p[winner]
        if reach is not None:
            nearest = (best & np.uint32(~31 & 0xFFFFFFFF)).view(np.float32)
            label[nearest > reach_p[winner] ** 2] = 0
        # back to image order: (cell, position in cell) per axis
        order = tuple(itertools.chain.from_iterable((ndim + axis, axis) for axis in range(ndim)))
        image = label.transpose(order).reshape([c * spacing for c in cells])
        rows = slice(first * spacing, min(shape[0], (first + cells[0]) * spacing))
        out[rows] = image[
            (slice(0, rows.stop - rows.start),) + tuple(slice(0, s) for s in shape[1:])
        ]
    return out


def many_labels_frames(n_frames=20, size=1024, n_instances=3000, seed=0):
    """Two stacks of crowded cell-like instance segmentations, as two models give on a movie.

    Each frame of A is a field of about `n_instances` touching or nearly touching cells: Voronoi
    cells of jittered grid seeds, each clipped to a disc of its own radius, on background 0. B
    segments the same frame with its seeds displaced by a few pixels and other radii, as a second
    model would. Ids are random uint32, drawn afresh for every frame and for A and B.

    Returns
    -------
    a, b : numpy.ndarray
        uint32 stacks shaped (n_frames, size, size).
    """
    rng = np.random.default_rng(seed)
    shape = (size, size)
    spacing, grid = _grid(shape, n_instances)
    n_cells = int(np.prod(grid))
    a = np.empty((n_frames,) + shape, dtype=np.uint32)
    b = np.empty_like(a)
    for t in range(n_frames):
        seeds = _jittered_seeds(rng, grid, spacing, jitter=0.7)
        reach = rng.uniform(0.5, 0.8, n_cells).astype(np.float32) * spacing
        a[t] = nearest_seed_labels(
            shape, spacing, seeds, _unique_random_ids(rng, n_cells, 2**32), reach
        )
        moved = seeds + rng.normal(0, 0.1 * spacing, seeds.shape).astype(np.float32)
        reach_b = reach * rng.uniform(0.85, 1.15, n_cells).astype(np.float32)
        b[t] = nearest_seed_labels(
            shape, spacing, moved, _unique_random_ids(rng, n_cells, 2**32), reach_b
        )
    return a.astype(np.uint32, copy=False), b.astype(np.uint32, copy=False)


def huge_ids_volume(shape=(128, 512, 512), n_supervoxels=50_000, seed=0):
    """Two supervoxel segmentations of one volume, as an EM pipeline's oversegmentations are.

    A: Voronoi supervoxels of about `n_supervoxels` jittered grid seeds filling the whole volume;
    B: the same with every seed displaced, so that each A supervoxel meets a few B ones. Both have
    random 40-bit ids. Built a slab at a time: a few seconds, a few hundred MiB beside the output.

    Returns
    -------
    a, b : numpy.ndarray
        uint64 volumes of `shape`.
    """
    rng = np.random.default_rng(seed)
    spacing, grid = _grid(shape, n_supervoxels)
    n_cells = int(np.prod(grid))
    seeds = _jittered_seeds(rng, grid, spacing, jitter=0.6)
    a = nearest_seed_labels(shape, spacing, seeds, _unique_random_ids(rng, n_cells, 2**40))
    moved = seeds + rng.normal(0, 0.15 * spacing, seeds.shape).astype(np.float32)
    b = nearest_seed_labels(shape, spacing, moved, _unique_random_ids(rng, n_cells, 2**40))
    return a, b


# ----------------------------------------------------------------------------- methods

_JIT = {}


def _numba_kernels():
    """The numba loops, compiled on first use (numba is imported only when a numba peer runs)."""
    if not _JIT:
        import numba

        @numba.njit(nogil=True)
        def xor_sum(a, b):
            total = np.uint64(0)
            for i in range(a.size):
                total += a[i] ^ b[i]
            return total

        @numba.njit(nogil=True)
        def dense_histogram(a, b):
            table = np.zeros((a.max() + 1, b.max() + 1), dtype=np.uint64)
            for i in range(a.size):
                table[a[i], b[i]] += 1
            return table

        _JIT["xor_sum"], _JIT["dense_histogram"] = xor_sum, dense_histogram
    return _JIT


def _images(a, b, per_frame):
    """The image pairs of a case: the frames of two stacks, or the one pair of volumes."""
    if per_frame:
        return zip(a, b)
    return [(a, b)]


def _dense_cells(a, b):
    return (int(a.max()) + 1) * (int(b.max()) + 1)


def dense_skip(a, b):
    """Why a dense (max_a+1) x (max_b+1) table cannot be used here, or None."""
    cells = _dense_cells(a, b)
    if cells * 8 > ALLOCATION_LIMIT:
        return (
            f"a dense table needs (max_a+1)*(max_b+1) = {cells:.3g} cells "
            f"= {cells * 8 / MIB:.3g} MiB per image"
        )
    return None


def skimage_skip(a, b):
    """Why skimage's contingency_table would not finish here, or None.

    It builds a scipy CSR array whose shape is (max_a+1, max_b+1), and its row pointer alone has
    max_a+2 entries (64-bit once the shape passes 2**31).
    """
    rows = int(a.max()) + 2
    pointer = rows * (8 if rows > 2**31 else 4)
    if pointer > ALLOCATION_LIMIT:
        return (
            f"the CSR row pointer alone would allocate {pointer / 2**30:,.0f} GiB "
            f"(max id of A {rows - 2:,})"
        )
    return None


def packs_in_64_bits(a, b):
    return a.min() >= 0 and b.min() >= 0 and int(a.max()) < 2**32 and int(b.max()) < 2**32


def skip_reason(label, a, b):
    """Why peer `label` cannot run on these images, or None."""
    if label in ("numba dense histogram", "np.bincount(a*nb+b)"):
        return dense_skip(a, b)
    if label == "skimage contingency_table":
        return skimage_skip(a, b)
    if label == "np.unique packed 64-bit key" and not packs_in_64_bits(a, b):
        return "ids need more than 32 bits, so (a, b) does not fit in 64"
    if label == "np.unique packed key, ids relabelled first" and packs_in_64_bits(a, b):
        return "not needed, the ids pack as they are"
    return None


def run_read_limit_numba(a, b, per_frame):
    return _numba_kernels()["xor_sum"](a.reshape(-1), b.reshape(-1))


def run_read_limit(a, b, per_frame):
    """The plain streaming read: numpy's OR-reduction over both arrays viewed as uint64."""
    return [np.bitwise_or.reduce(x.reshape(-1).view(np.uint64)) for x in (a, b)]


def run_segconsist(a, b, per_frame, threads, strategy="auto"):
    import segconsist

    if per_frame:
        return segconsist.overlap_frames(a, b, threads=threads, strategy=strategy)
    return segconsist.overlap(a, b, threads=threads, strategy=strategy)


def run_segconsist_per_frame(a, b, per_frame, threads):
    """A user's loop: one overlap() call per frame (per slice of a volume)."""
    import segconsist

    return [segconsist.overlap(x, y, threads=threads) for x, y in zip(a, b)]


def strategies_of(result):
    """{strategy: frames} of a segconsist result (an Overlap or FrameOverlaps)."""
    names = getattr(result, "strategies", None) or (result.strategy,)
    return {name: names.count(name) for name in sorted(set(names), key=str)}


def table_numba_dense(a, b):
    return _numba_kernels()["dense_histogram"](a.reshape(-1), b.reshape(-1))


def table_bincount(a, b):
    na, nb = int(a.max()) + 1, int(b.max()) + 1
    key = a.reshape(-1).astype(np.int64) * nb + b.reshape(-1)
    return np.bincount(key, minlength=na * nb).reshape(na, nb)


def table_skimage(a, b):
    from skimage.metrics import contingency_table

    return contingency_table(a, b)


def table_unique_packed(a, b):
    key = (a.reshape(-1).astype(np.uint64) << np.uint64(32)) | b.reshape(-1).astype(np.uint64)
    return np.unique(key, return_counts=True)


def table_unique_relabelled(a, b):
    # ids too wide to pack: number each side's labels 0..n-1 first (two more sorts), then pack
    labels_a, index_a = np.unique(a.reshape(-1), return_inverse=True)
    labels_b, index_b = np.unique(b.reshape(-1), return_inverse=True)
    key, counts = table_unique_packed(index_a, index_b)
    return labels_a, labels_b, key, counts


def table_bioimage_cpp(a, b):
    from bioimage_cpp.utils import segmentation_overlap

    return segmentation_overlap(a, b)


def table_polars(a, b):
    import polars as pl

    counts = pl.DataFrame({"a": a.reshape(-1), "b": b.reshape(-1)}).group_by(["a", "b"]).len()
    return counts["a"].to_numpy(), counts["b"].to_numpy(), counts["len"].to_numpy()


def per_image(table):
    def run(a, b, per_frame):
        return [table(x, y) for x, y in _images(a, b, per_frame)]

    return run


# canonical (pairs_a, pairs_b, counts) sorted by pair, to check every peer against segconsist
def canonical(name, table, dtype_a, dtype_b):
    if name in ("numba dense histogram", "np.bincount(a*nb+b)"):
        pa, pb = np.nonzero(table)
        counts = table[pa, pb]
    elif name == "skimage contingency_table":
        coo = table.tocoo()
        keep = coo.data != 0
        pa, pb, counts = coo.row[keep], coo.col[keep], coo.data[keep]
    elif name == "np.unique packed 64-bit key":
        key, counts = table
        pa, pb = key >> np.uint64(32), key & np.uint64(0xFFFFFFFF)
    elif name == "np.unique packed key, ids relabelled first":
        labels_a, labels_b, key, counts = table
        pa, pb = labels_a[key >> np.uint64(32)], labels_b[key & np.uint64(0xFFFFFFFF)]
    elif name.startswith("polars"):
        pa, pb, counts = table
    elif name.startswith("bioimage-cpp"):
        rows = table.overlap_table()
        pa, pb, counts = rows["label_a"], rows["label_b"], rows["count"]
    else:
        pa, pb, counts = table.pairs_a, table.pairs_b, table.intersections
    pa, pb = np.asarray(pa).astype(dtype_a), np.asarray(pb).astype(dtype_b)
    order = np.lexsort((pb, pa))
    return pa[order], pb[order], np.asarray(counts).astype(np.int64)[order]


PER_IMAGE = {
    "numba dense histogram": table_numba_dense,
    "np.bincount(a*nb+b)": table_bincount,
    "skimage contingency_table": table_skimage,
    "np.unique packed 64-bit key": table_unique_packed,
    "np.unique packed key, ids relabelled first": table_unique_relabelled,
    "polars group_by": table_polars,
    "bioimage-cpp segmentation_overlap": table_bioimage_cpp,
}


#: The entry that writes only the arrays of segconsist's result (noise cases).
RESULT_ALONE = "segconsist's result arrays alone, allocated and written"


def result_alone(result):
    """A run that allocates arrays of the lengths and dtypes of `result` (segconsist's Overlap
    of one image pair) and writes every element, counting nothing: what returning that table
    costs before any counting, the floor of any method that returns it. Timed in the same loop
    of calls as the methods, it gets memory from the allocator as their calls do (freed by the
    call before, where the allocator keeps it)."""
    arrays = [getattr(result, name) for name in type(result).__slots__]
    shapes = [(x.shape, x.dtype) for x in arrays if isinstance(x, np.ndarray)]

    def run(a, b, per_frame):
        return [np.ones(shape, dtype) for shape, dtype in shapes]

    return run


#: The entry that sorts the packed pair keys alone (noise cases).
SORT_ALONE = "np.sort of the packed key alone, in the fewest bits"


def packed_key(a, b):
    """Each pixel's pair as one key of the fewest bits both label ranges need (A's offset above
    B's), in the smallest unsigned dtype that holds it: the keys a sort of this table sorts."""
    a, b = (x.reshape(-1).astype(np.uint64) for x in (a, b))
    low_a, low_b = int(a.min()), int(b.min())
    bits_b = max(int(b.max()) - low_b, 1).bit_length()
    bits = bits_b + max(int(a.max()) - low_a, 1).bit_length()
    if bits > 64:
        raise ValueError(f"the label ranges need {bits} bits together, more than a 64-bit key")
    key = ((a - np.uint64(low_a)) << np.uint64(bits_b)) | (b - np.uint64(low_b))
    return key.astype(np.uint32) if bits <= 32 else key


def sort_alone(a, b):
    """A run that sorts the pixels' packed pair keys (`packed_key`, made beforehand) with
    np.sort, and does nothing else: numpy's vectorised sort, the fastest sort of these keys at
    hand. A table sorted by pair, every pixel a new pair, needs that sort or one like it, and
    the result's arrays besides (`result_alone`)."""
    key = packed_key(a, b)

    def run(a, b, per_frame):
        return np.sort(key)

    return run


def method_runner(name, threads):
    if name == "read limit":
        return run_read_limit
    if name == "read limit (numba loop)":
        return run_read_limit_numba
    if name == "segconsist":
        return lambda a, b, per_frame: run_segconsist(a, b, per_frame, threads)
    if name.startswith("segconsist strategy="):
        forced = name.split("=", 1)[1]
        return lambda a, b, per_frame: run_segconsist(a, b, per_frame, threads, forced)
    if name == "segconsist per frame":
        return lambda a, b, per_frame: run_segconsist_per_frame(a, b, per_frame, threads)
    return per_image(PER_IMAGE[name])


# ----------------------------------------------------------------------------- timing


def timed(function):
    """(wall seconds, CPU seconds of this process) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    function()
    return time.perf_counter() - wall, time.process_time() - cpu


def time_method(run, a, b, per_frame, repeats):
    """Seconds of each timed run: one warm-up run first, then `repeats` (3 at most if slow)."""
    warm, _ = timed(lambda: run(a, b, per_frame))
    runs = repeats if warm < SLOW_SECONDS else min(repeats, 3)
    return [timed(lambda: run(a, b, per_frame)) for _ in range(runs)]


def _status(field):
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    raise KeyError(field)


def extra_memory(function):
    """Peak RSS during `function()` above the RSS before it, in bytes (Linux)."""
    import resource

    before = _status("VmRSS")
    try:  # reset the peak, so that earlier peaks (imports, loading) do not hide this one
        with open("/proc/self/clear_refs", "w") as clear:
            clear.write("5")
        function()
        return _status("VmHWM") - before
    except OSError:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        function()
        return max(0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - max(peak, before))


def worker(args):
    """Subprocess side: load the case's inputs, measure one call's memory, then time it."""
    meta = json.loads((Path(args.worker_dir) / "meta.json").read_text())
    a = np.load(Path(args.worker_dir) / "a.npy")
    b = np.load(Path(args.worker_dir) / "b.npy")
    per_frame = meta["per_frame"]
    run = method_runner(args.worker, args.worker_threads)
    threads = args.worker_threads
    if args.worker.startswith("polars"):
        import polars as pl

        threads = pl.thread_pool_size()
    result = {}
    tables = []
    result["extra_bytes"] = extra_memory(lambda: tables.append(run(a, b, per_frame)))
    if args.worker_check:
        first = tables[0][0] if isinstance(tables[0], list) else tables[0]
        np.savez(
            Path(args.worker_dir) / "check.npz", *canonical(args.worker, first, a.dtype, b.dtype)
        )
    result["result_bytes"] = result_bytes(tables[0])
    tables.clear()
    if args.repeats:
        result["times"] = time_method(run, a, b, per_frame, args.repeats)
    result["threads"] = threads
    print(json.dumps(result))


def result_bytes(result):
    """Bytes of the numpy arrays a result holds (its attributes, items or tuple members)."""
    if isinstance(result, np.ndarray):
        return result.nbytes
    if isinstance(result, (list, tuple)):
        return sum(result_bytes(x) for x in result)
    names = getattr(type(result), "__slots__", None) or vars(result)
    return sum(
        getattr(result, n).nbytes for n in names if isinstance(getattr(result, n, None), np.ndarray)
    )


def in_subprocess(method, directory, repeats, threads=1, env=None, check=False):
    command = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        method,
        "--worker-dir",
        str(directory),
        "--worker-threads",
        str(threads),
        "--repeats",
        str(repeats),
    ]
    if check:
        command.append("--worker-check")
    environment = {**os.environ, **(env or {})}
    done = subprocess.run(command, check=False, capture_output=True, text=True, env=environment)
    if done.returncode != 0:
        raise RuntimeError(f"{method} subprocess failed:\n{done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- report


def _version(module):
    try:
        return __import__(module).__version__
    except Exception as err:  # noqa: BLE001 - a missing peer is reported, not fatal
        return f"not available ({type(err).__name__})"


def machine_info():
    model = "unknown"
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            model = next(
                line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name")
            )
    except (OSError, StopIteration):
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count()
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    import segconsist

    core = Path(segconsist._core.__file__)
    built = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(core.stat().st_mtime))
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    lines = [
        f"command: {' '.join([Path(sys.executable).name] + sys.argv)}",
        (
            f"machine: nproc {os.cpu_count()} ({usable} usable), {model}, {memory:.1f} GiB RAM, "
            f"{platform.system()} {platform.release()}, load average {load}"
        ),
        (
            f"python {platform.python_version()}, numpy {np.__version__}, numba "
            f"{_version('numba')}, "
            f"polars {_version('polars')}, scikit-image {_version('skimage')}, scipy "
            f"{_version('scipy')}"
        ),
        f"segconsist {_version('segconsist')} from {core.parent} (_core built {built})",
    ]
    return "\n".join(lines)


def time_interleaved(entries, a, b, per_frame, repeats):
    """Time the in-process entries round-robin, so that a busy neighbour slows them all alike.

    Each is warmed up once first (numba compiles then); one whose warm-up took longer than
    SLOW_SECONDS is timed 3 times at most.
    """
    timed_here = [entry for entry in entries if entry["run"] is not None]
    for entry in timed_here:
        warm, _ = timed(lambda run=entry["run"]: run(a, b, per_frame))
        entry["times"] = []
        entry["runs"] = repeats if warm < SLOW_SECONDS else min(repeats, 3)
    for round_number in range(repeats):
        for entry in timed_here:
            if round_number < entry["runs"]:
                entry["times"].append(timed(lambda run=entry["run"]: run(a, b, per_frame)))


#: Peers whose table is checked only up to this many pairs (bioimage-cpp hands its table over
#: one Python object per pair).
CHECK_PAIRS_UP_TO = 200_000


def run_case(name, title, a, b, per_frame, repeats, out, strategies=False):
    """Time every method that can run on one case, print its table, add its rates to `out`.
    With `strategies`, segconsist is also timed with each strategy forced."""
    print(f"\n## {title}", flush=True)
    entries, notes = [], []
    with tempfile.TemporaryDirectory(prefix="bench_core_") as tmp:
        np.save(Path(tmp) / "a.npy", a)
        np.save(Path(tmp) / "b.npy", b)
        (Path(tmp) / "meta.json").write_text(json.dumps({"per_frame": per_frame}))
        first_a, first_b = (a[0], b[0]) if per_frame else (a, b)

        entries.append({"label": "read limit", "threads": 1, "run": run_read_limit, "extra": None})
        try:
            _numba_kernels()
            entries.append(
                {
                    "label": "read limit (numba loop)",
                    "threads": 1,
                    "run": run_read_limit_numba,
                    "extra": None,
                }
            )
        except ImportError as err:
            notes.append(f"read limit (numba loop): skipped, numba is not installed ({err})")

        import segconsist

        reference = canonical("segconsist", segconsist.overlap(first_a, first_b), a.dtype, b.dtype)
        chosen = strategies_of(run_segconsist(a, b, per_frame, 1))
        notes.append(
            "strategy auto chose: "
            + ", ".join(f"{k} ({v} frame{'s' * (v > 1)})" for k, v in chosen.items())
        )
        for forced in STRATEGIES if strategies else ():
            label = f"segconsist strategy={forced}"
            entries.append(
                {"label": label, "threads": 1, "run": method_runner(label, 1), "extra": None}
            )
        for threads in (1, 2):
            try:
                extra = in_subprocess("segconsist", tmp, repeats=0, threads=threads)["extra_bytes"]
            except RuntimeError as err:
                extra = None
                why = str(err).splitlines()[-1]
                notes.append(f"segconsist, {threads} thread(s): memory not measured, {why}")
            entries.append(
                {
                    "label": "segconsist",
                    "threads": threads,
                    "run": method_runner("segconsist", threads),
                    "extra": extra,
                }
            )
        for threads in (1, 2):
            entries.append(
                {
                    "label": "segconsist per frame",
                    "threads": threads,
                    "run": method_runner("segconsist per frame", threads),
                    "extra": None,
                }
            )

        if name in TARGET_OVER_UNIQUE:
            result = segconsist.overlap(first_a, first_b)
            entries.append(
                {"label": RESULT_ALONE, "threads": 1, "run": result_alone(result), "extra": None}
            )
            # The sort of every pixel's key only where most pixels are pairs of their own: with
            # few pairs (256 labels a side) a table needs no sort of the pixels.
            if 2 * len(result) >= first_a.size:
                entries.append(
                    {"label": SORT_ALONE, "threads": 1, "run": sort_alone(a, b), "extra": None}
                )
        for label, table_of in PER_IMAGE.items():
            reason = skip_reason(label, a, b)
            if reason is not None:
                notes.append(f"{label}: skipped, {reason}")
                continue
            try:
                if label.startswith("polars"):
                    print(f"  {label}: in a subprocess", flush=True)
                    result = in_subprocess(
                        label, tmp, repeats, env={"POLARS_MAX_THREADS": "2"}, check=True
                    )
                    with np.load(Path(tmp) / "check.npz") as check:
                        table = tuple(check[f"arr_{k}"] for k in range(3))
                    entries.append(
                        {
                            "label": label,
                            "threads": result["threads"],
                            "run": None,
                            "times": result["times"],
                            "extra": result["extra_bytes"],
                        }
                    )
                elif label.startswith("bioimage") and len(reference[2]) > CHECK_PAIRS_UP_TO:
                    table_of(first_a[:1], first_b[:1])  # fails here if it is not installed
                    table = reference
                    notes.append(
                        f"{label}: table not checked (more than {CHECK_PAIRS_UP_TO:,} pairs)"
                    )
                    entries.append(
                        {"label": label, "threads": 1, "run": per_image(table_of), "extra": None}
                    )
                else:
                    table = canonical(label, table_of(first_a, first_b), a.dtype, b.dtype)
                    entries.append(
                        {"label": label, "threads": 1, "run": per_image(table_of), "extra": None}
                    )
            except (ImportError, RuntimeError) as err:
                notes.append(f"{label}: skipped, {str(err).splitlines()[-1]}")
                continue
            if not all(np.array_equal(x, y) for x, y in zip(table, reference)):
                notes.append(f"{label}: its table of the first image DIFFERS from segconsist's")

    print(
        f"  timing {sum(e['run'] is not None for e in entries)} methods in turn, "
        f"{repeats} rounds after a warm-up",
        flush=True,
    )
    time_interleaved(entries, a, b, per_frame, repeats)
    rates, rows = {}, []
    for entry in entries:
        walls = [wall for wall, _ in entry["times"]]
        busy = statistics.median(cpu / wall for wall, cpu in entry["times"])
        rate = a.size / statistics.median(walls) / 1e6
        rates[(entry["label"], entry["threads"])] = rate
        cpu_rate = a.size / statistics.median(cpu for _, cpu in entry["times"]) / 1e6
        rates[(entry["label"], entry["threads"], "cpu")] = cpu_rate
        rates[(entry["label"], entry["threads"], "cores")] = busy
        rows.append([entry["label"], entry["threads"], walls, busy, rate, entry["extra"], cpu_rate])

    read = rates.get(("read limit", 1))
    ours = rates[("segconsist", 1)]
    out.append((name, rates, rows, notes))
    print()
    print(
        "| method | threads | runs | median (ms) | min–max (ms) | CPU/wall | Mpx/s | Mpx per CPU-s "
        "| × read limit | segconsist 1 thread is × faster | extra memory (MiB) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, threads, times, busy, rate, extra, cpu_rate in rows:
        of_read = f"{rate / read:.2f}" if read else "–"
        memory = f"{extra / MIB:,.0f}" if extra is not None else "–"
        spread = f"{min(times) * 1e3:,.1f}–{max(times) * 1e3:,.1f}"
        median = statistics.median(times) * 1e3
        print(
            f"| {label} | {threads} | {len(times)} | {median:,.1f} | {spread} | {busy:.2f} "
            f"| {rate:,.0f} | {cpu_rate:,.0f} | {of_read} | {ours / rate:.2f} | {memory} |"
        )
    starved = {
        f"{label} {threads}t": busy
        for label, threads, _, busy, *_ in rows
        if threads == 1 and busy < BUSY_WARNING
    }
    if starved:
        worst = ", ".join(f"{key} {value:.2f}" for key, value in starved.items())
        notes.append(
            f"BUSY MACHINE: single-thread runs got less than {BUSY_WARNING:.0%} of a CPU "
            f"({worst}); "
            "rates here are too low and ratios between methods uncertain"
        )
    for note in notes:
        print(f"- {note}")
    if len(rows) > 1 and reference is not None:
        print(
            "- every table that ran equals segconsist's on the first image "
            f"({len(reference[2]):,} pairs)"
            if not any("DIFFERS" in n for n in notes)
            else "- see above: a peer's table differs"
        )
    return rates


def summary(results):
    print("\n## Against the issue's targets (segconsist)")
    print("| case | measured | target | met |")
    print("|---|---|---|---|")
    busy_cases = []
    for name, rates, rows, notes in results:
        if any(note.startswith("BUSY MACHINE") for note in notes):
            busy_cases.append(name)
        if name == "memory":
            memory_summary(rates)
            continue
        ours = rates[("segconsist", 1)]
        read = rates.get(("read limit", 1))
        if name in TARGET_READ_SHARE and read:
            floor, aim = TARGET_READ_SHARE[name]
            share = ours / read
            want = f"≥ {floor}" + (f", aim {aim}" if aim else "")
            met = "yes" if share >= floor else f"no: {share / floor:.0%} of it"
            if aim and share >= floor:
                met += ", the aim too" if share >= aim else ", not the aim"
            print(
                f"| {name}, 1 thread, of the read limit | {share:.2f} ({ours:,.0f} of "
                f"{read:,.0f} Mpx/s) | {want} | {met} |"
            )
        unique = rates.get(("np.unique packed 64-bit key", 1))
        if name in TARGET_OVER_UNIQUE and unique:
            want = TARGET_OVER_UNIQUE[name]
            over = ours / unique
            print(
                f"| {name}, 1 thread / np.unique of the packed key | {over:.2f}× "
                f"({ours:,.0f} vs {unique:,.0f} Mpx/s) | ≥ {want:.0f}× | "
                f"{'yes' if over >= want else 'no'} |"
            )
            alone = rates.get((RESULT_ALONE, 1))
            if alone:
                print(
                    f"| {name}, its result's arrays alone, allocated and written / np.unique | "
                    f"{alone / unique:.2f}× ({alone:,.0f} Mpx/s) | – | the most any code "
                    "returning this table reaches here, counting nothing |"
                )
            by_sort = rates.get((SORT_ALONE, 1))
            if by_sort:
                print(
                    f"| {name}, np.sort of its packed keys alone / np.unique | "
                    f"{by_sort / unique:.2f}× ({by_sort:,.0f} Mpx/s) | – | numpy's vectorised "
                    "sort of the keys, nothing else |"
                )
            if alone and by_sort:
                # The sort and the arrays one after the other: their times add up.
                both = 1 / (1 / alone + 1 / by_sort)
                print(
                    f"| {name}, that sort and the result's arrays together / np.unique | "
                    f"{both / unique:.2f}× | ≥ {want:.0f}× | "
                    f"{'within reach' if both / unique >= want else 'under the target'}: "
                    "the most a method that sorts the keys as fast reaches here |"
                )
        numba = rates.get(("read limit (numba loop)", 1))
        if numba:
            print(
                f"| {name}, 1 thread, vs the numba read loop | {ours / numba:.2f} × {numba:,.0f} "
                "Mpx/s | (the loop is slower than the streaming read: it flatters) | – |"
            )
        per_frame = rates[("segconsist per frame", 1)]
        if read:
            print(
                f"| {name}, 1 thread, one overlap() per frame | {per_frame / read:.2f} of the "
                f"read limit ({per_frame:,.0f} Mpx/s) | – | – |"
            )
        never, most = TARGET_TWO_THREADS
        for how, label in (("one call", "segconsist"), ("per frame", "segconsist per frame")):
            two = rates[(label, 2)] / rates[(label, 1)]
            cores = rates[(label, 2, "cores")]
            want, met = f"≥ {never:.1f}×", "yes" if two >= never else "no"
            if how == "one call" and name in TWO_THREAD_CASES:
                want = f"≥ {most}× with two cores"
                if cores < TWO_CORES:
                    met = f"not judged: the run got {cores:.2f} cores" + (
                        "" if two >= never else f", and it is under {never:.1f}×"
                    )
                else:
                    met = "yes" if two >= most else "no"
            print(
                f"| {name}, {how}, 2 threads / 1 thread | {two:.2f}× ({cores:.2f} cores) "
                f"| {want} | {met} |"
            )
        if name == "huge":
            for threads in (1, 2):
                extra = next(r[5] for r in rows if r[0] == "segconsist" and r[1] == threads)
                if extra is None:
                    print(
                        f"| {name}, extra memory, {threads} thread(s) | not measured "
                        f"| ≤ {TARGET_HUGE_MIB:.0f} MiB | ? |"
                    )
                    continue
                extra /= MIB
                met = (
                    "yes"
                    if extra <= TARGET_HUGE_MIB
                    else f"no: {extra / TARGET_HUGE_MIB:.1f}× the limit"
                )
                print(
                    f"| {name}, extra memory, {threads} thread(s) | {extra:,.0f} MiB "
                    f"| ≤ {TARGET_HUGE_MIB:.0f} MiB | {met} |"
                )
    if busy_cases:
        print(
            f"- measured on a busy machine ({', '.join(busy_cases)}): see the BUSY MACHINE notes; "
            "the "
            "absolute rates are low, run again when the machine is idle"
        )


def memory_case(full, out):
    """Extra memory of segconsist and np.unique on noise with ~10^6 ids a side (every pixel a new
    pair), each in a fresh subprocess, against the size of segconsist's result."""
    size, ids = (8000, 10**6) if full else (2000, 62_500)
    print(f"\n## memory: one {size}² uint32 noise pair, {ids:,} ids a side", flush=True)
    rng = np.random.default_rng(5)
    a, b = (rng.integers(0, ids, (size, size), dtype=np.uint32) for _ in range(2))
    rates, notes = {}, []
    with tempfile.TemporaryDirectory(prefix="bench_core_") as tmp:
        np.save(Path(tmp) / "a.npy", a)
        np.save(Path(tmp) / "b.npy", b)
        (Path(tmp) / "meta.json").write_text(json.dumps({"per_frame": False}))
        input_bytes = a.nbytes + b.nbytes
        del a, b
        print("| method | seconds | extra memory (MiB) | result (MiB) | extra / result |")
        print("|---|---:|---:|---:|---:|")
        for label in ("segconsist", "np.unique packed 64-bit key"):
            got = in_subprocess(label, tmp, repeats=1)
            wall = got["times"][0][0]
            extra, result = got["extra_bytes"], got["result_bytes"]
            rates[label] = (wall, extra, result)
            print(
                f"| {label} | {wall:.2f} | {extra / MIB:,.0f} | {result / MIB:,.0f} "
                f"| {extra / max(result, 1):.2f} |",
                flush=True,
            )
    notes.append(f"input: {input_bytes / MIB:,.0f} MiB; extra = peak RSS over the loaded inputs")
    for note in notes:
        print(f"- {note}")
    out.append(("memory", rates, [], notes))


def memory_summary(rates):
    wall, extra, result = rates["segconsist"]
    over = extra / max(result, 1)
    met = "yes" if over <= TARGET_MEMORY_OVER_RESULT else "no"
    print(
        f"| memory, extra over the result's own size | {over:.2f}× ({extra / MIB:,.0f} of "
        f"{result / MIB:,.0f} MiB) | ≤ {TARGET_MEMORY_OVER_RESULT}× | {met} |"
    )
    unique_wall = rates["np.unique packed 64-bit key"][0]
    print(f"| memory case, time vs np.unique | {unique_wall / wall:.2f}× faster | – | – |")


def callgrind(case):
    """One segconsist call on `case` (CASE or CASE:STRATEGY) and nothing else, for callgrind."""
    name, _, strategy = case.partition(":")
    a, b, per_frame = case_inputs(name, quick=False)
    run_segconsist(a, b, per_frame, 1, strategy or "auto")
    return 0


def case_inputs(name, quick):
    """(a, b, per_frame) of one timed case."""
    if name == "traffic":
        a, b = traffic_frames(n_frames=20 if quick else 200)
        return a, b, True
    if name == "many":
        frames, size, n = (4, 512, 750) if quick else (20, 1024, 3000)
        a, b = many_labels_frames(n_frames=frames, size=size, n_instances=n)
        return a, b, True
    if name == "huge":
        shape, n = ((32, 256, 256), 3125) if quick else ((128, 512, 512), 50_000)
        a, b = huge_ids_volume(shape=shape, n_supervoxels=n)
        return a, b, False
    size = 512 if quick else 2048
    rng = np.random.default_rng(0)
    labels = NOISE_LABELS[name]
    a, b = (rng.integers(0, labels, (1, size, size), dtype=np.uint32) for _ in range(2))
    return a, b, True


def case_title(name, a, b, took):
    generated = f"(generated in {took:.1f} s)"
    if name == "traffic":
        return f"traffic-like frames: {len(a)} × 576×768 uint16 {generated}"
    if name == "many":
        count = np.mean([len(np.unique(x)) - (x.min() == 0) for x in (a[0], b[0])])
        return (
            f"many labels: {len(a)} × {a.shape[1]}² uint32, ~{count:,.0f} instances per image "
            f"{generated}"
        )
    if name == "huge":
        return (
            f"huge ids: one {'×'.join(map(str, a.shape))} uint64 volume, {len(np.unique(a)):,} "
            f"supervoxels in A, {len(np.unique(b)):,} in B, ids < 2^40 {generated}"
        )
    return (
        f"random noise: one {a.shape[1]}² uint32 pair, {NOISE_LABELS[name]:,} labels a side "
        f"{generated}"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per method (default 3)")
    parser.add_argument("--quick", action="store_true", help="smaller inputs, for a smoke test")
    parser.add_argument(
        "--only",
        default=",".join(CASES),
        help="comma-separated cases to run",
    )
    parser.add_argument(
        "--strategies", action="store_true", help="also time each segconsist strategy forced"
    )
    parser.add_argument(
        "--full-memory", action="store_true", help="the memory case at the issue's 8000² size"
    )
    parser.add_argument("--callgrind", metavar="CASE[:STRATEGY]", help="one segconsist call only")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--worker-dir", help=argparse.SUPPRESS)
    parser.add_argument("--worker-threads", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--worker-check", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return worker(args)
    if args.callgrind:
        return callgrind(args.callgrind)
    cases = [c.strip() for c in args.only.split(",") if c.strip()]
    unknown = set(cases) - set(CASES)
    if unknown:
        parser.error(f"unknown case(s) {sorted(unknown)}; choose from {sorted(CASES)}")

    quick = " (--quick: smaller inputs than the targets assume)" if args.quick else ""
    print("# segconsist core benchmark" + quick)
    print(machine_info())
    print(
        "read limit: np.bitwise_or.reduce over both arrays viewed as uint64 (a plain streaming "
        "read of each once);"
    )
    print("read limit (numba loop): a numba loop summing a ^ b over both, slower, for comparison.")
    print(
        "segconsist: one call (overlap_frames on stacks, overlap on the volume); segconsist per "
        "frame: one overlap() per frame or slice."
    )
    print(
        "Mpx/s: pixels of one image per second, median of the timed runs after one warm-up run. "
        "The peers"
    )
    print(
        "count pairs only; segconsist also returns every label's area. polars runs in a subprocess"
    )
    print("with POLARS_MAX_THREADS=2; extra memory = peak RSS over the RSS with the inputs loaded,")
    print(
        "during one call in a fresh subprocess. CPU/wall: this process's CPU time over wall time, "
        "median;"
    )
    print(
        "below the thread count, the method waited for a CPU (a busy machine) and its rate is too "
        "low;"
    )
    print(
        "Mpx per CPU-s (pixels over CPU time) is then the better guess at an idle machine's rate."
    )

    results = []
    for name in cases:
        if name == "memory":
            memory_case(args.full_memory, results)
            continue
        start = time.perf_counter()
        a, b, per_frame = case_inputs(name, args.quick)
        took = time.perf_counter() - start
        run_case(
            name,
            case_title(name, a, b, took),
            a,
            b,
            per_frame,
            args.repeats,
            results,
            strategies=args.strategies,
        )
        del a, b
    summary(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
