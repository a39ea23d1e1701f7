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
