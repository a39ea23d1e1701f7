"""A clear error, before the allocation, for outputs the originals index by label value."""

from __future__ import annotations

import os


def _physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return None


def check_by_id(n_entries: int, itemsize: int, what: str, way_out: str) -> None:
    """Raise ValueError if `n_entries` entries of `itemsize` bytes, one per label id,
    would take more than half of this machine's memory (or more than 2**48 bytes)."""
    need = int(n_entries) * int(itemsize)
    limit = _physical_memory()
    limit = 1 << 48 if limit is None else min(limit // 2, 1 << 48)
    if need > limit:
        raise ValueError(
            f"{what} has one entry per label id up to the largest ({n_entries - 1:,}): "
            f"{need / 2**30:,.1f} GiB, more than this machine can hold. {way_out}"
        )
