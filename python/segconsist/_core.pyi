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
