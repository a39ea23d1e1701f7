"""The comparison job at its edges: a read-only output folder, a full disk, a damaged part
file, frames from a generator (memory that does not grow with their number), and calibrate's
run lengths and messages."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")

import segconsist  # noqa: E402
from segconsist import ComparisonError  # noqa: E402
from segconsist._job.journal import MANIFEST  # noqa: E402


def moving_squares(n_frames=16, shape=(24, 32)):
    a = np.zeros((n_frames, *shape), np.uint16)
    b = np.zeros_like(a)
    for t in range(n_frames):
        a[t, 4:12, 2 + t : 10 + t] = 1
        a[t, 14:20, 20 - t // 2 : 28 - t // 2] = 2
        b[t, 4:12, 3 + t : 10 + t] = 7
        b[t, 13:20, 20 - t // 2 : 27 - t // 2] = 9
    return a, b


def run(out, a, b, **options):
    options.setdefault("progress", False)
    options.setdefault("figures", False)
    options.setdefault("chunk_frames", 4)
    return segconsist.compare(a, b, out, **options)


# -- 11. read-only folders, full disks ---------------------------------------------------------


def _read_only(monkeypatch, out):
    """Make writing under ``out`` fail as on a read-only mount (root ignores chmod)."""
    real_open = os.open

    def refusing_open(path, flags, *args, **kwargs):
        if str(path).startswith(str(out)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", refusing_open)


def test_a_finished_comparison_reads_back_from_a_read_only_folder(tmp_path, monkeypatch):
    a, b = moving_squares()
    out = tmp_path / "out"
    first = run(out, a, b)
    (out / ".segconsist.lock").unlink()
    before = {path: path.read_bytes() for path in out.rglob("*") if path.is_file()}
    _read_only(monkeypatch, out)
    again = run(out, a, b)
    pd.testing.assert_frame_equal(again.table, first.table)
    assert {path: path.read_bytes() for path in out.rglob("*") if path.is_file()} == before
    with pytest.raises(ComparisonError, match=r"cannot restart here, the folder cannot be written"):
        run(out, a, b, restart=True)
    with pytest.raises(ComparisonError, match=r"cannot finish this comparison \(3 of 4 chunks"):
        manifest = json.loads((out / MANIFEST).read_text())
        del manifest["chunks"]["3"]
        monkeypatch.undo()
        (out / MANIFEST).write_text(json.dumps(manifest))
        _read_only(monkeypatch, out)
        run(out, a, b)


@pytest.mark.slow
def test_disk_full_is_a_comparison_error_and_the_resume_is_identical(tmp_path, monkeypatch):
    from segconsist._job import journal as _journal

    a, b = moving_squares()
    whole = tmp_path / "whole"
    run(whole, a, b)
    save_arrays, written = _journal.save_arrays, []

    def full_after_two(path, arrays):
        if len(written) == 2:
            with open(path, "wb") as handle:
                handle.write(b"PK")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        save_arrays(path, arrays)
        written.append(path)

    monkeypatch.setattr(_journal, "save_arrays", full_after_two)
    out = tmp_path / "out"
    with pytest.raises(ComparisonError, match=r"part-000002\.npz: cannot write \(No space left"):
        run(out, a, b)
    manifest = json.loads((out / MANIFEST).read_text())  # still valid JSON
    assert sorted(manifest["chunks"]) == ["0", "1"]
    monkeypatch.undo()
    run(out, a, b)
    for name in ("parts/part-000000.npz", "parts/part-000003.npz", "table.parquet"):
        assert (out / name).read_bytes() == (whole / name).read_bytes()


def test_a_damaged_part_file_says_what_to_do(tmp_path):
    a, b = moving_squares()
    out = tmp_path / "out"
    run(out, a, b)
    part = out / "parts" / "part-000001.npz"
    part.write_bytes(b"\x93NUMPY garbage".ljust(part.stat().st_size, b"\0"))
    with pytest.raises(ComparisonError, match=r"part-000001\.npz: this stored chunk is damaged"):
        run(out, a, b)
    part.unlink()
    run(out, a, b)  # deleting it, as the message says, computes it anew


# -- 13. frames from an iterable ---------------------------------------------------------------


def test_lists_and_generators_give_the_stack_comparison(tmp_path):
    a, b = moving_squares()
    want = segconsist.compare(a, b, progress=False, report=False).table
    from_list = segconsist.compare(list(a), list(b), progress=False, report=False).table
    generated = segconsist.compare(iter(a), (frame for frame in b), progress=False, report=False)
    pd.testing.assert_frame_equal(from_list, want)
    pd.testing.assert_frame_equal(generated.table, want)
    with pytest.raises(ComparisonError, match=r"B: frame 2 of the iterable has shape \(3, 4\)"):
        segconsist.compare(a[:3], iter([b[0], b[1], b[2, :3, :4]]), report=False)
    with pytest.raises(ComparisonError, match=r"A: the iterable holds no frames"):
        segconsist.compare(iter([]), b, report=False)


def test_a_resumed_run_over_a_generator_follows_its_frames(tmp_path):
    a, b = moving_squares()
    out = tmp_path / "out"
    first = run(out, (f for f in a), b)
    again = run(out, (f for f in a), b)  # the same frames: resumed, nothing recomputed
    pd.testing.assert_frame_equal(again.table, first.table)
    changed = a.copy()
    changed[5] = 0
    with pytest.raises(ComparisonError, match=r"holds the results of another comparison"):
        run(out, (f for f in changed), b)


@pytest.mark.slow
def test_a_generator_of_3000_frames_keeps_memory_flat():
    script = textwrap.dedent(
        """
        import resource
        import numpy as np
        import segconsist

        def frames(seed):
            for t in range(3000):
                frame = np.zeros((256, 256), np.uint16)
                frame[40:120, (t % 100):(t % 100) + 60] = 1 + seed
                frame[150:220, 30:90] = 5
                yield frame

        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        c = segconsist.compare(frames(0), frames(1), report=False, progress=False, threads=2)
        assert len(c.frames) == 3000, len(c.frames)
        print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    # 3000 frames of 256x256 u16 a side are 786 MB together; the run must not hold them.
    assert int(done.stdout) < 300 * 1024  # KiB


