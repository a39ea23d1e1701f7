"""The contingency tables and the consistency test on dask arrays, for data that outgrows a machine.

A contingency table is additive: the tables of disjoint blocks of pixels sum to the table of the
whole. So every block pair of two chunked arrays goes through the Rust kernel in its own task (one
thread per task), and the partial tables are summed by a tree reduction
(:func:`dask.array.reduction`). Frames never need summing across each other, only the spatial
blocks of one frame do: a block of whole frames is one task and its tables are final. Partial
tables stay sparse at every step, ``(frame, label_a, label_b, count)`` rows summed by sorting
(intermediate sums in the order of a 64-bit hash of the row, checked exactly, the last one in
label order), so nothing dense is ever built, whatever the size of the label ids.

The results are the objects of the in-memory API, :class:`~segconsist.Overlap`,
:class:`~segconsist.FrameOverlaps` and :class:`~segconsist.Consistency`, equal to what
:func:`segconsist.overlap`, :func:`segconsist.overlap_frames` and :func:`segconsist.consistency`
give on the same pixels, array for array and dtype for dtype.

Inputs: dask arrays keep their chunks (B and the mask are rechunked to A's). Numpy arrays, zarr
arrays and paths of zarr arrays are cut by :func:`default_chunks`: even slabs of whole frames,
four per core at least, in whole multiples of the zarr chunks; they are read a block at a time by
the workers, so no process ever holds a whole array.

Scheduling: every function computes on the scheduler dask would use anyway (the threaded one,
or the ``distributed.Client`` set as default), unless told otherwise with ``scheduler=`` (any
value ``dask.compute`` takes: ``"threads"``, ``"synchronous"``, a Client) or ``client=``.

For the command line, :func:`iter_overlaps_from_sources` and :func:`overlaps_from_sources` run
the tables of frames read from disk (folders of PNG, TIFF, npy, zarr, ...) as dask.distributed
tasks, on a scheduler given by its address or on a local cluster started for the run.

Needs the ``dask`` extra: ``pip install 'segconsist[dask]'``.
"""

from __future__ import annotations

import functools
import itertools
import math
import numbers
import operator
import os
import uuid

import numpy as np

from ._shared.checks import check_ignore, check_label

try:
    import dask.array as da
    from dask.highlevelgraph import HighLevelGraph

    import dask
except ImportError as error:  # pragma: no cover - depends on the environment
    raise ImportError(
        "segconsist.dask needs dask: pip install 'segconsist[dask]' "
        "(installs dask[array], distributed and zarr)"
    ) from error

from ._analysis.edges import border_edge_labels, mask_edge_block, mask_edge_labels
from ._frames.distributed import SourceOverlaps, iter_overlaps_from_sources, overlaps_from_sources
from ._shared.threads import usable_cores
from .analysis import consistency_from_overlaps
from .tables import FrameOverlaps, Overlap
from .tables import overlap as _overlap_in_memory
from .tables import overlap_frames as _overlap_frames_in_memory

__all__ = [
    "SourceOverlaps",
    "consistency",
    "default_chunks",
    "iter_overlaps_from_sources",
    "overlap",
    "overlap_frames",
    "overlaps_from_sources",
]


# ------------------------------------------------------------------------------ partial tables


class _Tables:
    """Sparse partial tables of a block of frames: one row per (frame, label_a, label_b).

    Frames are counted from the block's first frame. Rows are sorted by (frame, label_a,
    label_b) when ``ordered``; intermediate sums of the tree keep them in hash order, which is
    cheaper to make, and only the last step of the tree sorts. ``edge_frames`` /
    ``edge_labels`` (sorted, unique) are the labels of A on the image border or mask edge, kept
    only for :func:`consistency`.
    """

    __slots__ = ("counts", "edge_frames", "edge_labels", "frames", "ordered", "pairs_a", "pairs_b")

    def __init__(
        self, frames, pairs_a, pairs_b, counts, ordered=True, edge_frames=None, edge_labels=None
    ):
        self.frames = frames
        self.pairs_a = pairs_a
        self.pairs_b = pairs_b
        self.counts = counts
        self.ordered = ordered
        self.edge_frames = edge_frames
        self.edge_labels = edge_labels

    def __getstate__(self):
        return tuple(getattr(self, name) for name in self.__slots__)

    def __setstate__(self, state):
        for name, value in zip(self.__slots__, state):
            setattr(self, name, value)

    def shifted(self, offset: int) -> _Tables:
        """The same rows with frames counted from ``offset`` frames earlier."""
        edge_frames = None if self.edge_frames is None else self.edge_frames + offset
        return _Tables(
            self.frames + offset,
            self.pairs_a,
            self.pairs_b,
            self.counts,
            self.ordered,
            edge_frames,
            self.edge_labels,
        )


