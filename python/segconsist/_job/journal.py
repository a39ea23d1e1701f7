"""The resumable output folder of :func:`segconsist.compare`: manifest, lock and chunks.

The per-frame contingency tables are written in chunks of frames (one ``parts/part-NNNNNN.npz``
per chunk, written under a temporary name and renamed into place), and a journal
(``segconsist-run.json``, the folder's manifest) lists the finished chunks under a hash of
everything the tables depend on. An interruption leaves the finished chunks; the same comparison
run again resumes after them. Linking components over frames carries state from frame to frame:
each chunk also stores the linker's state after its last frame.

This room knows the folder's layout and the chunk format, and nothing of how tables are
computed; the job (:mod:`segconsist.harness`) decides what to do with them.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import hashlib
import json
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.arrays import join_labels, label_dtype
from .._shared.errors import ComparisonError
from .._shared.files import atomic_path, write_bytes_atomically
from ..tables import FrameOverlaps

MANIFEST = "segconsist-run.json"
LOCK = ".segconsist.lock"
PARTS = "parts"
SCHEMA = 1
TOOL = "segconsist compare"
#: What segconsist writes at the top of the folder (removed by a restart, never anything else).
OUTPUT_NAMES = ("table.parquet", "table.csv", "summary.csv", "review.csv", "report.html")


def now() -> str:
    """The time, as the manifest records it."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def few_numbers(numbers: np.ndarray, limit: int = 1000) -> dict[str, Any]:
    """A count and the first ``limit`` of some frame numbers, for the manifest."""
    return {"count": int(len(numbers)), "numbers": [int(n) for n in numbers[:limit]]}


def write_json(path: Path, value: Any) -> None:
    write_bytes_atomically(path, (json.dumps(value, indent=1, sort_keys=True) + "\n").encode())


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write one chunk's arrays to ``path`` (a temporary name; the caller renames it)."""
    with open(path, "wb") as handle:
        np.savez_compressed(handle, **arrays)


def chunks_of(numbers: np.ndarray, size: int) -> list[np.ndarray]:
    """The frame numbers cut into chunks of ``size`` frames (the last may be shorter)."""
    return [numbers[start : start + size] for start in range(0, len(numbers), size)]


# ----------------------------------------------------------------------------------------------
# Which input files a chunk read


def _file_identity(path: Path) -> str:
    """Names, sizes and modification times of a file, or of every file under a folder."""
    entries = [path]
    if path.is_dir():
        entries = sorted(entry for entry in path.rglob("*") if entry.is_file())
    lines = []
    for entry in entries:
        stat = entry.stat()
        lines.append(f"{entry}\0{stat.st_size}\0{stat.st_mtime_ns}")
    return "\n".join(lines)


def chunk_identities(source_a: Any, source_b: Any, chunks: Sequence[np.ndarray]) -> list[str]:
    """Per chunk, a digest of the files its frames come from.

    A stored chunk is used again only while this digest is unchanged, so that fixing or
    replacing an input file recomputes exactly the chunks that read it.
    """
    shared: dict[Path, str] = {}

    def identity(source, number: int) -> str:
        path = source.path(number)
        if path is None:
            return "in memory"
        if source.format == "folder":
            return _file_identity(path)
        if path not in shared:  # one file (or zarr folder) for every frame
            shared[path] = hashlib.sha256(_file_identity(path).encode()).hexdigest()
        return shared[path]

    digests = []
    for numbers in chunks:
        digest = hashlib.sha256()
        for number in numbers:
            number = int(number)
            digest.update(identity(source_a, number).encode())
            digest.update(identity(source_b, number).encode())
        digests.append(digest.hexdigest())
    return digests


# ----------------------------------------------------------------------------------------------
# The chunk format


_TABLE_FIELDS = (
    "labels_a",
    "areas_a",
    "touching",
    "labels_b",
    "areas_b",
    "pairs_a",
    "pairs_b",
    "intersections",
    "index_a",
    "index_b",
    "map_keys",
    "map_ids",
)