# -- 9, 10. calibrate --------------------------------------------------------------------------


def _brute_stretch(values, m):
    """s_m by its definition on one run: the best window of m holding each row."""
    n = len(values)
    values = np.where(np.isnan(values), -np.inf, values)
    out = np.full(n, -np.inf)
    for start in range(n - m + 1):
        low = values[start : start + m].min()
        out[start : start + m] = np.maximum(out[start : start + m], low)
    return out


@pytest.mark.parametrize("m", [1, 2, 3, 7, 40])
def test_stretch_consistency_is_linear_and_exact(m):
    from segconsist.calibration import stretch_consistency

    rng = np.random.default_rng(m)
    lengths = [1, 5, 12, 40, 3, 41]
    objects = np.repeat(np.arange(len(lengths)), lengths)
    positions = np.concatenate([np.arange(n) + 3 * k for k, n in enumerate(lengths)])
    values = rng.random(objects.size)
    values[[4, 30]] = np.nan
    got = stretch_consistency(values, objects, positions, m)
    start = 0
    for n in lengths:
        np.testing.assert_array_equal(
            got[start : start + n], _brute_stretch(values[start : start + n], m)
        )
        start += n


def test_calibrate_with_huge_min_frames_and_an_all_nan_column():
    from segconsist.calibration import stretch_consistency

    n = 30
    values = np.linspace(0, 1, n)
    objects, positions = np.zeros(n, np.int64), np.arange(n)
    assert np.isneginf(stretch_consistency(values, objects, positions, 10**7)).all()
    a = np.zeros((n, 10, 12), np.int32)
    a[:, 0:4, 0:4] = 1
    b = np.zeros_like(a)
    b[::2, 0:4, 0:4] = 5
    c = segconsist.consistency(a, b)
    c.table["consistency_k2"] = np.nan
    cal = segconsist.calibrate(c, a, a=a, min_frames=(1, 10**7), columns=["consistency_k2"])
    assert cal.n_scored == n
    truth = np.zeros((n, 10, 13), np.int32)
    with pytest.raises(ValueError, match=r"A against its truth \(truth=\).*truth has shape"):
        segconsist.calibrate(c, truth, a=a)