def _ordered_uint64(values: np.ndarray) -> np.ndarray:
    """The values as uint64 in the same order (signed values are shifted by 2**63); a copy."""
    if values.dtype.kind == "i":
        return values.astype(np.int64).view(np.uint64) ^ np.uint64(1 << 63)
    return values.astype(np.uint64)


def _sort_order(*keys: np.ndarray, kind: str = "stable") -> np.ndarray:
    """The permutation that sorts rows by ``keys`` (first key most significant).

    Keys are packed into one uint64 as long as their ranges fit; when the next key does not
    fit, the rows are sorted by the keys packed so far, which are then replaced by the rank of
    their group (a few bits), and packing goes on. One or two single-key argsorts thus do the
    work of a lexsort (~10x slower). Partial tables arrive as sorted runs, which a stable sort
    (timsort) merges in close to linear time, so ``kind="stable"`` is the default.
    """
    n = len(keys[0])
    if n < 2:
        return np.arange(n, dtype=np.intp)
    order = None
    packed, packed_bits = None, 0
    for key in keys:
        values = _ordered_uint64(np.asarray(key) if order is None else np.asarray(key)[order])
        values -= values.min()
        bits = int(values.max()).bit_length()
        if packed is None:
            packed, packed_bits = values, bits
            continue
        if packed_bits + bits > 64:
            # sort by what is packed so far; its groups' ranks take few bits
            step = np.argsort(packed, kind=kind)
            order = step if order is None else order[step]
            packed = packed[step]
            new = np.empty(n, dtype=np.uint64)
            new[0] = 0
            np.not_equal(packed[1:], packed[:-1], out=new[1:], casting="unsafe")
            packed = np.cumsum(new, out=new)
            packed_bits = int(packed[-1]).bit_length()
            values = values[step]
            if packed_bits + bits > 64:  # pragma: no cover - needs 2**24 groups of 64-bit spans
                distinct, values = np.unique(values, return_inverse=True)
                values, bits = values.ravel().astype(np.uint64), (len(distinct) - 1).bit_length()
        packed = (packed << np.uint64(bits)) | values
        packed_bits += bits
    step = np.argsort(packed, kind=kind)
    return step if order is None else order[step]


_MIX_1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX_2 = np.uint64(0x94D049BB133111EB)