class ChunkTables:
    """The contingency tables of consecutive frames, gathered into one chunk's arrays.

    ``index_a``/``index_b`` point into the concatenated ``labels_a``/``labels_b``; the
    ``map_*`` arrays hold the link mapping of each frame (empty unless linking).
    """

    def __init__(self):
        self.numbers: list[int] = []
        self.columns: dict[str, list[np.ndarray]] = {name: [] for name in _TABLE_FIELDS}
        self.counts: dict[str, list[int]] = {"a": [], "b": [], "pairs": [], "map": []}
        self._base_a = 0
        self._base_b = 0

    def __len__(self) -> int:
        return len(self.numbers)

    def add(self, number: int, table, touching: np.ndarray, mapping) -> None:
        c = self.columns
        self.numbers.append(int(number))
        # Labels keep their own dtype: uint64 ids above 2**63 - 1 have no int64 form.
        c["labels_a"].append(np.asarray(table.labels_a))
        c["areas_a"].append(np.asarray(table.areas_a, dtype=np.int64))
        c["touching"].append(np.asarray(touching, dtype=bool))
        c["labels_b"].append(np.asarray(table.labels_b))
        c["areas_b"].append(np.asarray(table.areas_b, dtype=np.int64))
        c["pairs_a"].append(np.asarray(table.pairs_a))
        c["pairs_b"].append(np.asarray(table.pairs_b))
        c["intersections"].append(np.asarray(table.intersections, dtype=np.int64))
        c["index_a"].append(np.asarray(table.index_a, dtype=np.int64) + self._base_a)
        c["index_b"].append(np.asarray(table.index_b, dtype=np.int64) + self._base_b)
        if mapping is None:
            mapping = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        keys, ids = mapping
        c["map_keys"].append(np.asarray(keys))  # A's raw labels when linking labels
        c["map_ids"].append(np.asarray(ids, dtype=np.int64))
        self.counts["a"].append(len(table.labels_a))
        self.counts["b"].append(len(table.labels_b))
        self.counts["pairs"].append(len(table.intersections))
        self.counts["map"].append(len(keys))
        self._base_a += len(table.labels_a)
        self._base_b += len(table.labels_b)

    def arrays(self) -> dict[str, np.ndarray]:
        """The chunk as stored: frame numbers, the columns, and per-frame offsets."""
        out = {"numbers": np.array(self.numbers, dtype=np.int64)}
        for name, parts in self.columns.items():
            if name in _LABEL_FIELDS:
                continue
            empty = np.zeros(0, bool if name == "touching" else np.int64)
            out[name] = np.concatenate(parts) if parts else empty
        for name, dtype in _label_dtypes([self.columns]).items():
            out[name] = join_labels(self.columns[name], dtype)
        for name, counts in self.counts.items():
            out[f"offsets_{name}"] = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)])
        return out


def chunk_arrays(numbers: np.ndarray, tables: Any, touching: np.ndarray) -> dict[str, np.ndarray]:
    """A chunk's arrays as :meth:`ChunkTables.arrays` stores them (the same names, order and
    dtypes), from the FrameOverlaps of all its frames at once, without a link mapping."""
    whole = {name: getattr(tables, name) for name in _TABLE_FIELDS if hasattr(tables, name)}
    whole.update(touching=touching, map_keys=np.zeros(0, np.int64), map_ids=np.zeros(0, np.int64))
    out = {"numbers": np.asarray(numbers, dtype=np.int64)}
    for name in _TABLE_FIELDS:
        if name not in _LABEL_FIELDS:
            out[name] = np.asarray(whole[name], dtype=bool if name == "touching" else np.int64)
    for name, dtype in _label_dtypes([whole]).items():
        out[name] = join_labels([np.asarray(whole[name])], dtype)
    offsets = (tables.label_offsets_a, tables.label_offsets_b, tables.pair_offsets)
    for name, values in zip(("a", "b", "pairs"), offsets):
        out[f"offsets_{name}"] = np.asarray(values, dtype=np.int64)
    out["offsets_map"] = np.zeros(len(numbers) + 1, np.int64)
    return out


