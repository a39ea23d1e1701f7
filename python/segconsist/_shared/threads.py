"""The thread policy: how many cores this process may use, and what a ``threads=`` argument
means (None is every usable core; otherwise 1 to ``_core.MAX_THREADS``, the bound of every
parallel call of the core)."""

from __future__ import annotations

import numbers
import os

import numpy as np

from .. import _core


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity where the OS reports one."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def resolve_threads(threads) -> int:
    """The number of threads a ``threads=`` argument asks for: None is every usable core, else
    an integer from 1 to ``_core.MAX_THREADS`` (the bound of every parallel call of the core:
    counting, decoding, the boundary measure)."""
    if threads is None:
        return usable_cores()
    if isinstance(threads, bool) or not isinstance(threads, (numbers.Integral, np.integer)):
        raise TypeError(f"threads={threads!r}: threads must be an integer or None")
    if not 1 <= threads <= _core.MAX_THREADS:
        raise ValueError(f"threads={threads}: threads must be between 1 and {_core.MAX_THREADS}")
    return int(threads)
