"""The ``segconsist`` command end to end: messages, exit status, resuming, the demo, dask.

The job itself (formats, the tables, the folder) is tested through ``segconsist.compare`` in
test_harness.py; here the cases whose point is what a user of the command sees (a clean
message, an exit status, no traceback; a real Ctrl-C) run ``python -m segconsist`` in a
subprocess, and a few call ``segconsist.cli.main`` in this process.
"""

from __future__ import annotations

import json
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
PIL = pytest.importorskip("PIL")
tifffile = pytest.importorskip("tifffile")
from PIL import Image  # noqa: E402

import segconsist  # noqa: E402
from jobdata import (  # noqa: E402
    SHAPE,
    assert_matches_reference,
    manifest,
    outputs_equal,
    read_table,
    temporaries,
    traffic,
    write_folder,
)
from segconsist import cli  # noqa: E402
from segconsist._job.journal import LOCK, MANIFEST  # noqa: E402
from segconsist.io import ComponentLinker, open_frames  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "data" / "highway"
FAST = ["--review-crops", "2", "--crops-per-stretch", "1"]  # keeps the report quick to draw


def run(*args: str, expect: int = 0) -> None:
    status = cli.main([str(arg) for arg in args])
    assert status == expect


FAULTS = Path(__file__).resolve().parents[1] / "faults.py"


def command(*args, faults=()) -> list[str]:
    """``python -m segconsist ARGS``, or with ``faults`` (see faults.py) injected."""
    if faults:
        return [sys.executable, str(FAULTS), *map(str, faults), "--", *map(str, args)]
    return [sys.executable, "-m", "segconsist", *map(str, args)]


def run_process(*args, env=None, faults=(), expect=None, timeout=300):
    """``python -m segconsist ARGS`` in a subprocess; never a traceback on stderr."""
    environment = dict(os.environ)
    environment.pop(cli._TRACEBACK, None)
    environment.update(env or {})
    done = subprocess.run(
        command(*args, faults=faults),
        capture_output=True,
        text=True,
        env=environment,
        timeout=timeout,
    )
    assert "Traceback" not in done.stderr, done.stderr
    if expect is not None:
        assert done.returncode == expect, (done.returncode, done.stdout, done.stderr)
    return done


# ----------------------------------------------------------------------------------------------
# Frames on one side only


@pytest.mark.slow
def test_frames_on_one_side_are_reported_and_skipped(tmp_path):
    a, b = traffic(n_frames=10)
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    (tmp_path / "b" / "f000003.png").unlink()
    (tmp_path / "b" / "f000007.png").unlink()
    (tmp_path / "a" / "f000009.png").unlink()
    out = tmp_path / "out"
    done = run_process("compare", tmp_path / "a", tmp_path / "b", "--out", out, *FAST, expect=0)
    assert "2 frames are only in A and are skipped: 3, 7" in done.stderr
    assert "1 frames are only in B and are skipped: 9" in done.stderr
    assert sorted(read_table(out)["frame"].unique()) == [0, 1, 2, 4, 5, 6, 8]
    record = manifest(out)
    assert record["only_a"]["numbers"] == [3, 7] and record["only_b"]["numbers"] == [9]
    assert "Frames only in A, skipped: 3, 7" in (out / "report.html").read_text()

    strict = tmp_path / "strict"
    done = run_process(
        "compare", tmp_path / "a", tmp_path / "b", "--out", strict, "--strict", expect=1
    )
    assert "frames 3, 7 are only in" in done.stderr and "frames 9 are only in" in done.stderr
    assert not strict.exists()


# ----------------------------------------------------------------------------------------------
# Bad input: one clear message, exit status 1, no traceback, nothing lost


@pytest.fixture
def folders(tmp_path):
    a, b = traffic(n_frames=8)
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    return tmp_path / "a", tmp_path / "b"