#: The columns that hold labels, by what they hold (the columns of one share a dtype).
_LABEL_SIDES = {
    "the object ids of A": ("labels_a", "pairs_a"),
    "the segment labels of B": ("labels_b", "pairs_b"),
    "the labels of A that were linked": ("map_keys",),
}
_LABEL_FIELDS = tuple(name for names in _LABEL_SIDES.values() for name in names)


def _label_dtypes(chunks: Sequence[dict[str, Any]]) -> dict[str, np.dtype]:
    """Per label column of some chunks (each column an array, or a list of the frames' arrays):
    one integer dtype per side that holds every label of that side exactly."""
    dtypes = {}
    for what, names in _LABEL_SIDES.items():
        parts = [
            part
            for chunk in chunks
            for name in names
            for part in (chunk[name] if isinstance(chunk[name], list) else [chunk[name]])
        ]
        dtypes.update(dict.fromkeys(names, label_dtype(parts, what)))
    return dtypes


@dataclass
class StoredTables:
    """The chunks of a comparison joined: what the analysis of the whole sequence reads."""

    numbers: np.ndarray  # frame numbers, in order
    frame_overlaps: FrameOverlaps
    touching: np.ndarray  # per entry of frame_overlaps.labels_a: the object touches the edge
    map_offsets: np.ndarray  # the link mapping of frame k is map_keys/map_ids[o[k]:o[k + 1]]
    map_keys: np.ndarray
    map_ids: np.ndarray

    @classmethod
    def from_chunks(cls, chunks: Sequence[dict[str, np.ndarray]]) -> StoredTables:
        """Join the arrays of consecutive chunks (at least one), as :meth:`ChunkTables.arrays`
        gives them."""
        dtypes = _label_dtypes(chunks)
        chunks = [
            {
                **chunk,
                **{name: chunk[name].astype(dtype, copy=False) for name, dtype in dtypes.items()},
            }
            for chunk in chunks
        ]
        overlaps = FrameOverlaps.concatenate(
            [
                FrameOverlaps(
                    chunk["pairs_a"],
                    chunk["pairs_b"],
                    chunk["intersections"],
                    chunk["index_a"].astype(np.intp),
                    chunk["index_b"].astype(np.intp),
                    chunk["offsets_pairs"],
                    chunk["labels_a"],
                    chunk["areas_a"],
                    chunk["offsets_a"],
                    chunk["labels_b"],
                    chunk["areas_b"],
                    chunk["offsets_b"],
                )
                for chunk in chunks
            ]
        )
        counts = [np.diff(chunk["offsets_map"]) for chunk in chunks]
        return cls(
            numbers=np.concatenate([chunk["numbers"] for chunk in chunks]),
            frame_overlaps=overlaps,
            touching=np.concatenate([chunk["touching"] for chunk in chunks]),
            map_offsets=np.concatenate([[0], np.cumsum(np.concatenate(counts), dtype=np.int64)]),
            map_keys=np.concatenate([chunk["map_keys"] for chunk in chunks]),
            map_ids=np.concatenate([chunk["map_ids"] for chunk in chunks]),
        )

    def mapping(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The link mapping (component keys, object ids) of the k-th frame."""
        start, stop = self.map_offsets[k], self.map_offsets[k + 1]
        return self.map_keys[start:stop], self.map_ids[start:stop]


# ----------------------------------------------------------------------------------------------
# The folder

#: The folder locks this process holds: lock file -> descriptor. A POSIX record lock belongs to
#: its process and is never inherited by fork, so a killed run's drawing workers cannot keep it;
#: but it does not keep two calls of one process apart, which this table does.
_HELD_LOCKS: dict[str, int] = {}


def _close_held_locks() -> None:
    # In a forked child: its copies of the descriptors (it holds no lock through them).
    for descriptor in _HELD_LOCKS.values():
        with contextlib.suppress(OSError):
            os.close(descriptor)
    _HELD_LOCKS.clear()


if hasattr(os, "register_at_fork"):  # not on Windows, which has no fork
    os.register_at_fork(after_in_child=_close_held_locks)


class OutputFolder:
    """DIR, its manifest (the journal of finished chunks) and the lock that keeps runs apart."""

    def __init__(self, path: Path):
        self.path = path
        self.manifest_path = path / MANIFEST
        self.parts = path / PARTS
        self.manifest: dict[str, Any] = {}
        self._lock = None
        #: Why the folder cannot be written (a read-only mount, no permission), if it cannot:
        #: a finished comparison is then read back without the lock, and nothing is written.
        self.read_only: str | None = None

    # -- claiming --------------------------------------------------------------------------

    def check(self, key: str, *, restart: bool, force: bool) -> str:
        """Decide what to do with DIR before touching it: "new", "resume" or "restart"."""
        path = self.path
        if path.exists() and not path.is_dir():
            raise ComparisonError(f"--out {path}: is a file, not a folder")
        if not path.exists():
            return "new"
        if not self.manifest_path.exists():
            foreign = [entry.name for entry in path.iterdir() if entry.name != LOCK]
            if foreign and not force:
                shown = ", ".join(sorted(foreign)[:3]) + (", ..." if len(foreign) > 3 else "")
                raise ComparisonError(
                    f"--out {path}: the folder holds files segconsist did not write ({shown}); "
                    "choose another folder, or pass --force to write next to them"
                )
            return "new"
        try:
            manifest = json.loads(self.manifest_path.read_text())
            if manifest.get("tool") != TOOL:
                raise ValueError("not written by segconsist compare")
        except (OSError, ValueError) as error:
            if restart:
                self.manifest = {}
                return "restart"
            raise ComparisonError(
                f"{self.manifest_path}: cannot read the manifest ({error}); pass --restart to "
                "replace the results in this folder"
            ) from None
        self.manifest = manifest
        if restart:
            return "restart"
        if manifest.get("key") != key:
            before = manifest.get("inputs", {})
            raise ComparisonError(
                f"--out {path}: holds the results of another comparison (A {before.get('a')}, "
                f"B {before.get('b')}, or other options or files); pass --restart to replace "
                "them, or choose another folder"
            )
        return "resume"

    def lock(self) -> None:
        """Take the folder's lock: an OS lock on ``.segconsist.lock`` held by this process only.

        It ends with the process however that ends (kill -9 included), and no forked child
        (the drawing workers) holds it.
        """
        name = os.path.realpath(self.path / LOCK)
        busy = ComparisonError(
            f"--out {self.path}: another segconsist run is writing to this folder"
        )
        if name in _HELD_LOCKS:
            raise busy
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: runs are kept apart in-process only
            fcntl = None
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
            descriptor = os.open(name, flags, 0o644)
        except OSError as error:
            if error.errno not in (errno.EROFS, errno.EACCES, errno.EPERM):
                raise
            # No one can take a lock where no one may write: what is there stays as it is.
            self.read_only = error.strerror or str(error)
            return
        if fcntl is not None:
            try:
                fcntl.lockf(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(descriptor)
                raise busy from None
        _HELD_LOCKS[name] = descriptor
        self._lock = (name, descriptor, os.getpid())

    def unlock(self) -> None:
        if self._lock is None:
            return
        name, descriptor, owner = self._lock
        self._lock = None
        if owner == os.getpid():  # in a forked child the descriptor was closed at the fork
            del _HELD_LOCKS[name]
            os.close(descriptor)

    def clear(self) -> None:
        """Remove what segconsist wrote here before (never anything else)."""
        listed = set(self.manifest.get("outputs", [])) | set(OUTPUT_NAMES)
        for chunk in self.manifest.get("chunks", {}).values():
            listed.add(chunk["file"])
        if self.parts.is_dir():
            listed.update(f"{PARTS}/{entry.name}" for entry in self.parts.glob("part-*.npz"))
        for name in sorted(listed):
            with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                (self.path / name).unlink()
        for folder in (self.parts, self.path / "figures", self.path / "crops"):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty: someone else's files stay
        with contextlib.suppress(FileNotFoundError):
            self.manifest_path.unlink()
        self.manifest = {}

    def remove_stale_temporaries(self) -> None:
        """Temporary files a crashed run left (``*.tmp-PID``); never under a final name."""
        for folder in (self.path, self.parts, self.path / "figures", self.path / "crops"):
            if folder.is_dir():
                for entry in folder.glob("*.tmp-*"):
                    with contextlib.suppress(OSError):
                        entry.unlink()

    # -- the journal -----------------------------------------------------------------------

    def start(
        self,
        key: str,
        described: dict[str, Any],
        *,
        command: str,
        numbers: np.ndarray,
        shape: tuple[int, int],
        only_a: np.ndarray,
        only_b: np.ndarray,
        n_chunks: int,
    ) -> int:
        """Write (or update) the manifest at the start of a run; returns the attempt number."""
        manifest = self.manifest
        if not manifest:
            manifest.update(
                tool=TOOL,
                key=key,
                created=now(),
                chunks={},
                complete=False,
                outputs=[],
                attempts=[],
            )
        manifest["inputs"] = described
        manifest["command"] = command
        manifest["n_frames"] = int(len(numbers))
        manifest["n_chunks"] = n_chunks
        manifest["frame_shape"] = list(shape)
        manifest["only_a"] = few_numbers(only_a)
        manifest["only_b"] = few_numbers(only_b)
        manifest["attempts"].append({"started": now(), "pid": os.getpid()})
        self.save()
        return len(manifest["attempts"])

    def save(self) -> None:
        write_json(self.manifest_path, self.manifest)

    def done_chunks(self, identities: Sequence[str], *, prefix: bool) -> dict[int, dict[str, Any]]:
        """Finished chunks whose part file is whole and whose input files are unchanged.

        With ``prefix`` (linking carries state from chunk to chunk) only the chunks before the
        first one that must be computed again count.
        """
        done = {}
        chunks = self.manifest.get("chunks", {})
        for index, identity in enumerate(identities):
            entry = chunks.get(str(index))
            part = None if entry is None else self.path / entry["file"]
            valid = (
                entry is not None
                and entry.get("inputs") == identity
                and part.is_file()
                and part.stat().st_size == entry["bytes"]
            )
            if valid:
                done[index] = entry
            elif prefix:
                break
        return done

    def write_chunk(
        self, index: int, arrays: dict[str, np.ndarray], attempt: int, identity: str
    ) -> None:
        self.parts.mkdir(exist_ok=True)
        name = f"{PARTS}/part-{index:06d}.npz"
        path = self.path / name
        with atomic_path(path) as tmp:
            save_arrays(tmp, arrays)
        numbers = arrays["numbers"]
        self.manifest["chunks"][str(index)] = {
            "file": name,
            "first": int(numbers[0]),
            "last": int(numbers[-1]),
            "frames": int(len(numbers)),
            "bytes": path.stat().st_size,
            "attempt": attempt,
            "written": now(),
            "inputs": identity,
        }
        self.save()

    def refuse_writing(self, what: str) -> None:
        """A ComparisonError if the folder cannot be written, saying what cannot be done."""
        if self.read_only is not None:
            raise ComparisonError(
                f"--out {self.path}: cannot {what} here, the folder cannot be written "
                f"({self.read_only}); a finished comparison can be read back from it, but "
                "this one needs new files: choose another --out, or copy the folder to a "
                "writable place and run there"
            )

    def read_chunk(self, index: int) -> dict[str, np.ndarray]:
        entry = self.manifest["chunks"][str(index)]
        path = self.path / entry["file"]
        if not zipfile.is_zipfile(path):
            # np.load would try it as a pickle and say so, which helps no one.
            raise ComparisonError(
                f"{path}: this stored chunk is damaged (it is not the .npz archive segconsist "
                "wrote); delete it and run the same command again to compute it anew, or pass "
                "--restart"
            )
        try:
            with np.load(path, allow_pickle=False) as archive:
                return {name: archive[name] for name in archive.files}
        except Exception as error:
            raise ComparisonError(
                f"{path}: cannot read this stored chunk ({error}); rerun with --restart"
            ) from None

    def load(self, n_chunks: int) -> StoredTables:
        """Every chunk's tables, joined."""
        return StoredTables.from_chunks([self.read_chunk(index) for index in range(n_chunks)])
