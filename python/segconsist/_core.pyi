# Type stub of the compiled module; tests/test_stub.py checks it against the module.
from collections.abc import Sequence

import numpy as np

__version__: str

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
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
]: ...

# The decoders (rust/py_decode.rs): ValueError for a file that cannot be read as labels,
# NotImplementedError for one the Python readers may still read.
def decode_frames(
    paths: Sequence[str],
    pages: Sequence[int | None],
    wheres: Sequence[str],
    threads: int,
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
) -> tuple[tuple[np.ndarray, ...], str, str, np.ndarray | None]: ...

class TiffPages:
    def __init__(self, path: str, at: str) -> None: ...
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