def _bad_input_cases(tmp_path, a_folder, b_folder):
    """(name, A, B, extra options, what the message must say)."""
    corrupt = tmp_path / "corrupt"
    write_folder(corrupt, traffic(n_frames=8)[0], "png16")
    (corrupt / "f000000.png").write_bytes(b"\x89PNG\r\n\x1a\n this is not a png")

    floats = tmp_path / "floats.npy"
    np.save(floats, np.zeros((8,) + SHAPE, np.float32))
    float_tiffs = tmp_path / "float_tiffs"
    float_tiffs.mkdir()
    for k in range(8):
        tifffile.imwrite(float_tiffs / f"f{k:06d}.tif", np.zeros(SHAPE, np.float32))

    rgb = tmp_path / "rgb"
    rgb.mkdir()
    for k in range(8):
        pixels = np.zeros(SHAPE + (3,), np.uint8)
        pixels[..., 0] = 200
        Image.fromarray(pixels).save(rgb / f"f{k:06d}.png")

    narrow = write_folder(tmp_path / "narrow", traffic(n_frames=8, shape=(24, 30))[1], "png16")
    empty = tmp_path / "empty"
    empty.mkdir()
    shifted = write_folder(tmp_path / "shifted", traffic(n_frames=4)[1], "png16", first=50)
    Image.fromarray(np.zeros((5, 5), np.uint8)).save(tmp_path / "small_mask.png")
    (tmp_path / "speeds.csv").write_text("t,id,v\n1,1,1\n")
    return [
        ("corrupt file", corrupt, b_folder, [], "f000000.png (frame 0): cannot read the PNG file"),
        ("float stack", floats, b_folder, [], "float image (float32)"),
        ("float tiff", float_tiffs, b_folder, [], "f000000.tif (frame 0): float image"),
        ("rgb", rgb, b_folder, [], "f000000.png (frame 0): RGB where labels are expected"),
        ("shapes", a_folder, narrow, [], "frames of different shapes"),
        ("empty folder", empty, b_folder, [], "the folder is empty"),
        ("no common frames", a_folder, shifted, [], "no frame numbers in common"),
        ("missing path", tmp_path / "nowhere", b_folder, [], "no such file or folder"),
        (
            "mask shape",
            a_folder,
            b_folder,
            ["--mask", tmp_path / "small_mask.png"],
            "has shape (5, 5), but the frames have shape (24, 32)",
        ),
        (
            "speeds columns",
            a_folder,
            b_folder,
            ["--speeds", tmp_path / "speeds.csv"],
            "needs columns frame, object, speed",
        ),
        ("frames outside", a_folder, b_folder, ["--frames", "500:600"], "none of its frames"),
        (
            "foreground without components",
            a_folder,
            b_folder,
            ["--foreground-a", "3"],
            "--foreground-a needs --components",
        ),
    ]


@pytest.mark.slow
def test_bad_input_gives_one_clear_message(tmp_path, folders):
    a_folder, b_folder = folders
    for name, a, b, extra, message in _bad_input_cases(tmp_path, a_folder, b_folder):
        out = tmp_path / f"out-{name.replace(' ', '-')}"
        done = run_process("compare", a, b, "--out", out, *extra)
        assert done.returncode == 1, (name, done.stderr)
        assert message in done.stderr, (name, done.stderr)
        errors = [line for line in done.stderr.splitlines() if "error" in line]
        assert len(errors) == 1 and errors[0].startswith("segconsist: error: "), (name, done.stderr)
        assert not out.exists(), name  # nothing written for input that fails at once


@pytest.mark.slow
def test_shapes_message_names_both_files(tmp_path, folders):
    a_folder, _ = folders
    narrow = write_folder(tmp_path / "narrow", traffic(n_frames=8, shape=(24, 30))[1], "png16")
    done = run_process("compare", a_folder, narrow, "--out", tmp_path / "out", expect=1)
    assert str(a_folder / "f000000.png") in done.stderr
    assert str(narrow / "f000000.png") in done.stderr
    assert "(24, 32)" in done.stderr and "(24, 30)" in done.stderr


