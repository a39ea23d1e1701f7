"""Computing the per-frame tables of a comparison, chunk by chunk.

:func:`score_chunks` turns each chunk of paired frames into the arrays the journal stores
(:class:`segconsist._job.journal.ChunkTables`): A's objects (:class:`Scorer`), the contingency
table of every pair, and which objects touch the edge of the view. Folders and TIFF files
are read through the Rust decoder a chunk at a time (:class:`ChunkReader`); plain labels are
then decoded and counted in one call per chunk, without a Python object per frame. Other
sources, and ``decoder="pillow"``, are read pair by pair by :func:`segconsist.io.read_pairs`.
The same chunks can run as dask tasks instead (``dask=True`` or a scheduler).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._analysis.edges import edge_coordinates
from .._frames.decoding import count_items, read_ahead, rust_decode
from .._frames.distributed import iter_overlaps_from_sources
from .._shared.errors import FrameReadError
from .._shared.threads import usable_cores
from ..io import read_pairs
from ..tables import overlap
from .inputs import Inputs, side_options
from .journal import ChunkTables, chunk_arrays
from .parameters import objects_of_a
from .settings import Settings, need_dask

#: The dask tasks leave this label out of A's edge labels: no frame holds it (it lies outside
#: every integer dtype), so the edge labels, and what touches the edge, are the local path's.
_NO_LABEL = 2**64


class Scorer:
    """The per-frame work: objects of A, the contingency table, which objects touch the edge."""

    def __init__(self, settings: Settings, inputs: Inputs):
        self.objects = objects_of_a(settings)
        self.mask = inputs.mask
        self.ignore_b = list(settings.ignore_b)
        # The edge of the view is the same in every frame: find its pixels once.
        self.edge = edge_coordinates(inputs.shape, inputs.mask)

    def __call__(self, number: int, raw_a: np.ndarray, frame_b: np.ndarray, tables: ChunkTables):
        objects, mapping = self.objects(raw_a)
        table = overlap(
            objects,
            frame_b,
            ignore_a=self.objects.ignore_labels,
            ignore_b=self.ignore_b,
            mask=self.mask,
            threads=1,
        )
        on_edge = np.unique(objects[self.edge])
        touching = np.isin(np.asarray(table.labels_a), on_edge)
        tables.add(number, table, touching, mapping)


def workers(threads: int | None) -> int:
    """The threads of a comparison: as given, or every usable core."""
    return usable_cores() if threads is None else threads


def score_chunks(
    settings: Settings,
    inputs: Inputs,
    chunks: Sequence[np.ndarray],
    todo: Sequence[int],
    bar,
    finished: Callable[[int, dict[str, np.ndarray]], None],
    restore: Callable[[int], dict[str, np.ndarray]] | None = None,
) -> None:
    """Score the frames of the chunks in ``todo`` (in order) and hand each chunk's arrays to
    ``finished(index, arrays)`` as it ends. ``restore(index)`` gives a stored chunk, from whose
    state the linker continues when the chunk before ``index`` was not computed here."""
    if settings.dask or settings.scheduler is not None:
        _score_on_dask(settings, inputs, chunks, todo, bar, finished)
        return
    scorer = Scorer(settings, inputs)
    threads = workers(settings.threads)
    files = ChunkReader.of(inputs, scorer, threads)
    if files is None:
        parts = _pair_by_pair(inputs, chunks, todo, threads)
    else:
        parts = files.parts(chunks, todo)
    with contextlib.closing(parts):
        computed = None  # the chunk scored last: the linker continues from it
        for index in todo:
            if scorer.objects.linker is not None and index > 0 and computed != index - 1:
                scorer.objects.restore(restore(index - 1))
            tables, arrays = ChunkTables(), None
            numbers = chunks[index]
            while len(tables) < len(numbers) and arrays is None:
                part = next(parts)
                if isinstance(part, dict):  # the chunk's tables, counted in Rust
                    arrays = part
                    bar.update(len(numbers))
                    continue
                for number, frame_a, frame_b in part:
                    if number != numbers[len(tables)]:  # read in the order asked
                        raise RuntimeError(
                            f"read frame {number} where {numbers[len(tables)]} was expected"
                        )
                    scorer(int(number), frame_a, frame_b, tables)
                    bar.update(1)
            if arrays is None:
                arrays = tables.arrays()
                arrays.update(scorer.objects.state())
            finished(index, arrays)
            computed = index


def _pair_by_pair(inputs: Inputs, chunks, todo, threads: int) -> Iterator[Any]:
    """The frames of the chunks as the sources read them, pair by pair (one part per pair)."""
    wanted = np.concatenate([chunks[index] for index in todo])
    # a deep read-ahead, so that decoding goes on while a chunk is written
    pairs = read_pairs(
        inputs.source_a, inputs.source_b, wanted, threads=threads, window=16 * threads
    )
    with contextlib.closing(pairs):
        for pair in pairs:
            yield [pair]


class ChunkReader:
    """Frames in PNG or TIFF files (both sides), read through the Rust decoder by the chunk.

    Plain labels: each chunk is decoded and counted in one call, edge labels included, and
    only its tables come back (no frame reaches Python). Objects made from A (components,
    linking): frames are decoded in Rust into stacks of at most :attr:`piece` frames, which
    the Scorer then scores one by one. Where the Rust decoder fails (a file only Pillow or
    tifffile reads, a broken file, a frame of another shape) :meth:`load` gives None and the
    frames are read one by one as before, which raises the error of the first bad frame.
    """

    def __init__(self, inputs: Inputs, scorer: Scorer, threads: int):
        self.inputs, self.scorer, self.threads = inputs, scorer, threads
        self.fused = scorer.objects.mode == "labels"
        self.piece = max(16, 8 * threads)
        self.edge = np.ravel_multi_index(scorer.edge, inputs.shape)

    @classmethod
    def of(cls, inputs: Inputs, scorer: Scorer, threads: int) -> ChunkReader | None:
        """A reader when the Rust decoder reads both sides' files, else None."""
        first = inputs.numbers[:1]
        sources = (inputs.source_a, inputs.source_b)
        if any(source.decode_items(first) is None for source in sources):
            return None
        return cls(inputs, scorer, threads)

    def parts(self, chunks: Sequence[np.ndarray], todo: Sequence[int]) -> Iterator[Any]:
        """The chunks in order, in parts: a chunk's arrays, or runs of (number, A, B) frames.

        The next part is decoded (in Rust, on :attr:`threads` threads) while the caller scores
        and writes this one.
        """
        pieces = [piece for index in todo for piece in self._pieces(chunks[index])]
        loaded = read_ahead(self.load, pieces, window=2, name="segconsist-load")
        with contextlib.closing(loaded):
            for piece, got in zip(pieces, loaded):
                if got is None:  # a file that only Pillow or tifffile reads, or a broken one
                    pairs = read_pairs(
                        self.inputs.source_a, self.inputs.source_b, piece, threads=self.threads
                    )
                    with contextlib.closing(pairs):
                        yield pairs
                elif isinstance(got, dict):
                    yield got
                else:
                    yield zip(piece, *got)

    def _pieces(self, numbers: np.ndarray) -> list[np.ndarray]:
        """The runs of frames that :meth:`load` takes: the chunk, or stacks of bounded size."""
        if self.fused:
            return [numbers]
        return [numbers[k : k + self.piece] for k in range(0, len(numbers), self.piece)]

    def load(self, numbers: np.ndarray):
        """The chunk's arrays (plain labels) or the frames as two stacks; None to fall back."""

        inputs, scorer = self.inputs, self.scorer
        items_a = inputs.source_a.decode_items(numbers)
        items_b = inputs.source_b.decode_items(numbers)
        try:
            if self.fused:
                tables, touching = count_items(
                    items_a,
                    items_b,
                    ignore_a=scorer.objects.ignore_labels,
                    ignore_b=scorer.ignore_b,
                    mask=scorer.mask,
                    threads=self.threads,
                    shape=inputs.shape,
                    edge=self.edge,
                    max_pixels=inputs.source_a.max_pixels,
                )
                return chunk_arrays(numbers, tables, touching)
            stacks = [
                rust_decode(items, self.threads, source.decoder, source.max_pixels)
                for items, source in ((items_a, inputs.source_a), (items_b, inputs.source_b))
            ]
        except (FrameReadError, NotImplementedError):
            return None
        if any(stack is None or stack.shape[1:] != tuple(inputs.shape) for stack in stacks):
            return None
        return stacks