def _mixed(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser, elementwise: each input bit flips about half the output bits."""
    x = x ^ (x >> np.uint64(30))
    x *= _MIX_1
    x ^= x >> np.uint64(27)
    x *= _MIX_2
    x ^= x >> np.uint64(31)
    return x


def _starts(*sorted_keys: np.ndarray) -> np.ndarray:
    """Positions where a new run of equal rows begins in rows sorted by ``sorted_keys``."""
    n = len(sorted_keys[0])
    new = np.zeros(n, dtype=bool)
    if n:
        new[0] = True
        for key in sorted_keys:
            new[1:] |= key[1:] != key[:-1]
    return np.flatnonzero(new)


def _edges_merged(tables):
    with_edges = [t for t in tables if t.edge_frames is not None]
    if not with_edges:
        return None, None
    if len(with_edges) == 1:
        return with_edges[0].edge_frames, with_edges[0].edge_labels
    frames = np.concatenate([t.edge_frames for t in with_edges])
    labels = np.concatenate([t.edge_labels for t in with_edges])
    order = _sort_order(frames, labels)
    frames, labels = frames[order], labels[order]
    keep = _starts(frames, labels)
    return frames[keep], labels[keep]


def _summed_in_order(frames, pairs_a, pairs_b, counts):
    """Rows sorted by (frame, a, b) with the counts of equal rows summed."""
    order = _sort_order(frames, pairs_a, pairs_b)
    frames, pairs_a, pairs_b, counts = frames[order], pairs_a[order], pairs_b[order], counts[order]
    starts = _starts(frames, pairs_a, pairs_b)
    if len(starts) < len(counts):
        counts = np.add.reduceat(counts, starts)
        frames, pairs_a, pairs_b = frames[starts], pairs_a[starts], pairs_b[starts]
    return frames, pairs_a, pairs_b, counts


def _summed_by_hash(frames, pairs_a, pairs_b, counts):
    """Rows with the counts of equal rows summed, in the order of a 64-bit hash of the row.

    One argsort of one uint64 key instead of ranking a 40-bit column and sorting on the packed
    key. Exact: rows that share a hash but differ are detected, and then sorted properly.
    """
    key = _mixed(
        _ordered_uint64(pairs_a) ^ _mixed(_ordered_uint64(pairs_b) + frames.astype(np.uint64))
    )
    order = np.argsort(key)
    key = key[order]
    new = np.empty(len(key), dtype=bool)
    new[0] = True
    np.not_equal(key[1:], key[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    frames, pairs_a, pairs_b, counts = frames[order], pairs_a[order], pairs_b[order], counts[order]
    first = starts[np.cumsum(new) - 1]
    if (
        (frames[first] != frames) | (pairs_a[first] != pairs_a) | (pairs_b[first] != pairs_b)
    ).any():
        return _summed_in_order(frames, pairs_a, pairs_b, counts) + (True,)
    if len(starts) < len(counts):
        counts = np.add.reduceat(counts, starts)
        frames, pairs_a, pairs_b = frames[starts], pairs_a[starts], pairs_b[starts]
    return frames, pairs_a, pairs_b, counts, False


def _merged(tables, *, ordered=True) -> _Tables:
    """The sum of partial tables: sparse; sorted by (frame, a, b) if ``ordered``."""
    if len(tables) == 1 and (tables[0].ordered or not ordered):
        return tables[0]
    edge_frames, edge_labels = _edges_merged(tables)
    filled = [t for t in tables if len(t.counts)] or tables[:1]
    columns = [
        np.concatenate([getattr(t, name) for t in filled])
        for name in ("frames", "pairs_a", "pairs_b", "counts")
    ]
    laid_end_to_end = all(t.ordered for t in filled) and all(
        earlier.frames[-1] < later.frames[0] for earlier, later in zip(filled, filled[1:])
    )
    if laid_end_to_end:
        is_ordered = True
    elif ordered or len(columns[3]) < 2:
        columns = _summed_in_order(*columns)
        is_ordered = True
    else:
        *columns, is_ordered = _summed_by_hash(*columns)
    return _Tables(*columns, is_ordered, edge_frames, edge_labels)


def _flatten(nested, into):
    if isinstance(nested, _Tables):
        into.append(nested)
    elif isinstance(nested, np.ndarray):
        for item in nested.flat:
            _flatten(item, into)
    else:
        for item in nested:
            _flatten(item, into)
    return into


def _wrapped(tables: _Tables, ndim: int) -> np.ndarray:
    out = np.empty((1,) * ndim, dtype=object)
    out[(0,) * ndim] = tables
    return out


def _reduce_chunk(block, axis, keepdims):
    return block


def _reduce_combine(parts, axis, keepdims, ndim, ordered):
    kept = ndim if keepdims else ndim - len(axis)
    return _wrapped(_merged(_flatten(parts, []), ordered=ordered), kept)


# --------------------------------------------------------------------------------- the kernel


def _block_tables(
    block_a,
    block_b,
    *extra,
    has_mask,
    has_edge,
    edges,
    ignore_a,
    ignore_b,
    background_a,
    single_image,
    block_counts=None,
    block_id=None,
):
    """One task: the kernel on one block pair (one thread), as a 1-element object array."""
    mask = extra[0] if has_mask else None
    # blocks that arrive over the network may sit unaligned in a message buffer; the kernel
    # borrows only aligned memory
    block_a, block_b = np.require(block_a, requirements="A"), np.require(block_b, requirements="A")
    if single_image:
        # the in-memory overlap() path, so that the label dtypes come out exactly as it gives them
        table = _overlap_in_memory(
            block_a[0],
            block_b[0],
            ignore_a=ignore_a,
            ignore_b=ignore_b,
            mask=None if mask is None else mask[0],
            threads=1,
        )
        frames = np.zeros(len(table.intersections), np.int64)
    else:
        table = _overlap_frames_in_memory(
            block_a, block_b, ignore_a=ignore_a, ignore_b=ignore_b, mask=mask, threads=1
        )
        frames = table.frames
    tables = _Tables(frames, table.pairs_a, table.pairs_b, table.intersections)
    if edges:
        if has_edge:
            edge_frames, values = mask_edge_labels(block_a, extra[-1])
        else:
            edge_frames, values = border_edge_labels(block_a, block_id, block_counts)
        keep = values != background_a
        edge_frames, values = edge_frames[keep], values[keep]
        order = _sort_order(edge_frames, values)
        edge_frames, values = edge_frames[order], values[order]
        unique = _starts(edge_frames, values)
        tables.edge_frames, tables.edge_labels = edge_frames[unique], values[unique]
    return _wrapped(tables, block_a.ndim)


def _block_tables_on_border(*blocks, block_id=None, **options):
    """:func:`_block_tables` told where the block lies (dask passes ``block_id`` only to this)."""
    return _block_tables(*blocks, block_id=block_id, **options)


# -------------------------------------------------------------------------------- arguments


def default_chunks(shape, dtype, *, storage_chunks=None):
    """The chunks given to an input that is not a dask array yet: even slabs along axis 0.

    At least four slabs per core (so that no core idles at the end) and none above dask's
    ``array.chunk-size`` (128 MiB by default); whole frames (or slices) in each, aligned to the
    storage chunks of a zarr or HDF5 array so that no stored chunk is read twice. A slice larger
    than the limit is cut further by dask's ``"auto"`` rule. A dask array keeps its own chunks.

    Parameters
    ----------
    shape : tuple of int
    dtype : dtype
    storage_chunks : tuple of int, optional
        The chunks the array is stored in (``zarr_array.chunks``).

    Returns
    -------
    tuple of tuple of int
        Chunks in dask's normalised form.

    Examples
    --------
    >>> default_chunks((100, 64, 64), "uint16", storage_chunks=(50, 32, 32))
    ((50, 50), (64,), (64,))
    """
    shape = tuple(int(n) for n in shape)
    if not shape or 0 in shape:
        return tuple((n,) for n in shape)
    limit = dask.utils.parse_bytes(dask.config.get("array.chunk-size"))
    slice_bytes = math.prod(shape[1:]) * np.dtype(dtype).itemsize
    if slice_bytes > limit:
        spec = (1,) + ("auto",) * (len(shape) - 1)
        return da.core.normalize_chunks(
            spec, shape, dtype=dtype, limit=limit, previous_chunks=storage_chunks
        )
    n_slabs = max(4 * usable_cores(), math.ceil(shape[0] * slice_bytes / limit))
    step = min(max(1, math.ceil(shape[0] / n_slabs)), max(1, limit // slice_bytes))
    if storage_chunks is not None:
        step = max(storage_chunks[0], step - step % storage_chunks[0])
    return da.core.normalize_chunks((step,) + (-1,) * (len(shape) - 1), shape, dtype=dtype)


def _as_dask(x, chunks=None):
    """A dask array of ``x``: dask arrays as they are; others in :func:`default_chunks` or
    ``chunks``. Paths are opened as zarr arrays; no array is read here."""
    if isinstance(x, da.Array):
        return x
    if isinstance(x, (str, os.PathLike)):
        import zarr

        x = zarr.open_array(os.fspath(x), mode="r")
    if not (hasattr(x, "shape") and hasattr(x, "dtype")):
        x = np.asarray(x)
    storage = getattr(x, "chunks", None)
    if not (
        isinstance(storage, tuple)
        and len(storage) == len(x.shape)
        and all(isinstance(n, numbers.Integral) and n > 0 for n in storage)
    ):
        storage = None
    if chunks is None:
        chunks = default_chunks(x.shape, x.dtype, storage_chunks=storage)
    if type(x).__module__.split(".")[0] == "zarr":
        return da.from_zarr(x, chunks=chunks)
    if isinstance(x, np.ndarray):
        return _from_numpy(x, chunks)
    # name=False: a random key, instead of hashing every byte of the array
    return da.from_array(x, chunks=chunks, name=False)


def _from_numpy(x: np.ndarray, chunks):
    """A dask array of the blocks of ``x``, sliced on demand from one graph key that holds it.

    Not :func:`dask.array.from_array`, which copies an ndarray first (the whole file, for a
    memory map) and hashes every byte to name it.
    """
    chunks = da.core.normalize_chunks(chunks, x.shape, dtype=x.dtype)
    name = f"segconsist-input-{uuid.uuid4().hex}"
    original = f"{name}-original"
    graph = {original: x}
    blocks = itertools.product(*(range(len(c)) for c in chunks))
    for index, slices in zip(blocks, da.core.slices_from_chunks(chunks)):
        graph[(name, *index)] = (operator.getitem, original, slices)
    layers = HighLevelGraph.from_collections(name, graph, dependencies=())
    return da.Array(layers, name, chunks, meta=np.empty((0,) * x.ndim, dtype=x.dtype))


def _check_labels(x, name: str) -> None:
    if np.dtype(x.dtype).kind not in "iub":
        raise TypeError(f"{name} has dtype {x.dtype}; label images must hold integers or bools")


def _compute_options(scheduler, client) -> dict:
    if scheduler is not None and client is not None:
        raise TypeError("give scheduler= or client=, not both")
    chosen = client if client is not None else scheduler
    return {} if chosen is None else {"scheduler": chosen}


def _prepare(a, b, mask, *, frames: bool):
    """Dask arrays of A, B and the mask, checked, with B and the mask in A's chunks.

    Returns the (T, ...) stacks (a single image becomes one frame) and the mask, per frame
    (shaped like the stacks) or shared (frame-shaped), or None.
    """
    a = _as_dask(a)
    _check_labels(a, "a")
    b = _as_dask(b, a.chunks if np.shape(b) == a.shape else None)
    _check_labels(b, "b")
    if frames:
        if a.ndim < 2 or b.ndim < 2:
            raise ValueError(
                f"frame stacks must be shaped (T, ...) with frames of at least one dimension; "
                f"got a of shape {a.shape} and b of shape {b.shape}"
            )
    elif a.ndim == 0 or b.ndim == 0:
        raise ValueError("label images must have at least one dimension, got 0-d input")
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: a has shape {a.shape}, b has shape {b.shape}")
    if mask is not None:
        mask_shape = np.shape(mask)
        chunks = (
            a.chunks
            if mask_shape == a.shape
            else a.chunks[1:]
            if mask_shape == a.shape[1:]
            else None
        )
        mask = _as_dask(mask, chunks)
        if mask.dtype != np.bool_:
            raise TypeError(f"mask must be a bool array, got dtype {mask.dtype}")
        if frames and mask.shape == a.shape[1:]:
            pass
        elif mask.shape != a.shape:
            expected = (
                f"one frame {a.shape[1:]} or one per frame {a.shape}" if frames else f"{a.shape}"
            )
            raise ValueError(f"mask has shape {mask.shape}; expected {expected}")
    if not frames:
        a, b = _one_frame(a), _one_frame(b)
        mask = None if mask is None else _one_frame(mask)
    if b.chunks != a.chunks:
        b = b.rechunk(a.chunks)
    if mask is not None:
        chunks = a.chunks if mask.ndim == a.ndim else a.chunks[1:]
        if mask.chunks != chunks:
            mask = mask.rechunk(chunks)
    return a, b, mask


def _leading_axis(block):
    return block[None]


def _one_frame(x):
    """``x[None]`` as a blockwise layer, which dask fuses with the reads and the kernel."""
    return da.map_blocks(
        _leading_axis,
        x,
        new_axis=0,
        chunks=((1,), *x.chunks),
        dtype=x.dtype,
        meta=np.empty((0,) * (x.ndim + 1), dtype=x.dtype),
    )


#: Partial tables summed in one task of the tree, by default: few levels (each level re-reads
#: every row) while a task's inputs stay small.
SPLIT_EVERY = 32


def _split_every(split_every, numblocks, axes):
    """Per-axis fan-in of the tree: ``split_every`` tables per task, spread over the split axes."""
    if isinstance(split_every, dict):
        return split_every
    if split_every is None:
        split_every = SPLIT_EVERY
    if isinstance(split_every, bool) or not isinstance(split_every, (numbers.Integral, np.integer)):
        raise TypeError(f"split_every must be an integer or a dict, got {split_every!r}")
    if split_every < 2:
        raise ValueError(f"split_every must be at least 2, got {split_every}")
    split = [axis for axis in axes if numblocks[axis] > 1]
    per_axis = max(2, round(split_every ** (1 / max(1, len(split)))))
    while len(split) > 1 and per_axis ** len(split) > split_every and per_axis > 2:
        per_axis -= 1
    return {axis: per_axis for axis in axes}


def _frame_tables(
    a,
    b,
    mask,
    *,
    ignore_a,
    ignore_b,
    edges,
    background_a,
    split_every,
    single_image,
    compute_options,
):
    """The merged partial tables of every frame block, frames counted from the first frame."""
    ignore_a = check_ignore(ignore_a, "ignore_a")
    ignore_b = check_ignore(ignore_b, "ignore_b")
    inputs = [a, b]
    if mask is not None:
        inputs.append(mask)
    has_edge = edges and mask is not None and a.size > 0
    if has_edge:
        lead = mask.ndim - (a.ndim - 1)
        depth = {axis: (1 if axis >= lead else 0) for axis in range(mask.ndim)}
        inputs.append(
            da.map_overlap(
                mask_edge_block,
                mask,
                depth=depth,
                boundary=False,
                dtype=bool,
                lead=lead,
                meta=np.empty((0,) * mask.ndim, bool),
            )
        )
    ndim = a.ndim
    on_border = edges and not has_edge
    tables = da.map_blocks(
        _block_tables_on_border if on_border else _block_tables,
        *inputs,
        block_counts=a.numblocks if on_border else None,
        has_mask=mask is not None,
        has_edge=has_edge,
        edges=edges,
        ignore_a=ignore_a,
        ignore_b=ignore_b,
        background_a=background_a,
        single_image=single_image,
        chunks=tuple((1,) * n for n in a.numblocks),
        dtype=object,
        meta=np.empty((0,) * ndim, dtype=object),
        token="segconsist-block-table",
    )
    if all(n == 1 for n in a.numblocks[1:]):
        # whole frames in every block: nothing to sum, one task per block
        (blocks,) = dask.compute(tables, **compute_options)
        blocks = blocks.reshape(-1)
        starts = np.concatenate([[0], np.cumsum(a.chunks[0])[:-1]]).astype(np.int64)
        return [tables.shifted(int(start)) for tables, start in zip(blocks, starts)]
    reduced = da.reduction(
        tables,
        chunk=_reduce_chunk,
        combine=functools.partial(_reduce_combine, ndim=ndim, ordered=False),
        aggregate=functools.partial(_reduce_combine, ndim=ndim, ordered=True),
        axis=tuple(range(1, ndim)),
        keepdims=False,
        dtype=object,
        split_every=_split_every(split_every, a.numblocks, range(1, ndim)),
        concatenate=False,
        meta=np.empty((0,), dtype=object),
        name="segconsist-merge",
    )
    (blocks,) = dask.compute(reduced, **compute_options)
    starts = np.concatenate([[0], np.cumsum(a.chunks[0])[:-1]]).astype(np.int64)
    return [tables.shifted(int(start)) for tables, start in zip(blocks, starts)]


def _label_dtypes(dtype_a, dtype_b, single_image):
    """The label dtypes the in-memory function gives for inputs of these dtypes (asked of it)."""
    one_a, one_b = np.zeros((1, 1), dtype_a), np.zeros((1, 1), dtype_b)
    if single_image:
        table = _overlap_in_memory(one_a[0], one_b[0])
    else:
        table = _overlap_frames_in_memory(one_a, one_b, threads=1)
    return table.pairs_a.dtype, table.pairs_b.dtype


def _frame_overlaps(tables, n_frames: int, dtypes=None) -> FrameOverlaps:
    """FrameOverlaps from the merged rows (sorted by frame, A label, B label)."""
    merged = _merged(tables)
    frames, pairs_a, pairs_b, counts = merged.frames, merged.pairs_a, merged.pairs_b, merged.counts
    if dtypes is not None:
        pairs_a, pairs_b = (
            pairs_a.astype(dtypes[0], copy=False),
            pairs_b.astype(dtypes[1], copy=False),
        )
    every_frame = np.arange(n_frames + 1)
    pair_offsets = np.searchsorted(frames, every_frame).astype(np.int64)

    def labels_of(sorted_frames, sorted_labels, sorted_counts):
        starts = _starts(sorted_frames, sorted_labels)
        areas = (
            np.add.reduceat(sorted_counts, starts) if len(starts) else np.zeros(0, np.int64)
        ).astype(np.int64, copy=False)
        offsets = np.searchsorted(sorted_frames[starts], every_frame).astype(np.int64)
        group = np.zeros(len(sorted_labels), dtype=np.intp)
        group[starts[1:]] = 1
        return sorted_labels[starts], areas, offsets, np.cumsum(group, dtype=np.intp)

    labels_a, areas_a, label_offsets_a, index_a = labels_of(frames, pairs_a, counts)
    order = _sort_order(frames, pairs_b, kind="quicksort")
    labels_b, areas_b, label_offsets_b, group_b = labels_of(
        frames[order], pairs_b[order], counts[order]
    )
    index_b = np.empty(len(counts), dtype=np.intp)
    index_b[order] = group_b
    return FrameOverlaps(
        pairs_a,
        pairs_b,
        counts.astype(np.int64, copy=False),
        index_a,
        index_b,
        pair_offsets,
        labels_a,
        areas_a,
        label_offsets_a,
        labels_b,
        areas_b,
        label_offsets_b,
    )


# ------------------------------------------------------------------------------- public API


def overlap(
    a, b, *, ignore_a=(), ignore_b=(), mask=None, split_every=None, scheduler=None, client=None
) -> Overlap:
    """The contingency table of two chunked label images or volumes, as :func:`segconsist.overlap`.

    Each block pair is counted by the kernel in its own task; the block tables are summed by a
    tree reduction. Only the sparse tables travel, never pixels between workers (except to bring
    B and the mask into A's chunks, when they differ).

    Parameters
    ----------
    a, b : dask.array.Array, zarr array, path of a zarr array, or array_like
        Label images of the same shape, any number of dimensions (at least one), integer or bool,
        chunked in any way. Zarr arrays and paths are read with :func:`dask.array.from_zarr`
        (their own chunks); numpy arrays are wrapped with :func:`dask.array.asarray` (dask's
        ``"auto"`` chunks). B is rechunked to A's chunks if they differ.
    ignore_a, ignore_b : int or iterable of int, optional
        Labels whose pixels are left out of every count, as in :func:`segconsist.overlap`.
    mask : array of bool, optional
        Same shape as ``a`` (rechunked to A's chunks); pixels where it is False are not counted.
    split_every : int or dict, optional
        The most partial tables one task of the tree reduction sums (default
        :data:`SPLIT_EVERY`, 32), spread evenly over the chunked axes; or a dict of the fan-in
        per axis, as in :func:`dask.array.reduction` (axes of the frame stack: for
        :func:`overlap`, axis ``k`` of the image is axis ``k + 1``).
    scheduler : optional
        Anything :func:`dask.compute` accepts as ``scheduler=`` (``"threads"``, ``"processes"``,
        ``"synchronous"``, a ``distributed.Client``). Default: the active scheduler.
    client : distributed.Client, optional
        The same as ``scheduler=client``.

    Returns
    -------
    Overlap
        Equal to ``segconsist.overlap(numpy_a, numpy_b, ...)``: the same arrays, the same dtypes.

    Raises
    ------
    TypeError
        If an image is not of an integer or bool dtype, the mask is not bool, or an ignore value
        is not an integer.
    ValueError
        If the shapes differ or an image is 0-d.

    Examples
    --------
    >>> import dask.array as da, numpy as np
    >>> import segconsist.dask
    >>> a = da.from_array(np.array([[0, 1, 1], [0, 1, 1]]), chunks=(1, 2))
    >>> b = da.from_array(np.array([[0, 0, 2], [0, 2, 2]]), chunks=(2, 1))
    >>> ov = segconsist.dask.overlap(a, b)
    >>> ov.pairs_a, ov.pairs_b, ov.intersections
    (array([0, 1, 1]), array([0, 0, 2]), array([2, 1, 3]))
    """
    stack_a, stack_b, stack_mask = _prepare(a, b, mask, frames=False)
    tables = _frame_tables(
        stack_a,
        stack_b,
        stack_mask,
        ignore_a=ignore_a,
        ignore_b=ignore_b,
        edges=False,
        background_a=0,
        split_every=split_every,
        single_image=True,
        compute_options=_compute_options(scheduler, client),
    )
    dtypes = _label_dtypes(stack_a.dtype, stack_b.dtype, single_image=True)
    return _frame_overlaps(tables, 1, dtypes)[0]


def overlap_frames(
    a, b, *, ignore_a=(), ignore_b=(), mask=None, split_every=None, scheduler=None, client=None
) -> FrameOverlaps:
    """Contingency tables of every frame pair of two chunked stacks.

    The result is that of :func:`segconsist.overlap_frames`.

    Frames map to tasks directly: a block of whole frames gives its frames' tables at once; a
    frame cut into several spatial blocks has its block tables summed by a tree reduction.

    Parameters
    ----------
    a, b : dask.array.Array, zarr array, path of a zarr array, or array_like, shaped (T, ...)
        Two stacks of label frames of the same shape, chunked over frames, over space or both
        (B is rechunked to A's chunks if they differ). Read as described in :func:`overlap`.
    ignore_a, ignore_b : int or iterable of int, optional
        Labels left out of every count.
    mask : array of bool, optional
        One frame-shaped mask for all frames, or one per frame (shaped like ``a``).
    split_every, scheduler, client : optional
        As in :func:`overlap`.

    Returns
    -------
    FrameOverlaps
        Equal to ``segconsist.overlap_frames(numpy_a, numpy_b, ...)``.

    Raises
    ------
    TypeError, ValueError
        As in :func:`overlap`; also if the stacks have fewer than two dimensions or the mask has
        neither the frame shape nor the stack shape.

    Examples
    --------
    >>> import dask.array as da, numpy as np
    >>> import segconsist.dask
    >>> a = np.zeros((3, 4, 4), np.uint16); a[:, 1:3, 1:3] = 7
    >>> b = np.zeros((3, 4, 4), np.uint16); b[1:, 1:, 1:] = 2
    >>> fo = segconsist.dask.overlap_frames(da.from_array(a, chunks=(2, 2, 4)), b)
    >>> len(fo), fo[1].pairs_a, fo[1].pairs_b
    (3, array([0, 0, 7], dtype=uint16), array([0, 2, 2], dtype=uint16))
    """
    stack_a, stack_b, stack_mask = _prepare(a, b, mask, frames=True)
    tables = _frame_tables(
        stack_a,
        stack_b,
        stack_mask,
        ignore_a=ignore_a,
        ignore_b=ignore_b,
        edges=False,
        background_a=0,
        split_every=split_every,
        single_image=False,
        compute_options=_compute_options(scheduler, client),
    )
    dtypes = _label_dtypes(stack_a.dtype, stack_b.dtype, single_image=False)
    return _frame_overlaps(tables, stack_a.shape[0], dtypes)


def consistency(
    a,
    b,
    *,
    background_a=0,
    background_b=0,
    ignore_a=(),
    ignore_b=(),
    mask=None,
    frame_numbers=None,
    split_every=None,
    scheduler=None,
    client=None,
):
    """The consistency test of two chunked stacks, as :func:`segconsist.consistency`.

    The tables are computed as in :func:`overlap_frames`. Which objects touch the image border
    (or the mask's edge) is found in the same tasks, from the edge pixels of each block only: the
    block faces on the image border, or the mask's edge pixels (found lazily with a one-pixel
    halo, :func:`dask.array.map_overlap`, on the mask alone). The analysis itself runs on the
    merged tables, in this process (:func:`segconsist.consistency_from_overlaps`).

    Parameters
    ----------
    a, b : dask.array.Array, zarr array, path of a zarr array, or array_like, shaped (T, ...)
        A holds the objects (ids persist over frames), B the segments.
    background_a, background_b : int, optional
        The labels meaning "no object" and "no segment", as in :func:`segconsist.consistency`.
    ignore_a, ignore_b : int or iterable of int, optional
        Labels whose pixels are left out of every count.
    mask : array of bool, optional
        Region of interest: one frame-shaped mask or one per frame; its edge counts as border.
    frame_numbers : array_like of int, optional
        Frame numbers to report instead of ``0..T-1``.
    split_every, scheduler, client : optional
        As in :func:`overlap`.

    Returns
    -------
    Consistency
        Equal to ``segconsist.consistency(numpy_a, numpy_b, ...)``.

    Raises
    ------
    TypeError, ValueError
        As in :func:`overlap_frames`, and for a background that is not an integer.

    Examples
    --------
    >>> import dask.array as da, numpy as np
    >>> import segconsist.dask
    >>> a = da.from_array(np.array([[[1, 1, 1, 0]]]), chunks=(1, 1, 2))
    >>> b = np.array([[[2, 2, 3, 3]]])
    >>> c = segconsist.dask.consistency(a, b)
    >>> float(c.table.max_consistency[0]), float(c.table.consistency_best_union[0])
    (0.6666666666666666, 0.75)
    """
    background_a = check_label(background_a, "background_a")
    background_b = check_label(background_b, "background_b")
    stack_a, stack_b, stack_mask = _prepare(a, b, mask, frames=True)
    tables = _frame_tables(
        stack_a,
        stack_b,
        stack_mask,
        ignore_a=ignore_a,
        ignore_b=ignore_b,
        edges=True,
        background_a=background_a,
        split_every=split_every,
        single_image=False,
        compute_options=_compute_options(scheduler, client),
    )
    n_frames = stack_a.shape[0]
    dtypes = _label_dtypes(stack_a.dtype, stack_b.dtype, single_image=False)
    frame_overlaps = _frame_overlaps(tables, n_frames, dtypes)
    edge_frames, edge_labels = _edges_merged(tables)
    if edge_frames is None:
        edge_frames, edge_labels = np.zeros(0, np.int64), np.zeros(0, stack_a.dtype)
    cuts = np.searchsorted(edge_frames, np.arange(1, n_frames))
    border_touch = np.split(edge_labels, cuts) if n_frames else []
    return consistency_from_overlaps(
        frame_overlaps,
        background_a=background_a,
        background_b=background_b,
        frame_numbers=frame_numbers,
        frame_shape=stack_a.shape[1:],
        border_touch=border_touch,
    )


# ------------------------------------------------------------------------ frame sources (CLI)