@pytest.mark.slow
def test_bad_command_line_exits_2(tmp_path, folders):
    a_folder, b_folder = folders
    for extra in (["--frames", "x:y"], ["--threshold", "2"], ["--threads", "0"], []):
        args = ["compare", a_folder, b_folder, *extra]
        if extra:
            args += ["--out", tmp_path / "out"]
        done = run_process(*args, expect=2)
        assert "usage: segconsist compare" in done.stderr
    assert run_process("--help", expect=0).stdout.startswith("usage: segconsist")
    compare_help = run_process("compare", "--help", expect=0).stdout
    for option in (
        "--ignore-a",
        "--mask",
        "--frames",
        "--threads",
        "--components",
        "--link",
        "--restart",
        "--force",
        "--strict",
        "--speeds",
        "--quiet",
    ):
        assert option in compare_help
    assert "--out DIR" in run_process("demo", "--help", expect=0).stdout


@pytest.mark.slow
def test_an_error_mid_run_keeps_the_frames_before_it(tmp_path, folders):
    a_folder, b_folder = folders
    broken = b_folder / "f000005.png"
    good_bytes = broken.read_bytes()
    broken.write_bytes(good_bytes[:40])  # truncated
    out = tmp_path / "out"
    args = ["compare", a_folder, b_folder, "--out", out, "--chunk-frames", "2", *FAST]
    done = run_process(*args, expect=1)
    assert "f000005.png (frame 5): cannot read the PNG file" in done.stderr
    assert "4 frames computed so far are kept" in done.stderr
    record = manifest(out)
    assert sorted(record["chunks"]) == ["0", "1"] and record["complete"] is False
    assert not (out / "report.html").exists() and temporaries(out) == []

    kept = _chunk_record(out)
    broken.write_bytes(good_bytes)  # fixed: the same command resumes after the kept chunks
    done = run_process(*args, expect=0)
    assert "resuming: 2 of 4 chunks" in done.stderr
    assert {k: v for k, v in _chunk_record(out).items() if k in kept} == kept


@pytest.mark.slow
def test_a_failed_run_never_loses_an_earlier_result(tmp_path, folders):
    a_folder, b_folder = folders
    out = tmp_path / "out"
    run_process("compare", a_folder, b_folder, "--out", out, *FAST, expect=0)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}

    def results():
        return {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != MANIFEST}

    before = results()
    # into the same folder: a corrupt first frame, then a corrupt later frame, then other options
    (a_folder / "f000000.png").write_bytes(b"garbage")
    done = run_process("compare", a_folder, b_folder, "--out", out, *FAST, expect=1)
    assert "f000000.png (frame 0): cannot read the PNG file" in done.stderr
    write_folder(a_folder, traffic(n_frames=8)[0][:1], "png16")  # repaired
    (a_folder / "f000006.png").write_bytes(b"garbage")
    done = run_process("compare", a_folder, b_folder, "--out", out, *FAST, expect=1)
    assert "f000006.png (frame 6): cannot read the PNG file" in done.stderr
    done = run_process(
        "compare", a_folder, b_folder, "--out", out, "--ignore-a", "2", *FAST, expect=1
    )
    assert "another comparison" in done.stderr
    assert results() == before


@pytest.mark.slow
def test_foreign_output_folder_is_refused_unless_forced(tmp_path, folders):
    a_folder, b_folder = folders
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    done = run_process("compare", a_folder, b_folder, "--out", out, *FAST, expect=1)
    assert "holds files segconsist did not write (thesis.tex)" in done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]

    run_process("compare", a_folder, b_folder, "--out", out, "--force", *FAST, expect=0)
    assert (out / "thesis.tex").read_text() == "precious"
    assert (out / "report.html").is_file()
    # --restart replaces only what segconsist wrote
    run_process("compare", a_folder, b_folder, "--out", out, "--restart", *FAST, expect=0)
    assert (out / "thesis.tex").read_text() == "precious"

    file_out = tmp_path / "a-file"
    file_out.write_text("x")
    done = run_process("compare", a_folder, b_folder, "--out", file_out, expect=1)
    assert "is a file, not a folder" in done.stderr


