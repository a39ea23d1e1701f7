"""Defects found by trying segconsist as an adversarial user would (issue 10): each test here
failed before its fix. Huge label ids, readers that refill one buffer, a killed run's drawing
workers, the size of the drawing pool, huge windows, and the messages of bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")
pytest.importorskip("tqdm")
tifffile = pytest.importorskip("tifffile")

import segconsist  # noqa: E402
from jobdata import outputs_equal, traffic, write_folder  # noqa: E402
from segconsist import cli, report  # noqa: E402
from segconsist._shared.threads import usable_cores  # noqa: E402

FAULTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "faults.py")

# ----------------------------------------------------------------------------------------------
# uint64 labels of 2**63 and more keep their ids in every table


BIG = 2**63 + 1


def _big_label_folders(tmp_path):
    a_folder, b_folder = tmp_path / "a", tmp_path / "b"
    a_folder.mkdir()
    b_folder.mkdir()
    for t in range(3):
        a = np.zeros((8, 8), np.uint64)
        a[2:5, 2 + t : 5 + t] = BIG
        b = np.zeros((8, 8), np.uint64)
        b[2:6, 2:7] = 1
        tifffile.imwrite(a_folder / f"f{t:03d}.tif", a)
        tifffile.imwrite(b_folder / f"f{t:03d}.tif", b)
    return a_folder, b_folder


def _assert_big_ids(out):
    table = pd.read_parquet(out / "table.parquet")
    assert table["object"].dtype == np.uint64
    assert table["object"].tolist() == [BIG] * 3
    assert table["frame"].tolist() == [0, 1, 2]
    assert table["best_segment"].tolist() == [1] * 3
    for name, column in (("table.csv", "object"), ("review.csv", "object")):
        text = pd.read_csv(out / name, dtype=str)[column]
        assert set(text) == {str(BIG)}, name
    summary = pd.read_csv(out / "summary.csv", dtype=str)
    assert str(BIG) in summary["object"].tolist()


@pytest.mark.slow
def test_uint64_labels_beyond_int64_keep_their_ids(tmp_path):
    a_folder, b_folder = _big_label_folders(tmp_path)
    stack_a = np.stack([tifffile.imread(a_folder / f"f{t:03d}.tif") for t in range(3)])
    stack_b = np.stack([tifffile.imread(b_folder / f"f{t:03d}.tif") for t in range(3)])
    in_memory = segconsist.compare(stack_a, stack_b, progress=False)
    assert in_memory.table["object"].dtype == np.uint64
    assert in_memory.table["object"].tolist() == [BIG] * 3

    api = segconsist.compare(a_folder, b_folder, out=tmp_path / "api", progress=False)
    assert api.table["object"].tolist() == [BIG] * 3
    _assert_big_ids(tmp_path / "api")
    crops = sorted(p.name for p in (tmp_path / "api" / "crops").iterdir())
    assert crops and all(f"object-{BIG:06d}_" in name for name in crops)

    for extra in ([], ["--review-crops", "0"]):
        out = tmp_path / f"cli{len(extra)}"
        args = ["compare", str(a_folder), str(b_folder), "--out", str(out), "--quiet"]
        assert cli.main(args + extra) == 0
        _assert_big_ids(out)


@pytest.mark.slow
def test_linking_uint64_labels_beyond_int64_replays_them_for_the_crops(tmp_path):
    a_folder, b_folder = _big_label_folders(tmp_path)
    out = tmp_path / "out"
    args = ["compare", str(a_folder), str(b_folder), "--out", str(out), "--quiet", "--link"]
    assert cli.main(args) == 0
    table = pd.read_parquet(out / "table.parquet")
    assert table["object"].tolist() == [1, 1, 1]
    review = pd.read_csv(out / "review.csv")
    assert review["crop_frames"].notna().all()
    assert sorted(p.name for p in (out / "crops").iterdir())


def test_frames_of_mixed_label_dtypes_join_exactly_or_say_why_not():
    from segconsist._job.journal import ChunkTables

    def tables_of(*frames):
        tables = ChunkTables()
        for number, frame in enumerate(frames):
            table = segconsist.overlap(frame, np.zeros_like(frame))
            tables.add(number, table, np.zeros(len(table.labels_a), bool), None)
        return tables.arrays()

    small = np.array([[1, 2]], np.int16)
    big = np.array([[BIG, 0]], np.uint64)
    joined = tables_of(small, big)
    assert joined["labels_a"].dtype == np.uint64
    assert joined["labels_a"].tolist() == [1, 2, 0, BIG]
    with pytest.raises(ValueError, match="object ids of A.*no integer dtype holds them all"):
        tables_of(np.array([[-1, 2]], np.int16), big)


# ----------------------------------------------------------------------------------------------
# Readers that refill one buffer: consistency() keeps no reference to a frame or a mask


def _refilling(frames):
    """A reader that hands out one buffer, refilled for every frame (as video decoders do)."""
    buffer = np.empty_like(frames[0])
    for frame in frames:
        buffer[...] = frame
        yield buffer


def _scene(seed=0, n_frames=6, shape=(9, 11)):
    """Objects of 2x2 pixels wandering over the frame (some on the edge of the view), B's
    segments in random positions, and a mask per frame."""
    rng = np.random.default_rng(seed)
    a = np.zeros((n_frames,) + shape, np.uint16)
    for t in range(n_frames):
        for label in range(1, 5):
            row, column = rng.integers(0, shape[0] - 1), rng.integers(0, shape[1] - 1)
            a[t, row : row + 2, column : column + 2] = label
    b = rng.integers(0, 3, (n_frames,) + shape).astype(np.uint16)
    masks = np.ones(a.shape, bool)
    for t in range(n_frames):
        row, column = rng.integers(2, shape[0] - 4), rng.integers(2, shape[1] - 5)
        masks[t, row : row + 3, column : column + 4] = False
    return a, b, masks


def test_edge_recorder_copies_what_it_keeps_waiting():
    # Frames and masks may reach the recorder in any order: here every frame comes before the
    # first mask, so every frame waits (and a reused buffer would be recorded as the last).
    from segconsist._analysis.edges import EdgeRecorder, stack_edge_labels

    a, _, masks = _scene()
    recorder = EdgeRecorder(0, None)
    list(recorder.frames_of(_refilling(list(a)), masks_follow=True))
    list(recorder.masks_of(_refilling(list(masks))))
    frames, labels = recorder.result(a.dtype)
    order = np.lexsort((labels, frames))
    want_frames, want_labels = stack_edge_labels(a, masks, 0)
    want = np.unique(np.stack([want_frames, want_labels.astype(np.int64)]), axis=1)
    assert np.array_equal(np.stack([frames[order], labels[order].astype(np.int64)]), want)


def _overlap_frames_copies_refilled_frames() -> bool:
    a, b, _ = _scene()
    streamed = segconsist.overlap_frames(_refilling(list(a)), _refilling(list(b)))
    whole = segconsist.overlap_frames(a, b)
    return np.array_equal(streamed.intersections, whole.intersections) and np.array_equal(
        streamed.labels_a, whole.labels_a
    )


@pytest.mark.parametrize("with_masks", [False, True])
def test_consistency_of_readers_that_refill_one_buffer(with_masks):
    if not _overlap_frames_copies_refilled_frames():
        pytest.xfail("overlap_frames keeps refilled frames by reference (fixed in overlap.py)")
    a, b, masks = _scene(seed=1)
    mask_stack = masks if with_masks else None
    mask_stream = _refilling(list(masks)) if with_masks else None
    want = segconsist.consistency(a, b, mask=mask_stack).table
    got = segconsist.consistency(_refilling(list(a)), _refilling(list(b)), mask=mask_stream).table
    pd.testing.assert_frame_equal(got, want)
    assert got["touches_border"].any() and not got["touches_border"].all()


# ----------------------------------------------------------------------------------------------
# kill -9 while the report is drawn: the lock dies with its owner, and so do the workers


def _processes_naming(text: str) -> list[int]:
    """Live processes whose command line contains ``text`` (forked workers share their parent's
    command line)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            found.append(int(entry.name))
    return found