def _score_on_dask(settings, inputs, chunks, todo, bar, finished) -> None:
    """The chunks in todo as dask.distributed tasks (one per chunk), handed on as they arrive."""
    flag = "--dask" if settings.dask else "--scheduler"
    need_dask(flag)
    objects = objects_of_a(settings)
    # The workers open the sources themselves, from absolute paths and the same keywords;
    # `frames` needs no selection there, the chunks name the frames.
    parts = iter_overlaps_from_sources(
        str(Path(settings.a).resolve()),
        str(Path(settings.b).resolve()),
        [chunks[index] for index in todo],
        open_a=_opened_as(
            inputs.source_a, side_options(settings, "a", shape=tuple(inputs.source_b.shape))
        ),
        open_b=_opened_as(inputs.source_b, side_options(settings, "b")),
        ignore_a=objects.ignore_labels,
        ignore_b=list(settings.ignore_b),
        mask=inputs.mask,
        background_a=_NO_LABEL,
        objects_a=None if settings.mode == "labels" else objects.objects,
        scheduler=settings.scheduler,
        local=settings.dask,
        workers=settings.threads,
    )
    with contextlib.closing(parts):
        for index, part in zip(todo, parts):
            expected = [int(number) for number in chunks[index]]
            if list(part.numbers) != expected:
                raise RuntimeError(f"dask returned frames {part.numbers[:3]}... for chunk {index}")
            tables = ChunkTables()
            for t, number in enumerate(part.numbers):
                table = part.frame_overlaps[t]
                touching = np.isin(np.asarray(table.labels_a), part.border_labels[t])
                tables.add(number, table, touching, None)
                bar.update(1)
            finished(index, tables.arrays())


def _opened_as(source, options: dict[str, Any]) -> dict[str, Any]:
    """The keywords that open ``source`` again on a worker, its decoder included."""
    if source.decoder is None:
        return options
    return dict(options, decoder=source.decoder, max_pixels=source.max_pixels)
