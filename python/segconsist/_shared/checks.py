"""Argument checks shared by the analysis and the dask layers: one message per mistake."""

from __future__ import annotations

import numbers

import numpy as np


def check_label(value, name):
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if not isinstance(value, (numbers.Integral, np.integer)):
        raise TypeError(f"{name} must be an integer label, got {type(value).__name__} {value!r}")
    return int(value)


def check_threshold(threshold):
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(threshold, numbers.Real):
        raise TypeError(f"threshold must be a real number, got {threshold!r}")
    if not np.isfinite(threshold):
        raise ValueError(f"threshold must be finite, got {threshold!r}")
    return float(threshold)


def check_count(value, name, minimum=1):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def check_nonnegative(value, name):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and non-negative, got {value!r}")
    return float(value)


def check_ignore(values, name: str) -> tuple:
    if isinstance(values, (numbers.Integral, np.integer, bool, np.bool_)):
        values = (values,)
    try:
        values = tuple(values)
    except TypeError:
        raise TypeError(
            f"{name} must be an integer or an iterable of integers, got {values!r}"
        ) from None
    for value in values:
        if not isinstance(value, (numbers.Integral, np.integer, bool, np.bool_)):
            raise TypeError(f"{name} must hold integer labels, got {value!r}")
    return tuple(int(value) for value in values)


_INT64 = np.iinfo(np.int64)


def check_frame_numbers(frame_numbers, n_frames):
    """One int64 frame number per frame (``0..T-1`` by default)."""
    if frame_numbers is None:
        return np.arange(n_frames, dtype=np.int64)
    numbers_ = np.asarray(frame_numbers)
    if numbers_.ndim != 1 or numbers_.shape[0] != n_frames:
        raise ValueError(
            f"frame_numbers must be one number per frame: got shape {numbers_.shape}, "
            f"expected ({n_frames},)"
        )
    if numbers_.dtype.kind in "fO" and not isinstance(frame_numbers, np.ndarray):
        # Python ints beyond int64 become float64 or object arrays: check them as ints
        items = list(frame_numbers)
        if all(isinstance(n, (numbers.Integral, np.integer)) for n in items):
            numbers_ = np.array([_int64_frame(int(n)) for n in items], np.int64)
    if numbers_.size and not np.issubdtype(numbers_.dtype, np.integer):
        raise TypeError(f"frame_numbers must be integers, got dtype {numbers_.dtype}")
    if numbers_.dtype == np.uint64 and numbers_.size:
        _int64_frame(int(numbers_.max()))
    return numbers_.astype(np.int64)


def _int64_frame(number: int) -> int:
    if not _INT64.min <= number <= _INT64.max:
        raise ValueError(
            f"frame_numbers must fit in int64 (the table's frame column): got {number}"
        )
    return number
