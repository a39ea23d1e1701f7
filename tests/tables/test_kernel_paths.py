"""The kernel's own paths and limits: thread bounds, the worker pool, the keyed pair hash, Ctrl-C
in a long call, and the results of every counting path against the numpy reference.

Timings are never asserted: where speed is the point (crafted ids, interruption), the test runs a
subprocess whose uninterrupted or quadratic run would take far longer than a generous timeout.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import segconsist
from reference import reference_overlap
from segconsist import Overlap, _core, overlap

# every column of an Overlap but the indices, which are checked through the labels, and
# `strategy`, which says how the table was counted
COLUMNS = [c for c in Overlap.__slots__ if not c.startswith("index_") and c != "strategy"]


def assert_reference(ov, a, b, **options):
    want = reference_overlap(a, b, **options)
    for name in COLUMNS:
        got = getattr(ov, name)
        np.testing.assert_array_equal(got, want[name], err_msg=name)
        assert got.dtype == want[name].dtype, name
    np.testing.assert_array_equal(ov.labels_a[ov.index_a], ov.pairs_a)
    np.testing.assert_array_equal(ov.labels_b[ov.index_b], ov.pairs_b)


def run_python(code: str, timeout: float) -> subprocess.CompletedProcess:
    """Run `code` in a fresh interpreter (this one's path), failing the test on a timeout."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    try:
        return subprocess.run(
            [sys.executable, "-c", textwrap.dedent(code)],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
        )
    except subprocess.TimeoutExpired as err:
        pytest.fail(f"did not finish within {timeout} s: {err.stdout!r} {err.stderr!r}")


# ----------------------------------------------------------------------------- threads


@pytest.mark.parametrize("threads", [_core.MAX_THREADS + 1, 10**9, 2**63])
def test_threads_above_the_bound_are_a_value_error(threads):
    a = np.zeros((4, 4), np.uint16)
    # a ValueError (an Exception), where it used to be a PanicException (a BaseException)
    with pytest.raises(ValueError, match=f"between 1 and {_core.MAX_THREADS}"):
        overlap(a, a, threads=threads)
    with pytest.raises(ValueError, match="threads"):
        segconsist.overlap_frames(a[None], a[None], threads=threads)


def _threads_alive() -> int:
    return len(os.listdir("/proc/self/task"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc")
def test_threads_at_the_bound_start_only_what_the_work_needs():
    # an 8x8 image is one block of work: asking for MAX_THREADS (1024) must not leave a pool of
    # that many threads behind (a few at most, from whatever pool is current)
    a = np.arange(64, dtype=np.uint16).reshape(8, 8)
    before = _threads_alive()
    assert_reference(overlap(a, a[::-1].copy(), threads=_core.MAX_THREADS), a, a[::-1])
    stack = np.stack([a, a[::-1]])
    segconsist.overlap_frames(stack, stack[::-1].copy(), threads=_core.MAX_THREADS)
    assert _threads_alive() - before < 8, (before, _threads_alive())


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc")
def test_threads_alive_stay_bounded_whatever_the_thread_counts():
    """overlap(..., threads=k) for k = 2..40 once left one pool per k alive (821 threads)."""
    out = run_python(
        """
        import os, time
        import numpy as np
        import segconsist
        a = (np.arange(48 * 2**17, dtype=np.uint32) // 1000).reshape(-1, 1024)
        before = len(os.listdir("/proc/self/task"))
        for k in range(2, 41):
            ov = segconsist.overlap(a, a, threads=k)
            assert ov.n_pixels == a.size
        # a replaced pool's threads exit on their own: give them a moment
        for _ in range(100):
            after = len(os.listdir("/proc/self/task"))
            if after <= before + 40:
                break
            time.sleep(0.1)
        print(before, after)
        """,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    before, after = map(int, out.stdout.split())
    # at most the 39 helpers of the largest call (the caller is the 40th worker)
    assert after - before <= 39, (before, after)


# -------------------------------------------------------------------------- crafted ids


@pytest.mark.slow
def test_crafted_ids_do_not_make_the_count_quadratic():
    """Pairs chosen to collide in the former unkeyed hash (300,000 pixels took 89 s), and B
    labels chosen to collide in the former index of B's labels: both far below the timeout."""
    out = run_python(
        """
        import numpy as np
        import segconsist
        k = np.uint64(0x9E3779B97F4A7C15)
        a = np.arange(1, 300_001, dtype=np.uint64)
        with np.errstate(over="ignore"):
            b = (a * k) ^ np.uint64(12345)
            k_inv = pow(int(k), -1, 2**64)
            b2 = np.arange(300_000, dtype=np.uint64) * np.uint64(k_inv)
        ov = segconsist.overlap(a, b)
        assert len(ov) == a.size and (ov.intersections == 1).all()
        ov2 = segconsist.overlap(np.zeros_like(b2), b2, threads=2)
        assert len(ov2.labels_b) == b2.size
        np.testing.assert_array_equal(ov2.labels_b, np.sort(b2))
        print("ok")
        """,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_crafted_ids_give_the_reference_table():
    k = np.uint64(0x9E3779B97F4A7C15)
    a = np.arange(1, 5001, dtype=np.uint64)
    with np.errstate(over="ignore"):
        b = (a * k) ^ np.uint64(12345)
    a2 = np.repeat(a, 3)[: a.size].reshape(50, 100)
    b2 = b.reshape(50, 100)
    for threads in (1, 2):
        assert_reference(overlap(a2, b2, threads=threads), a2, b2)


# --------------------------------------------------------------------------- interrupts


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.parametrize("threads", [1, 2])
def test_ctrl_c_stops_a_long_kernel_call(threads):
    """One kernel call over 30,000 frames of 2 x 16 MiB (views of one array, so little memory):
    minutes of reading. SIGINT sent after it started ends it with KeyboardInterrupt, where the
    kernel used to look at signals only once it had finished."""
    code = f"""
        import signal, sys, time
        import numpy as np
        from segconsist import _core
        # a shell's background job inherits SIGINT ignored: make Ctrl-C raise again
        signal.signal(signal.SIGINT, signal.default_int_handler)
        x = np.zeros(16 << 20, np.uint8)
        n = 30_000
        print("start", flush=True)
        t0 = time.perf_counter()
        try:
            _core.contingency_frames(
                "u8", [x] * n, [x] * n, [1] * n, x.size, None, [], [], {threads}
            )
        except KeyboardInterrupt:
            print("interrupted", time.perf_counter() - t0, flush=True)
            sys.exit(3)
        print("finished", time.perf_counter() - t0, flush=True)
        """
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout.readline().strip() == "start"
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 3, (stdout, stderr)
    assert stdout.startswith("interrupted"), stdout


def test_the_documented_thread_bound_is_the_kernels():
    for function in (segconsist.overlap, segconsist.overlap_frames):
        assert f"At most {_core.MAX_THREADS} (a ValueError" in " ".join(function.__doc__.split())


# ------------------------------------------------------------- every path, every dtype

INT_DTYPES = [np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.uint64, np.int64]


def _labels_of(dtype, rng, n):
    """`n` distinct labels of `dtype` (fewer for 8 bits), the extremes included."""
    if dtype == np.bool_:
        return np.array([False, True])
    info = np.iinfo(dtype)
    values = rng.integers(int(info.min), int(info.max), size=4 * n, dtype=dtype, endpoint=True)
    values = np.unique(np.concatenate([values, np.array([info.min, info.max, 0], dtype)]))
    return rng.permutation(values)[:n]


def _image(rng, shape, labels, run):
    """Piecewise-constant rows: runs of about `run` pixels."""
    n = int(np.prod(shape))
    lengths = rng.integers(1, 2 * run, size=2 * (n // run) + 16)  # about 2 n pixels
    while lengths.sum() < n:
        lengths = np.concatenate([lengths, lengths])
    values = labels[rng.integers(0, len(labels), size=lengths.size)]
    return np.repeat(values, lengths)[:n].reshape(shape)


LAYOUTS = {
    "C": lambda x: x,
    "F": np.asfortranarray,
    "strided": lambda x: np.repeat(x, 2, axis=1)[:, ::2],
    "reversed": lambda x: x[::-1, ::-1],
}


@pytest.mark.parametrize("layout", list(LAYOUTS))
@pytest.mark.parametrize("dtype", INT_DTYPES + [np.bool_], ids=lambda d: np.dtype(d).name)
@pytest.mark.slow
def test_every_kernel_path_gives_the_reference(dtype, layout):
    """Few pairs (the standard sort) and thousands (the radix sort of pairs and of B's
    labels, the prefetching table), runs of one pixel to hundreds (the 64-byte skip of long
    runs and its tail), one thread or two over blocks of one image, with and without a mask."""
    rng = np.random.default_rng(np.dtype(dtype).num * 7 + len(layout))
    for n_labels, run, shape in [(3, 300, (64, 333)), (60, 3, (130, 1021)), (3000, 2, (97, 2000))]:
        labels = _labels_of(dtype, rng, n_labels)
        a = LAYOUTS[layout](_image(rng, shape, labels, run))
        b = LAYOUTS[layout](_image(rng, shape, labels[::-1], run + 1))
        mask = LAYOUTS[layout](_image(rng, shape, np.array([True, False]), 50))
        for threads in (1, 2):
            assert_reference(overlap(a, b, threads=threads), a, b)
            assert_reference(overlap(a, b, mask=mask, threads=threads), a, b, mask=mask)
        ignore = [labels[0], labels[-1]]
        assert_reference(overlap(a, b, ignore_a=ignore), a, b, ignore_a=ignore)


@pytest.mark.parametrize("dtype", INT_DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.slow
def test_random_noise_labels_give_the_reference(dtype):
    """Every pixel its own pair: the most pairs per pixel the table and the sort see. The
    frame is large enough (over 2^18 pixels) that on two threads its sort is shared."""
    rng = np.random.default_rng(5)
    info = np.iinfo(dtype)
    a = rng.integers(int(info.min), int(info.max), (520, 520), dtype=dtype, endpoint=True)
    b = rng.integers(int(info.min), int(info.max), (520, 520), dtype=dtype, endpoint=True)
    mask = rng.random(a.shape) < 0.9
    for threads in (1, 2):
        assert_reference(overlap(a, b, threads=threads), a, b)
        assert_reference(overlap(a, b, mask=mask, threads=threads), a, b, mask=mask)
    frames = segconsist.overlap_frames(np.stack([a, b]), np.stack([b, a]), threads=2)
    assert_reference(frames[1], b, a)
