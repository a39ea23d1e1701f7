"""Frame sources read and counted as dask.distributed tasks: the runner behind ``--dask``.

:func:`iter_overlaps_from_sources` sends batches of frame numbers to the workers; each worker
opens the two sources itself (once per process), reads and counts its batch with one thread,
and notes A's labels on the edge of the view; the results come back in batch order.
:func:`overlaps_from_sources` joins them. Both are importable from :mod:`segconsist.dask`.
Needs ``distributed`` (``pip install 'segconsist[dask]'``), imported when a cluster is used.
"""

from __future__ import annotations

import concurrent.futures
import math
import os
import pickle
import threading
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from .._analysis.edges import edge_coordinates
from .._shared.checks import check_ignore, check_label
from .._shared.threads import usable_cores
from ..io import FrameSource, open_frames, read_pairs
from ..tables import FrameOverlaps, overlap_frames


class SourceOverlaps(NamedTuple):
    """Tables of frames read from sources: the inputs of ``consistency_from_overlaps``.

    ``frame_overlaps`` as :func:`segconsist.overlap_frames` gives for the frames read in order;
    ``border_labels`` one sorted array per frame, the labels of A on the image border or the
    mask's edge (``None`` when not asked for); ``frame_shape`` the shape of one frame.

    Attributes
    ----------
    numbers : list of int
        The frame numbers, in the order the tables are.
    frame_overlaps : FrameOverlaps
        One table per frame.
    border_labels : list of ndarray or None
        Per frame, the labels of A on the image border or the mask's edge.
    frame_shape : tuple or None
        The shape of one frame.
    """

    numbers: list
    frame_overlaps: FrameOverlaps
    border_labels: list | None
    frame_shape: tuple | None


_opened_sources: dict = {}


_opened_lock = threading.Lock()


def _opened(source, options):
    """A FrameSource for ``source``; paths are opened once per process (on each worker)."""

    if isinstance(source, FrameSource):
        return source
    key = pickle.dumps((os.fspath(source), sorted(options.items())))
    with _opened_lock:
        opened = _opened_sources.get(key)
    if opened is None:
        opened = open_frames(source, **options)
        with _opened_lock:
            opened = _opened_sources.setdefault(key, opened)
    return opened


@dataclass(frozen=True)
class _BatchJob:
    """What every batch task of one iteration shares (it pickles, for worker processes).

    The sources are open FrameSources (threads of this process) or paths with the
    :func:`segconsist.io.open_frames` keywords each worker opens them with. The mask travels
    beside it, since dask resolves a scattered future only among a task's own arguments.
    """

    source_a: object
    options_a: dict
    source_b: object
    options_b: dict
    ignore_a: tuple
    ignore_b: tuple
    background_a: int
    border: bool
    objects_a: object


def _source_batch(job: _BatchJob, batch, mask):
    """One task: read a batch of frame pairs, count them (one thread), note the edge labels."""

    frames_a, frames_b = [], []
    source_a = _opened(job.source_a, job.options_a)
    source_b = _opened(job.source_b, job.options_b)
    for _, frame_a, frame_b in read_pairs(source_a, source_b, batch, threads=1):
        frames_a.append(frame_a if job.objects_a is None else job.objects_a(frame_a))
        frames_b.append(frame_b)
    tables = overlap_frames(
        frames_a, frames_b, ignore_a=job.ignore_a, ignore_b=job.ignore_b, mask=mask, threads=1
    )
    edges = None
    if job.border:
        edges = []
        coordinates = edge_coordinates(frames_a[0].shape, mask) if frames_a else None
        for frame in frames_a:
            values = frame[coordinates]
            edges.append(np.unique(values[values != job.background_a]))
    shape = tuple(frames_a[0].shape) if frames_a else None
    return SourceOverlaps(list(batch), tables, edges, shape)


def _connect(scheduler, local, workers):
    """(client, close) for an address, a Client, or a new LocalCluster; (None, no-op) otherwise."""
    if local and scheduler is not None:
        raise TypeError("give scheduler= (an address or a Client) or local=True, not both")
    if scheduler is None and not local:
        return None, lambda: None
    try:
        import distributed
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(
            "a dask.distributed scheduler needs distributed: pip install 'segconsist[dask]'"
        ) from error
    if isinstance(scheduler, distributed.Client):
        return scheduler, lambda: None
    if local:
        cluster = distributed.LocalCluster(
            n_workers=workers or usable_cores(),
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
        )
        client = distributed.Client(cluster, set_as_default=False)

        def close():
            client.close()
            cluster.close()

        return client, close
    if not isinstance(scheduler, str) or ":" not in scheduler:
        raise TypeError(
            f"scheduler must be a dask.distributed address (tcp://host:8786) or a Client, "
            f"got {scheduler!r}"
        )
    client = distributed.Client(scheduler, set_as_default=False)
    return client, client.close