@pytest.mark.slow
def test_a_different_comparison_is_refused_unless_restarted(tmp_path, folders):
    a_folder, b_folder = folders
    out = tmp_path / "out"
    run_process("compare", a_folder, b_folder, "--out", out, *FAST, expect=0)
    done = run_process(
        "compare", a_folder, b_folder, "--out", out, "--ignore-b", "1", *FAST, expect=1
    )
    assert "holds the results of another comparison" in done.stderr
    run_process(
        "compare", a_folder, b_folder, "--out", out, "--ignore-b", "1", "--restart", *FAST, expect=0
    )
    assert manifest(out)["inputs"]["ignore_b"] == [1]


# ----------------------------------------------------------------------------------------------
# Interrupting and resuming


def _chunk_record(out: Path) -> dict:
    return {
        int(k): (v["attempt"], v["written"], (out / v["file"]).stat().st_mtime_ns)
        for k, v in manifest(out)["chunks"].items()
    }


def _assert_consistent_partial(out: Path, n_chunks: int) -> dict:
    record = manifest(out)
    assert record["complete"] is False
    assert temporaries(out) == []
    assert not (out / "report.html").exists() and not (out / "table.parquet").exists()
    chunks = record["chunks"]
    assert 0 < len(chunks) < n_chunks
    for entry in chunks.values():
        with np.load(out / entry["file"]) as part:  # every listed part is whole
            assert part["numbers"].tolist() == list(range(entry["first"], entry["last"] + 1))
    return chunks


@pytest.mark.slow
@pytest.mark.parametrize("link", [False, True])
def test_resume_after_an_interruption_equals_an_uninterrupted_run(tmp_path, link):
    a, b = traffic(n_frames=16)
    if link:
        write_folder(tmp_path / "a", np.where(a > 0, 255, 0).astype(np.uint8), "png8")
        extra = ["--components", "--link"]
    else:
        write_folder(tmp_path / "a", a, "png16")
        extra = []
    write_folder(tmp_path / "b", b, "png16")
    args = ["compare", tmp_path / "a", tmp_path / "b", "--chunk-frames", "3", *extra, *FAST]

    whole = tmp_path / "whole"
    run_process(*args, "--out", whole, expect=0)

    out = tmp_path / "out"
    done = run_process(*args, "--out", out, faults=["--stop-after", 2], expect=130)
    assert "interrupted: 6 of 16 frames are kept" in done.stderr
    chunks = _assert_consistent_partial(out, n_chunks=6)
    assert sorted(int(k) for k in chunks) == [0, 1]
    first = _chunk_record(out)

    done = run_process(*args, "--out", out, expect=0)
    assert "resuming: 2 of 6 chunks (6 frames) are done" in done.stderr
    after = _chunk_record(out)
    assert {k: after[k] for k in first} == first  # not recomputed: same attempt, time, file
    assert sorted(after) == list(range(6))
    assert all(after[k][0] == 2 for k in range(2, 6))
    assert len(manifest(out)["attempts"]) == 2
    outputs_equal(out, whole)


