"""Atomic file writes: every file the package writes goes to a temporary name and is renamed
into place, so an interruption never leaves a half-written file under its final name."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: Path, *, durable: bool = True) -> Iterator[Path]:
    """Yield a temporary name next to ``path`` (``name.tmp-<pid>``); rename it on success.

    A crashed or interrupted process leaves ``path`` with either the old or the new content,
    never a part of it. With ``durable`` the data is also flushed to disk before the rename, so
    that this holds after a power cut too (for the journal and the tables; figures, which are
    cheap to draw again, skip it). On an exception (Ctrl-C included) the temporary file is
    removed.
    """
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        try:
            yield tmp
            if durable:
                with open(tmp, "rb+") as handle:
                    os.fsync(handle.fileno())
            os.replace(tmp, path)
        except OSError as error:
            if error.filename is not None or error.errno is None:
                raise
            # a failed write (disk full) names no file: name the one being written
            raise OSError(error.errno, error.strerror, str(path)) from error
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes_atomically(path: Path, data: bytes, *, durable: bool = True) -> None:
    """Write ``data`` to ``path`` through :func:`atomic_path` (``durable`` as it takes it)."""
    with atomic_path(path, durable=durable) as tmp:
        tmp.write_bytes(data)