def iter_overlaps_from_sources(
    source_a,
    source_b,
    batches,
    *,
    open_a=None,
    open_b=None,
    ignore_a=(),
    ignore_b=(),
    mask=None,
    background_a=0,
    objects_a=None,
    border=True,
    scheduler=None,
    local=False,
    workers=None,
):
    """Tables of batches of frames read from two sources, on dask workers, yielded in order.

    Made for the command line (``segconsist compare --scheduler ADDRESS`` or ``--dask``), which
    writes each batch (its chunk) to its journal as it arrives. Each batch is one task: it reads
    its frame pairs with :func:`segconsist.io.read_pairs`, turns A's frames into objects with
    ``objects_a`` if given, counts them with the kernel on one thread and notes the labels of A
    on the image border or the mask's edge. The batches run at once on the workers; they are
    yielded in the order given. On a distributed scheduler the workers open the sources
    themselves, from their paths, so the frames must be where the workers can read them.

    Parameters
    ----------
    source_a, source_b : str, path or FrameSource
        Anything :func:`segconsist.io.open_frames` opens; a path is opened (once per worker
        process) with the keywords ``open_a`` / ``open_b``. An open FrameSource only works
        without a distributed scheduler (it holds locks and file handles that cannot travel).
    batches : iterable of sequences of int
        Frame numbers, one sequence per task (e.g. the command line's chunks).
    open_a, open_b : dict, optional
        Keywords of :func:`segconsist.io.open_frames` (``format``, ``pattern``, ``offset``,
        ``shape``, ...), the ones that opened the sources in the calling process.
    ignore_a, ignore_b : int or iterable of int, optional
        Labels left out of every count.
    mask : ndarray of bool, optional
        One frame-shaped region of interest, sent to every worker once.
    background_a : int, optional
        Left out of the border labels. Default 0.
    objects_a : callable, optional
        Applied to every frame of A as read, returning the frame of objects to compare (for
        instance connected components); it must pickle for a distributed scheduler. It sees the
        frames of a batch in order but not those of other batches, so it must not carry state
        from frame to frame (linking components over frames cannot run here).
    border : bool, optional
        Find the labels on the border (default True).
    scheduler : str or distributed.Client, optional
        A dask.distributed scheduler address (``"tcp://host:8786"``; connected for the duration
        of the iteration) or a Client. Default: threads of this process.
    local : bool, optional
        Start a ``distributed.LocalCluster`` of ``workers`` single-threaded processes for the
        duration of the iteration.
    workers : int, optional
        Processes of the local cluster, or threads without a scheduler. Default: the usable
        cores.

    Yields
    ------
    SourceOverlaps
        One per batch: its ``numbers``, ``frame_overlaps``, ``border_labels`` (None unless
        ``border``) and ``frame_shape``.

    Raises
    ------
    TypeError
        If an open FrameSource is to travel to worker processes, or the options clash.
    segconsist.io.FrameReadError
        When a frame cannot be read or the two frames of a pair differ in shape, raised when
        that batch's turn comes.

    Examples
    --------
    >>> for part in iter_overlaps_from_sources("gt/", "flow/", chunks, local=True):
    ...     journal.write(part)  # doctest: +SKIP
    """

    open_a, open_b = dict(open_a or {}), dict(open_b or {})
    ignore_a = check_ignore(ignore_a, "ignore_a")
    ignore_b = check_ignore(ignore_b, "ignore_b")
    background_a = check_label(background_a, "background_a")
    batches = [[int(number) for number in batch] for batch in batches]
    if mask is not None:
        mask = np.asarray(mask)
        if mask.dtype != np.bool_:
            raise TypeError(f"mask must be a bool array, got dtype {mask.dtype}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    travels = scheduler is not None or local
    if travels and (isinstance(source_a, FrameSource) or isinstance(source_b, FrameSource)):
        raise TypeError(
            "an open FrameSource cannot be sent to worker processes; pass the path and the "
            "open_frames keywords (open_a=, open_b=) so that each worker opens it"
        )
    job = _BatchJob(
        source_a, open_a, source_b, open_b, ignore_a, ignore_b, background_a, border, objects_a
    )
    return _iterate_batches(job, batches, mask, scheduler=scheduler, local=local, workers=workers)


def _iterate_batches(job: _BatchJob, batches, mask, *, scheduler, local, workers):
    client, close = _connect(scheduler, local, workers)
    opened_here = []
    try:
        if client is None:
            # threads of this process: open once here and share the sources
            opened = {}
            for side in ("a", "b"):
                source = getattr(job, f"source_{side}")
                if not isinstance(source, FrameSource):
                    source = open_frames(source, **getattr(job, f"options_{side}"))
                    opened_here.append(source)
                opened[f"source_{side}"], opened[f"options_{side}"] = source, {}
            job = replace(job, **opened)
        else:
            job = replace(job, source_a=os.fspath(job.source_a), source_b=os.fspath(job.source_b))
        if client is not None:
            shared_mask = client.scatter(mask, broadcast=True) if mask is not None else None
            futures = [
                client.submit(_source_batch, job, batch, shared_mask, pure=False)
                for batch in batches
            ]
            try:
                for future in futures:
                    yield future.result()
            finally:
                client.cancel(futures)
        else:
            threads = workers or usable_cores()
            with concurrent.futures.ThreadPoolExecutor(threads) as pool:
                pending = []
                try:
                    for batch in batches:
                        pending.append(pool.submit(_source_batch, job, batch, mask))
                        if len(pending) >= 2 * threads:
                            yield pending.pop(0).result()
                    while pending:
                        yield pending.pop(0).result()
                finally:
                    for future in pending:
                        future.cancel()
    finally:
        close()
        for source in opened_here:
            source.close()


def overlaps_from_sources(
    source_a, source_b, numbers, *, frames_per_task=None, **options
) -> SourceOverlaps:
    """The tables of all ``numbers`` of two frame sources at once, on dask workers.

    :func:`iter_overlaps_from_sources` over batches of ``frames_per_task`` frames, laid end to
    end.

    Parameters
    ----------
    source_a, source_b, **options
        As for :func:`iter_overlaps_from_sources`.
    numbers : sequence of int
        The frame numbers to compare, in order (e.g. the first array of
        :func:`segconsist.io.pair_frames`).
    frames_per_task : int, optional
        Frame pairs per task. Default: enough for four tasks per worker, and at most 64.

    Returns
    -------
    SourceOverlaps
        Of all the frames: ready for :func:`segconsist.consistency_from_overlaps`.

    Raises
    ------
    As :func:`iter_overlaps_from_sources`; ValueError if ``frames_per_task`` < 1.

    Examples
    --------
    >>> result = overlaps_from_sources("gt/", "flow/", numbers, local=True)  # doctest: +SKIP
    >>> segconsist.consistency_from_overlaps(
    ...     result.frame_overlaps, frame_numbers=result.numbers, frame_shape=result.frame_shape,
    ...     border_touch=result.border_labels)  # doctest: +SKIP
    """
    numbers = [int(number) for number in numbers]
    if frames_per_task is None:
        workers = options.get("workers") or usable_cores()
        frames_per_task = max(1, min(64, math.ceil(len(numbers) / (4 * workers))))
    elif frames_per_task < 1:
        raise ValueError(f"frames_per_task must be at least 1, got {frames_per_task}")
    batches = [numbers[k : k + frames_per_task] for k in range(0, len(numbers), frames_per_task)]
    parts = list(iter_overlaps_from_sources(source_a, source_b, batches, **options))
    border = options.get("border", True)
    if not parts:
        empty, index, zero = np.zeros(0, np.int64), np.zeros(0, np.intp), np.zeros(1, np.int64)
        tables = FrameOverlaps(
            empty, empty, empty, index, index, zero, empty, empty, zero, empty, empty, zero
        )
        return SourceOverlaps([], tables, [] if border else None, None)
    border_labels = [labels for part in parts for labels in part.border_labels] if border else None
    return SourceOverlaps(
        numbers,
        FrameOverlaps.concatenate([part.frame_overlaps for part in parts]),
        border_labels,
        parts[0].frame_shape,
    )
