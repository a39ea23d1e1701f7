"""Data and checks shared by the tests of the job (test_harness.py) and of the command
(test_cli.py): a small synthetic traffic scene written in every input format."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tifffile
from PIL import Image

from segconsist._job.journal import MANIFEST

SHAPE = (24, 32)
#: Keeps the report quick to draw.
FAST = dict(review_crops=2, crops_per_stretch=1)


def traffic(n_frames=12, shape=SHAPE, seed=0):
    """A: three boxes with persistent ids moving right; B: a stationary segment 1, a segment
    per box that spills past it (split in two in some frames), unsegmented 0 at the border."""
    rng = np.random.default_rng(seed)
    height, width = shape
    a = np.zeros((n_frames,) + shape, np.uint16)
    b = np.ones((n_frames,) + shape, np.uint16)
    b[:, :2], b[:, -2:], b[:, :, :2], b[:, :, -2:] = 0, 0, 0, 0
    for t in range(n_frames):
        for k, (top, size, speed) in enumerate(((3, 6, 1), (12, 5, 2), (17, 4, 0))):
            left = (2 + speed * t + 7 * k) % (width - size - 2)
            a[t, top : top + size, left : left + size] = k + 1
            grow = int(rng.integers(0, 3))
            label = 10 + 3 * k + int(rng.integers(0, 2))
            columns = slice(max(0, left - grow), left + size + grow)
            b[t, max(0, top - grow) : top + size + grow, columns] = label
            if rng.random() < 0.4:  # over-segmentation: the lower half is another segment
                b[t, top + size // 2 : top + size + grow, columns] = label + 1
        b[t, 2:4, 2:6] = 0  # a patch without texture
    return a, b


def write_folder(folder: Path, stack: np.ndarray, kind: str, *, first: int = 0, prefix="f"):
    folder.mkdir(parents=True, exist_ok=True)
    for k, frame in enumerate(stack):
        number = first + k
        if kind == "png8":
            Image.fromarray(frame.astype(np.uint8)).save(folder / f"{prefix}{number:06d}.png")
        elif kind == "png16":
            Image.fromarray(frame.astype(np.uint16)).save(folder / f"{prefix}{number:06d}.png")
        elif kind == "palette":
            image = Image.frombytes("P", frame.shape[::-1], frame.astype(np.uint8).tobytes())
            image.putpalette([value for i in range(256) for value in (i, 255 - i, (7 * i) % 256)])
            image.save(folder / f"{prefix}{number:06d}.png")
        elif kind == "tiff":
            tifffile.imwrite(folder / f"{prefix}{number:06d}.tif", frame)
        else:
            raise ValueError(kind)
    return folder


def write_source(path: Path, stack: np.ndarray, kind: str) -> str:
    """Write a stack in one of the formats; returns the argument naming it."""
    if kind in ("png8", "png16", "palette", "tiff"):
        return str(write_folder(path, stack, kind))
    if kind == "multitiff":
        tifffile.imwrite(str(path) + ".tif", stack)
        return str(path) + ".tif"
    if kind == "npy":
        np.save(str(path) + ".npy", stack)
        return str(path) + ".npy"
    if kind == "npz":
        np.savez(str(path) + ".npz", labels=stack)
        return str(path) + ".npz"
    if kind == "zarr":
        zarr = pytest.importorskip("zarr")
        array = zarr.open(
            str(path) + ".zarr",
            mode="w",
            shape=stack.shape,
            chunks=(1,) + stack.shape[1:],
            dtype=stack.dtype,
        )
        array[:] = stack
        return str(path) + ".zarr"
    raise ValueError(kind)


def read_table(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "table.parquet")


def manifest(out: Path) -> dict:
    return json.loads((out / MANIFEST).read_text())


def temporaries(out: Path):
    return sorted(str(p.relative_to(out)) for p in out.rglob("*.tmp-*"))


def assert_matches_reference(table: pd.DataFrame, reference: pd.DataFrame) -> None:
    """The job's per-frame table holds segconsist.consistency's columns with equal values."""
    assert len(table) == len(reference)
    for column in reference.columns:
        got = table[column].reset_index(drop=True)
        want = reference[column].reset_index(drop=True)
        if column == "best_segment":
            assert got.isna().tolist() == want.isna().tolist()
            got = got.astype("Int64").fillna(-1).astype(np.int64)
            want = want.astype("Int64").fillna(-1).astype(np.int64)
        if want.dtype.kind == "f":
            np.testing.assert_allclose(
                got.to_numpy(np.float64),
                want.to_numpy(np.float64),
                rtol=0,
                atol=1e-12,
                err_msg=column,
            )
        else:
            got, want = got.to_numpy().astype(np.int64), want.to_numpy().astype(np.int64)
            assert got.tolist() == want.tolist(), column


def outputs_equal(first: Path, second: Path) -> None:
    """Two runs wrote the same results (the report and figures differ only in timestamps)."""
    pd.testing.assert_frame_equal(read_table(first), read_table(second))
    for name in ("table.csv", "summary.csv", "review.csv"):
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    assert sorted(p.name for p in (first / "figures").iterdir()) == sorted(
        p.name for p in (second / "figures").iterdir()
    )