def _compare_command(a_folder, b_folder, out, *, faults=()):
    args = ["compare", str(a_folder), str(b_folder), "--out", str(out), "--threads", "2"]
    args += ["--review-crops", "2", "--crops-per-stretch", "1"]
    if faults:
        return [sys.executable, FAULTS, *faults, "--", *args]
    return [sys.executable, "-m", "segconsist", *args]


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="lists processes in /proc")
@pytest.mark.skipif(usable_cores() < 2, reason="the curves are drawn in workers on 2+ cores")
def test_kill_9_while_drawing_leaves_no_lock_and_no_workers(tmp_path):
    a, b = traffic(n_frames=12)
    a_folder = write_folder(tmp_path / "a", a, "png16")
    b_folder = write_folder(tmp_path / "b", b, "png16")
    reference = tmp_path / "reference"
    subprocess.run(
        _compare_command(a_folder, b_folder, reference),
        check=True,
        timeout=300,
        capture_output=True,
    )

    out = tmp_path / "killed"
    process = subprocess.Popen(
        _compare_command(
            a_folder, b_folder, out, faults=["--curve-delay", "5", "--pool-min-curves", "1"]
        ),
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        for line in process.stderr:
            if "writing tables, figures and the report" in line:
                break
        deadline = time.monotonic() + 60
        workers: list[int] = []
        while not workers and time.monotonic() < deadline:  # each curve waits 5 s first
            time.sleep(0.2)
            workers = [pid for pid in _processes_naming(str(out)) if pid != process.pid]
        assert workers, "the curves were not drawn in worker processes"
        time.sleep(0.5)
        process.kill()
        process.wait(timeout=30)
        deadline = time.monotonic() + 10
        while _processes_naming(str(out)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _processes_naming(str(out)) == [], "workers outlived the killed run"
    finally:
        for pid in _processes_naming(str(out)):
            os.kill(pid, signal.SIGKILL)
        process.stderr.close()

    rerun = subprocess.run(
        _compare_command(a_folder, b_folder, out), capture_output=True, text=True, timeout=300
    )
    assert "another segconsist run" not in rerun.stderr
    assert rerun.returncode == 0, rerun.stderr
    assert "resuming" not in rerun.stderr  # every chunk was kept: only the report is drawn
    outputs_equal(reference, out)


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork")
def test_the_folder_lock_dies_with_its_owner_not_with_its_children(tmp_path):
    # The owner forks a child that lives on, then dies by SIGKILL: the folder is free at once.
    script = f"""
import os, signal, sys, time
from pathlib import Path
from segconsist._job.journal import OutputFolder
folder = OutputFolder(Path({str(tmp_path / "out")!r}))
folder.lock()
child = os.fork()
if child == 0:
    time.sleep(60)
    os._exit(0)
Path({str(tmp_path / "child")!r}).write_text(str(child))
os.kill(os.getpid(), signal.SIGKILL)
"""
    done = subprocess.run([sys.executable, "-c", script], stdin=subprocess.DEVNULL, timeout=60)
    assert done.returncode == -signal.SIGKILL
    child = int((tmp_path / "child").read_text())
    try:
        os.kill(child, 0)  # the child still lives
        from segconsist._job.journal import OutputFolder

        folder = OutputFolder(tmp_path / "out")
        folder.lock()
        with pytest.raises(segconsist.ComparisonError, match="another segconsist run"):
            OutputFolder(tmp_path / "out").lock()  # two calls of one process are kept apart too
        folder.unlock()
        again = OutputFolder(tmp_path / "out")
        again.lock()
        again.unlock()
    finally:
        os.kill(child, signal.SIGKILL)


# ----------------------------------------------------------------------------------------------
# --threads N: as many drawing processes as there is work and cores, never more


@pytest.mark.slow
def test_the_drawing_pool_is_sized_by_the_work_and_the_cores(tmp_path, monkeypatch):
    import concurrent.futures

    sizes = []
    pool = concurrent.futures.ProcessPoolExecutor

    def recording_pool(*args, **kwargs):
        sizes.append(kwargs["max_workers"])
        return pool(*args, **kwargs)

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", recording_pool)
    monkeypatch.setattr(report, "POOL_MIN_CURVES", 2)  # a pool pays only for many curves
    a, b = traffic(n_frames=8)  # three objects: three curves
    options = dict(progress=False, review_crops=1, crops_per_stretch=1)
    segconsist.compare(a, b, out=tmp_path / "three", threads=24, **options)
    assert len(sizes) <= 1 and all(2 <= size <= min(3, usable_cores()) for size in sizes)
    if usable_cores() >= 2:
        assert sizes, "three curves on several cores are drawn in worker processes"
    sizes.clear()
    segconsist.compare(a, b, out=tmp_path / "one", threads=24, object_figures=1, **options)
    assert sizes == []  # one curve: drawn here, no process forked


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("prctl", [True, False])
def test_a_drawing_worker_ends_when_its_parent_is_killed(tmp_path, prctl):
    # Without prctl (not Linux) a thread watches the parent instead.
    script = f"""
import ctypes, os, signal, time
from pathlib import Path
from segconsist import report
if not {prctl!r}:
    def no_libc(*args, **kwargs):
        raise OSError("no prctl here")
    ctypes.CDLL = no_libc
parent = os.getpid()
child = os.fork()
if child == 0:
    report._start_worker(None, 0.33, 5, None, False, parent)  # builds no canvas: it waits
    time.sleep(60)
    os._exit(0)
Path({str(tmp_path / "child")!r}).write_text(str(child))
time.sleep(0.5)
os.kill(parent, signal.SIGKILL)
"""
    done = subprocess.run([sys.executable, "-c", script], stdin=subprocess.DEVNULL, timeout=60)
    assert done.returncode == -signal.SIGKILL
    child = int((tmp_path / "child").read_text())
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    if _alive(child):
        os.kill(child, signal.SIGKILL)
        pytest.fail("the worker outlived its parent")


# ----------------------------------------------------------------------------------------------
# classify(window=W): the cost does not grow with W


def _classify_scene(seed=0, n_frames=30):
    """Objects that come and go (gaps in their tracks), with speeds, some missing."""
    rng = np.random.default_rng(seed)
    a = np.zeros((n_frames, 12, 12), np.uint8)
    b = rng.integers(0, 3, a.shape).astype(np.uint8)
    rows = []
    for t in range(n_frames):
        for obj in range(1, 4):
            if rng.random() < 0.8:
                size = int(rng.integers(1, 4))
                top = 3 * obj - 2
                a[t, top : top + size, 1 : 1 + size + obj] = obj
                speed = float(rng.choice([0.0, 0.2, 0.6, 1.5, np.nan]))
                rows.append({"frame": t, "object": obj, "speed": speed})
    return segconsist.consistency(a, b), pd.DataFrame(rows)


def _naive_categories(c, speeds, window, standing_speed=0.5, change=0.25, area_drop=0.3):
    """Table 1's speed change and area drop, one row at a time over its window of frames."""
    table = c.table
    speed = table.merge(speeds, how="left", on=["frame", "object"])["speed"].to_numpy()
    frames, objects = table["frame"].to_numpy(), table["object"].to_numpy()
    area = table["area"].to_numpy().astype(float)
    half = window // 2
    speed_change, dropped = [], []
    for i in range(len(table)):
        same = objects == objects[i]
        near = same & (np.abs(frames - frames[i]) <= half)
        before = same & (frames < frames[i]) & (frames >= frames[i] - window)
        values = speed[near][~np.isnan(speed[near])]
        own = speed[i]
        speed_change.append(np.nan if np.isnan(own) else values.max() - values.min())
        reference = area[before].max() if before.any() else -np.inf
        dropped.append(area[i] < (1 - area_drop) * reference)
    return np.array(speed_change), np.array(dropped)


@pytest.mark.parametrize("window", [1, 2, 3, 4, 7, 9, 16, 61, 10**7])
def test_classify_windows_match_a_row_by_row_reference(window):
    c, speeds = _classify_scene()
    classes = c.classify(speeds, window=window)
    speed_change, dropped = _naive_categories(c, speeds, window)
    np.testing.assert_allclose(classes["speed_change"].to_numpy(), speed_change, equal_nan=True)
    assert classes["area_dropped"].tolist() == dropped.tolist()


@pytest.mark.slow
def test_classify_with_a_window_of_ten_million_frames_completes():
    script = """
import numpy as np, segconsist
a = np.zeros((8, 6, 6), np.uint8); a[:, 1:3, 1:3] = 1; a[:, 3:5, 3:5] = 2; a[::3, 0, 0] = 3
c = segconsist.consistency(a, a)
speeds = {1: 0.2, 2: 1.0, 3: 0.0}
huge = c.classify(speeds, window=10**7)
print(len(c.table), huge.equals(c.classify(speeds, window=17)), len(c.summary(window=10**7)))
"""
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["19", "True", "6"]


# ----------------------------------------------------------------------------------------------
# Messages that say what is wrong; nothing accepted silently


def test_an_empty_stack_gives_an_empty_result():
    empty = np.zeros((0, 4, 5), np.uint16)
    for mask in (None, np.ones((4, 5), bool), np.ones((0, 4, 5), bool)):
        c = segconsist.consistency(empty, empty, mask=mask)
        assert len(c.table) == 0 and c.n_frames == 0
        assert c.summary().loc["total", "n_frames"] == 0
    da = pytest.importorskip("dask.array")
    on_dask = pytest.importorskip("segconsist.dask")
    lazy = da.from_array(empty)
    assert len(on_dask.consistency(lazy, lazy).table) == 0


def _one_object():
    a = np.zeros((3, 4, 4), np.uint8)
    a[:, 1:3, 1:3] = 1
    return segconsist.consistency(a, a)


@pytest.mark.parametrize(
    "speed, message",
    [
        ({1: None}, r"object 1: .*a number.*got None"),
        ({1: "abc"}, r"object 1: .*a number.*got 'abc'"),
        ({1: [0.1, "x", 0.2]}, r"object 1: .*numbers.*'x'"),
        ({1: -1.0}, r"object 1 at frame 0: -1\.0.*not negative"),
    ],
)
def test_speeds_that_are_not_speeds_are_named(speed, message):
    c = _one_object()
    with pytest.raises((TypeError, ValueError), match=message):
        c.classify(speed)


def test_speed_tables_with_bad_frames_or_no_match_are_refused_or_warned():
    c = _one_object()
    fractional = pd.DataFrame({"frame": [0.9], "object": [1], "speed": [0.1]})
    with pytest.raises(ValueError, match=r"whole frame numbers.*0\.9"):
        c.classify(fractional)
    text = pd.DataFrame({"frame": [0], "object": [1], "speed": ["fast"]})
    with pytest.raises(TypeError, match=r"object 1 at frame 0.*'fast'"):
        c.classify(text)
    elsewhere = pd.DataFrame({"frame": [7, 8], "object": [5, 1], "speed": [0.1, 0.2]})
    with pytest.warns(UserWarning, match=r"none of the 2 speeds.*frames 0 to 2.*objects 1"):
        c.classify(elsewhere)
    integral = pd.DataFrame({"frame": [0.0, 1.0], "object": [1, 1], "speed": [0.1, 0.2]})
    assert c.classify(integral)["speed"].tolist()[:2] == [0.1, 0.2]


def test_frame_numbers_beyond_int64_are_refused():
    a = np.zeros((3, 4, 4), np.uint8)
    with pytest.raises(ValueError, match=r"frame_numbers.*18446744073709551615"):
        segconsist.consistency(a, a, frame_numbers=np.array([0, 1, 2**64 - 1], np.uint64))
    with pytest.raises(ValueError, match=r"frame_numbers.*18446744073709551615"):
        segconsist.consistency(a, a, frame_numbers=[0, 1, 2**64 - 1])


def test_disk_full_names_the_file_being_written(tmp_path, monkeypatch, capsys):
    import errno

    from segconsist._job import journal as _journal

    def full(path, arrays):
        with open(path, "wb") as handle:
            handle.write(b"PK")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(_journal, "save_arrays", full)
    a, b = traffic(n_frames=4)
    a_folder = write_folder(tmp_path / "a", a, "png16")
    b_folder = write_folder(tmp_path / "b", b, "png16")
    out = tmp_path / "out"
    assert cli.main(["compare", str(a_folder), str(b_folder), "--out", str(out), "--quiet"]) == 1
    message = capsys.readouterr().err
    assert "No space left on device" in message
    assert str(out / "parts" / "part-000000.npz") in message
    assert not list((out / "parts").glob("*.tmp-*"))