@pytest.mark.slow
def test_resume_after_a_crash(tmp_path, folders):
    a_folder, b_folder = folders
    args = ["compare", a_folder, b_folder, "--chunk-frames", "2", *FAST]
    out = tmp_path / "out"
    done = run_process(*args, "--out", out, faults=["--crash-after", 1])
    assert done.returncode == -signal.SIGKILL
    # killed after writing chunk 1 under its temporary name: never under the final one
    assert not (out / "parts" / "part-000001.npz").exists()
    assert [name.split(".tmp-")[0] for name in temporaries(out)] == ["parts/part-000001.npz"]
    assert sorted(manifest(out)["chunks"]) == ["0"]

    done = run_process(*args, "--out", out, expect=0)
    assert "resuming: 1 of 4 chunks" in done.stderr
    assert temporaries(out) == []
    whole = tmp_path / "whole"
    run_process(*args, "--out", whole, expect=0)
    outputs_equal(out, whole)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_in_a_real_process(tmp_path, signum):
    a, b = traffic(n_frames=30)
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    out = tmp_path / "out"
    args = [
        "compare",
        tmp_path / "a",
        tmp_path / "b",
        "--out",
        out,
        "--chunk-frames",
        "3",
        "--threads",
        "2",
        *FAST,
    ]
    process = subprocess.Popen(
        command(*args, faults=["--chunk-delay", 0.3]),
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if len(manifest(out)["chunks"]) >= 2:
                break
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            pass
        time.sleep(0.02)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and "run the same command again to resume" in stderr
    chunks = _assert_consistent_partial(out, n_chunks=10)
    kept = _chunk_record(out)

    done = run_process(*args, expect=0)
    assert f"resuming: {len(chunks)} of 10 chunks" in done.stderr
    after = _chunk_record(out)
    assert {k: after[k] for k in kept} == kept
    whole = tmp_path / "whole"
    run(
        "compare",
        tmp_path / "a",
        tmp_path / "b",
        "--out",
        whole,
        "--chunk-frames",
        "3",
        "--quiet",
        *FAST,
    )
    outputs_equal(out, whole)


@pytest.mark.slow
def test_ctrl_c_while_drawing_the_report(tmp_path, folders):
    a_folder, b_folder = folders
    out = tmp_path / "out"
    args = ["compare", a_folder, b_folder, "--out", out, "--threads", "2", *FAST]
    # a session of its own: Ctrl-C in a terminal signals the whole process group
    process = subprocess.Popen(
        command(*args, faults=["--curve-delay", 1]),
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    for line in process.stderr:
        if "writing tables, figures and the report" in line:
            break
    time.sleep(0.5)
    os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "interrupted while writing the report" in stderr
    assert manifest(out)["complete"] is False and not (out / "report.html").exists()
    assert temporaries(out) == []

    done = run_process(*args, expect=0)
    assert "resuming" not in done.stderr  # every chunk was kept: only the report is drawn
    assert all(attempt == 1 for attempt, _, _ in _chunk_record(out).values())
    assert (out / "report.html").is_file() and manifest(out)["complete"] is True


@pytest.mark.slow
def test_one_run_at_a_time_per_folder(tmp_path, folders):
    fcntl = pytest.importorskip("fcntl")
    a_folder, b_folder = folders
    out = tmp_path / "out"
    out.mkdir()
    with open(out / LOCK, "a") as handle:
        fcntl.lockf(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        done = run_process("compare", a_folder, b_folder, "--out", out, expect=1)
    assert "another segconsist run is writing to this folder" in done.stderr
    run_process("compare", a_folder, b_folder, "--out", out, *FAST, expect=0)


@pytest.mark.slow
def test_a_without_objects(tmp_path):
    write_folder(tmp_path / "a", np.zeros((3,) + SHAPE, np.uint16), "png16")
    write_folder(tmp_path / "b", traffic(n_frames=3)[1], "png16")
    done = run_process(
        "compare", tmp_path / "a", tmp_path / "b", "--out", tmp_path / "out", expect=0
    )
    assert "0 objects" in done.stdout and "A has no objects" in done.stdout
    assert len(read_table(tmp_path / "out")) == 0


@pytest.mark.slow
def test_rerun_of_a_finished_comparison(tmp_path, folders):
    a_folder, b_folder = folders
    out = tmp_path / "out"
    args = ["compare", a_folder, b_folder, "--out", out, *FAST]
    run_process(*args, expect=0)
    chunks = _chunk_record(out)
    report = (out / "report.html").stat().st_mtime_ns

    done = run_process(*args, expect=0)
    assert "already holds this comparison" in done.stderr
    assert "Table 1" in done.stdout
    assert (out / "report.html").stat().st_mtime_ns == report

    # another threshold: the stored tables are reused, the report is written anew
    done = run_process(*args, "--threshold", "0.9", expect=0)
    assert _chunk_record(out) == chunks
    assert (out / "report.html").stat().st_mtime_ns != report
    assert "above 0.9" in (out / "report.html").read_text()

    done = run_process(*args, "--restart", expect=0)
    assert all(attempt == 1 for attempt, _, _ in _chunk_record(out).values())
    assert len(manifest(out)["attempts"]) == 1


@pytest.mark.slow
def test_progress_bar_and_quiet(tmp_path, folders):
    a_folder, b_folder = folders
    done = run_process(
        "compare", a_folder, b_folder, "--out", tmp_path / "quiet", "--quiet", *FAST, expect=0
    )
    assert done.stderr == ""
    assert "Table 1" in done.stdout and "report:" in done.stdout
    # not a terminal: tqdm stays silent, the messages remain
    done = run_process("compare", a_folder, b_folder, "--out", tmp_path / "loud", *FAST, expect=0)
    assert "frame/s" not in done.stderr and "frames to compare" in done.stderr


@pytest.mark.slow
def test_progress_bar_on_a_terminal(tmp_path, folders):
    pty = pytest.importorskip("pty")
    a_folder, b_folder = folders
    args = [
        sys.executable,
        "-m",
        "segconsist",
        "compare",
        str(a_folder),
        str(b_folder),
        "--out",
        str(tmp_path / "tty"),
        *FAST,
    ]
    output = []

    def read(fd):
        data = os.read(fd, 1024)
        output.append(data)
        return data

    status = pty.spawn(args, read)
    text = b"".join(output).decode(errors="replace")
    assert os.waitstatus_to_exitcode(status) == 0, text
    assert "frame/s" in text and "8/8" in text


# ----------------------------------------------------------------------------------------------
# The demo


@pytest.mark.slow
def test_demo_without_its_data(tmp_path):
    done = run_process("demo", "--data", tmp_path / "nowhere", "--out", tmp_path / "d", expect=1)
    assert "cannot find the demo data" in done.stderr and not (tmp_path / "d").exists()


@pytest.mark.slow
@pytest.mark.skipif(not (DEMO / "groundtruth").is_dir(), reason="no bundled demo data")
def test_demo_on_a_slice_of_the_bundled_data(tmp_path):
    out = tmp_path / "demo"
    done = run_process("demo", "--out", out, "--frames", "470:560", expect=0)
    assert "segconsist compare" in done.stderr  # the demo says which command it is
    assert "compared 90 frames (470–559)" in done.stdout
    table = read_table(out)
    assert table["frame"].min() >= 470 and table["frame"].max() <= 559
    assert table["object"].nunique() >= 2

    gt = open_frames(DEMO / "groundtruth", frames=slice(470, 560))
    motion = open_frames(DEMO / "motion", frames=slice(470, 560))
    raw = np.stack(list(gt))
    linker = ComponentLinker(min_size=30)
    ignored = np.uint32(2**32 - 1)
    a = np.stack([np.where(np.isin(r, (85, 170)), ignored, linker(r == 255)) for r in raw])
    reference = segconsist.consistency(
        a, np.stack(list(motion)), ignore_a=[int(ignored)], frame_numbers=gt.numbers
    ).table
    assert_matches_reference(table, reference)
    page = (out / "report.html").read_text()
    assert "CDnet 2014" in page and "Review list" in page


@pytest.mark.slow
def test_demo_without_frames_runs_every_frame_of_its_data(tmp_path):
    # a demo data folder of a few frames, so that the whole-sequence path (no --frames) is cheap
    data = tmp_path / "highway"
    for name, prefix in (("groundtruth", "gt"), ("motion", "mo")):
        (data / name).mkdir(parents=True)
        for number in range(1500, 1506):
            file = f"{prefix}{number:06d}.png"
            (data / name / file).symlink_to(DEMO / name / file)
    out = tmp_path / "demo"
    done = run_process("demo", "--data", data, "--out", out, expect=0)
    assert "compared 6 frames (1500–1505)" in done.stdout
    assert sorted(set(read_table(out)["frame"])) == list(range(1500, 1506))


# ----------------------------------------------------------------------------------------------
# Scaling out with dask.distributed (--dask, --scheduler)


@pytest.mark.parametrize("objects", ["labels", "components"])
@pytest.mark.slow
def test_dask_gives_the_results_of_a_local_run(tmp_path, objects):
    pytest.importorskip("distributed")
    a, b = traffic(n_frames=12, shape=(32, 40))
    extra = ["--chunk-frames", "4", "--quiet", *FAST]
    if objects == "labels":
        roi = np.ones((32, 40), bool)
        roi[:, 30:] = False
        Image.fromarray(roi.astype(np.uint8) * 255).save(tmp_path / "roi.png")
        extra += ["--mask", tmp_path / "roi.png", "--ignore-b", "1"]
    else:
        a = np.where(a > 0, 255, 0).astype(np.uint16)
        a[:, 26:30, :3] = 255  # an object on the border
        a[:, 24, :] = 170  # a band to ignore
        extra += ["--components", "--foreground-a", "255", "--ignore-a", "170"]
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    run("compare", tmp_path / "a", tmp_path / "b", "--out", tmp_path / "local", *extra)
    run(
        "compare",
        tmp_path / "a",
        tmp_path / "b",
        "--out",
        tmp_path / "dask",
        "--dask",
        "--threads",
        "2",
        *extra,
    )
    outputs_equal(tmp_path / "local", tmp_path / "dask")
    assert manifest(tmp_path / "dask")["n_chunks"] == 3
    assert read_table(tmp_path / "dask")["touches_border"].any()


@pytest.mark.slow
def test_dask_refuses_link_and_clashing_options(tmp_path, folders, capsys):
    a_folder, b_folder = folders
    out = tmp_path / "out"
    done = run_process(
        "compare", a_folder, b_folder, "--out", out, "--components", "--link", "--dask", expect=1
    )
    assert "--link cannot run with --dask" in done.stderr
    assert "sequential" in done.stderr
    assert not out.exists()
    run(
        "compare",
        a_folder,
        b_folder,
        "--out",
        out,
        "--link",
        "--scheduler",
        "tcp://127.0.0.1:1",
        expect=1,
    )
    assert "--link cannot run with --scheduler" in capsys.readouterr().err
    run(
        "compare",
        a_folder,
        b_folder,
        "--out",
        out,
        "--dask",
        "--scheduler",
        "tcp://127.0.0.1:1",
        expect=2,
    )
    assert "not allowed with argument" in capsys.readouterr().err
    run("compare", a_folder, b_folder, "--out", out, "--scheduler", "localhost", expect=1)
    assert "not a dask.distributed address" in capsys.readouterr().err
    assert not out.exists()


def test_dask_missing_gives_one_clear_message(tmp_path, folders, capsys, monkeypatch):
    a_folder, b_folder = folders
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    out = tmp_path / "out"
    run("compare", a_folder, b_folder, "--out", out, "--dask", expect=1)
    err = capsys.readouterr().err
    message = (
        "segconsist: error: --dask needs dask and dask.distributed: pip install 'segconsist[dask]'"
    )
    assert err.strip().splitlines() == [message]
    assert not out.exists()
