# Type stub of the compiled module; tests/test_stub.py checks it against the module.
#
# Shapes in the docstrings: one call counts T frames into P pairs, A labels of A and B labels
# of B in all. "labels" is the label dtype the call was made with (its `dtype` code).
from collections.abc import Sequence
from typing import TypeAlias

import numpy as np
import numpy.typing as npt

__version__: str
#: The most threads a call accepts (a ValueError above it); a call starts no more threads than
#: its work can use or than the cores this process may run on, on one pool that every call
#: (counting, decoding, the boundary measure) shares.
MAX_THREADS: int

#: A 1-d array of the call's label dtype (uint8 ... int64, as named by `dtype`).
Labels: TypeAlias = npt.NDArray[np.integer]
#: A 1-d array of counts, indices or offsets.
Int64s: TypeAlias = npt.NDArray[np.int64]

class FrameTables:
    """The contingency tables of every frame of one call, as flat 1-d arrays.

    Within a frame, pairs are sorted by (a, b) and labels ascending; frame after frame.
    Indices are global: they point into the concatenated labels of all frames.
    """

    pairs_a: Labels
    """(P,) labels: the A label of each pair."""
    pairs_b: Labels
    """(P,) labels: the B label of each pair."""
    intersections: Int64s
    """(P,) int64: the pixels of each pair."""
    index_a: Int64s
    """(P,) int64: the position of each pair's A label in labels_a."""
    index_b: Int64s
    """(P,) int64: the position of each pair's B label in labels_b."""
    pair_offsets: Int64s
    """(T + 1,) int64: frame t's pairs are pair_offsets[t]:pair_offsets[t + 1]."""
    labels_a: Labels
    """(A,) labels: each frame's sorted distinct labels of A."""
    areas_a: Int64s
    """(A,) int64: the pixels of each label of A."""
    label_offsets_a: Int64s
    """(T + 1,) int64: frame t's labels of A are label_offsets_a[t]:label_offsets_a[t + 1]."""
    labels_b: Labels
    """(B,) labels: each frame's sorted distinct labels of B."""
    areas_b: Int64s
    """(B,) int64: the pixels of each label of B."""
    label_offsets_b: Int64s
    """(T + 1,) int64: frame t's labels of B are label_offsets_b[t]:label_offsets_b[t + 1]."""
    strategies: tuple[str, ...] | None
    """T names of the strategy that counted each frame ("runs", "dense" or "sort"); None from
    the decoders, which do not record it."""

def contingency_frames(
    dtype: str,
    a: Sequence[np.ndarray],
    b: Sequence[np.ndarray],
    frames_per_item: Sequence[int],
    frame_len: int,
    masks: Sequence[np.ndarray] | None,
    ignore_a: Sequence[int],
    ignore_b: Sequence[int],
    threads: int,
    strategy: str = "auto",
) -> FrameTables:
    """The tables of every frame pair.

    `a` and `b` are lists of C-contiguous arrays of the label dtype named by `dtype` ("u8",
    "i16", ...); item i holds frames_per_item[i] frames of frame_len pixels. `masks` is None,
    one bool frame shared by all frames, or bool arrays laid out like `a`. `strategy` is
    "auto" (chosen per frame), "runs", "dense" or "sort"; a ValueError names any other.
    """

# The decoders (rust/py/decode.rs): ValueError for a file that cannot be read as labels,
# NotImplementedError for one the Python readers may still read.
def decode_frames(
    paths: Sequence[str],
    pages: Sequence[int | None],
    wheres: Sequence[str],
    threads: int,
    max_pixels: int = ...,
) -> np.ndarray: ...
def decode_count(
    paths_a: Sequence[str],
    pages_a: Sequence[int | None],
    wheres_a: Sequence[str],
    paths_b: Sequence[str],
    pages_b: Sequence[int | None],
    wheres_b: Sequence[str],
    ignore_a: Sequence[int],
    ignore_b: Sequence[int],
    mask: np.ndarray | None,
    threads: int,
    shape: tuple[int, int] | None = None,
    edge: Sequence[int] | None = None,
    max_pixels: int = ...,
) -> tuple[FrameTables, str, str, np.ndarray | None]: ...

DEFAULT_MAX_PIXELS: int

class TiffPages:
    def __init__(self, path: str, at: str, max_pixels: int = ...) -> None: ...
    def read(self, page: int, at: str) -> np.ndarray: ...

def boundary_counts(
    dtype: str,
    a: Sequence[np.ndarray],
    b: Sequence[np.ndarray],
    void: Sequence[np.ndarray] | None,
    height: int,
    width: int,
    pairs_a: Sequence[int],
    pairs_b: Sequence[int],
    rows: Sequence[tuple[int, int, int]],
    threads: int,
) -> np.ndarray: ...
def png_pair_counts(
    paths_a: Sequence[str],
    paths_b: Sequence[str],
    wheres_a: Sequence[str],
    wheres_b: Sequence[str],
    height: int,
    width: int,
    pairs_a: Sequence[int],
    pairs_b: Sequence[int],
    rows: Sequence[tuple[int, int, int]],
    threads: int,
    max_pixels: int = ...,
) -> tuple[np.ndarray, np.ndarray]: ...
def png_largest_labels(
    paths: Sequence[str],
    wheres: Sequence[str],
    skip: int,
    threads: int,
    max_pixels: int = ...,
) -> np.ndarray: ...
