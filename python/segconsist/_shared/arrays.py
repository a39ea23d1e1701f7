"""Array plumbing shared by several rooms: what counts as a stack of frames, pandas imported on
demand, one integer dtype for label columns gathered from frames of different dtypes, and a
few labels looked up in a frame."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

_INT64_MAX = np.iinfo(np.int64).max


def is_stack(x) -> bool:
    """Array-like and sliceable (ndarray, zarr, HDF5, dask), not a list of frames."""
    return (
        not isinstance(x, (list, tuple))
        and hasattr(x, "shape")
        and hasattr(x, "dtype")
        and hasattr(x, "__getitem__")
    )


def need_pandas(reason: str):
    """The pandas module, or an ImportError saying ``reason`` (what needs pandas) and how to
    install it."""
    try:
        import pandas
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(f"{reason}: pip install 'segconsist[pandas]'") from error
    return pandas


def label_dtype(parts: Sequence[np.ndarray], what: str) -> np.dtype:
    """One integer dtype that holds every label of ``parts`` exactly (int64 when there are none).

    numpy promotes uint64 with a signed type to float64, which rounds ids above 2**53; here the
    values decide instead, and a ValueError naming ``what`` says when no integer dtype holds
    them all.
    """
    dtypes = {np.dtype(np.uint8) if p.dtype == np.bool_ else p.dtype for p in parts}
    if not dtypes:
        return np.dtype(np.int64)
    common = np.result_type(*dtypes)
    if common.kind in "iu":
        return common
    if any(dtype.kind not in "iu" for dtype in dtypes):
        shown = ", ".join(sorted(str(dtype) for dtype in dtypes))
        raise TypeError(f"{what}: labels must be integers, got dtypes {shown}")
    unsigned = [p for p in parts if p.dtype.kind == "u" and p.size]
    signed = [p for p in parts if p.dtype.kind == "i" and p.size]
    if all(p.min() >= 0 for p in signed):
        return np.dtype(np.uint64)
    if all(p.max() <= _INT64_MAX for p in unsigned):
        return np.dtype(np.int64)
    raise ValueError(
        f"{what}: some frames have negative labels and others labels above 2**63 - 1, so no "
        "integer dtype holds them all; give every frame one label dtype"
    )


def join_labels(parts: Sequence[np.ndarray], dtype: np.dtype) -> np.ndarray:
    """``parts`` end to end in ``dtype`` (from :func:`label_dtype`, so no value changes)."""
    if not parts:
        return np.zeros(0, dtype)
    return np.concatenate([np.asarray(part).astype(dtype, copy=False) for part in parts])


def held_labels(values: np.ndarray, labels: Iterable[int]) -> list[int]:
    """The ``labels`` an integer array like ``values`` can hold (all of them for other dtypes):
    a label out of the dtype's range would wrap into it when cast."""
    kind = np.iinfo(values.dtype) if values.dtype.kind in "iu" else None
    return [int(v) for v in labels if kind is None or kind.min <= v <= kind.max]


def is_any(values: np.ndarray, labels: Sequence[int]) -> np.ndarray:
    """Where ``values`` holds one of ``labels`` (see :func:`held_labels`; cast to its dtype).

    ``np.isin``, but a few integer labels are compared one at a time: several times faster
    than isin's sort on a frame."""
    if len(labels) > 4 or values.dtype.kind not in "iu":
        return np.isin(values, np.array(labels, dtype=values.dtype))
    found = np.zeros(values.shape, dtype=bool)
    for label in labels:
        found |= values == values.dtype.type(label)
    return found
