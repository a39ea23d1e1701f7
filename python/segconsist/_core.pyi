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
