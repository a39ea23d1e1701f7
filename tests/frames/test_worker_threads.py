"""The decoders, the boundary measure and the count start no thread their work cannot use.

Every parallel call of the core runs on one pool of worker threads, its workers capped by
the files, frames or pixels of the call and by the cores this process may use: a
``threads=1024`` costs what ``threads=2`` does. The tests watch the OS threads of this
process during and after each call (``/proc/self/status``), not the time it takes.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
import pytest

import segconsist
from segconsist import _core
from segconsist._shared.threads import usable_cores
from segconsist.compat import davis
from segconsist.io import read_frames

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs /proc")

HIGHWAY = Path(__file__).resolve().parents[2] / "data" / "highway"


def _threads() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("Threads:"):
                return int(line.split()[1])
    raise AssertionError("no Threads: line in /proc/self/status")


class _PeakThreads:
    """The most threads this process had while the block ran, sampled every 0.2 ms."""

    def __enter__(self):
        self.peak = 0
        self._stop = threading.Event()
        self._sampler = threading.Thread(target=self._sample, daemon=True)
        self._sampler.start()
        # The sampler is running: its own thread is in every count from here on.
        self.before = _threads()
        return self

    def _sample(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, _threads())
            self._stop.wait(0.0002)

    def __exit__(self, *exc):
        self._stop.set()
        self._sampler.join()
        self.peak = max(self.peak, _threads())
        return False


def _bound() -> int:
    """Threads a call may add: the pool's helpers (one less than the cores, the caller is a
    worker) and the one Python thread a job may keep to read ahead."""
    return usable_cores()


def _palette_pngs(folder: Path, frames: np.ndarray) -> None:
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    for t, f in enumerate(frames):
        im = Image.fromarray(f, mode="P")
        im.putpalette([v for k in range(256) for v in (k, k, k)])
        im.save(folder / f"{t:05d}.png")


def test_read_frames_threads_1024_starts_what_threads_2_does(tmp_path):
    rng = np.random.default_rng(0)
    _palette_pngs(tmp_path / "three", rng.integers(0, 4, (3, 24, 32), dtype=np.uint8))
    want = read_frames(tmp_path / "three", threads=1)
    with _PeakThreads() as two:
        np.testing.assert_array_equal(read_frames(tmp_path / "three", threads=2), want)
    with _PeakThreads() as many:
        got = read_frames(tmp_path / "three", threads=_core.MAX_THREADS)
    np.testing.assert_array_equal(got, want)
    # Three frames of 768 pixels are decoded on the calling thread.
    assert many.peak <= max(two.peak, many.before), (two.peak, many.peak, many.before)
    # Larger frames: more workers, never more than the cores.
    _palette_pngs(tmp_path / "big", rng.integers(0, 4, (12, 400, 500), dtype=np.uint8))
    with _PeakThreads() as big:
        read_frames(tmp_path / "big", threads=_core.MAX_THREADS)
    assert big.peak <= big.before + _bound(), (big.before, big.peak)


def test_the_pool_never_outgrows_the_cores():
    a = (np.arange(48 * 2**17, dtype=np.uint32) // 1000).reshape(-1, 1024)
    with _PeakThreads() as t:
        for threads in (2, 64, _core.MAX_THREADS):
            assert segconsist.overlap(a, a, threads=threads).n_pixels == a.size
    assert t.peak <= t.before + _bound(), (t.before, t.peak)
    names = []
    for task in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{task}/comm") as fh:
                names.append(fh.read().strip())
        except FileNotFoundError:  # the thread ended while we looked
            pass
    pool = [n for n in names if n.startswith("segconsist")]
    assert len(pool) <= max(usable_cores() - 1, 0), pool


def test_the_boundary_measure_threads_1024(tmp_path):
    from segconsist.compat._davis_boundary import boundary_counts

    rng = np.random.default_rng(1)
    res = list(rng.integers(0, 3, (6, 300, 400), dtype=np.uint8))
    gt = list(rng.integers(0, 3, (6, 300, 400), dtype=np.uint8))
    want = boundary_counts(res, gt, None, [1, 2], [1, 2], 3.0, 1)
    with _PeakThreads() as t:
        got = boundary_counts(res, gt, None, [1, 2], [1, 2], 3.0, _core.MAX_THREADS)
    np.testing.assert_array_equal(got, want)
    assert t.peak <= t.before + _bound(), (t.before, t.peak)
    # The whole DAVIS evaluation too: its decoding, tables and boundaries.
    root, results = tmp_path / "davis", tmp_path / "results"
    (root / "ImageSets" / "2017").mkdir(parents=True)
    (root / "ImageSets" / "2017" / "val.txt").write_text("s\n")
    frames = rng.integers(0, 3, (5, 120, 160), dtype=np.uint8)
    _palette_pngs(root / "Annotations" / "480p" / "s", frames)
    _palette_pngs(results / "s", frames[:, ::-1].copy())
    want = davis.evaluate_semisupervised(results, root, threads=1)
    with _PeakThreads() as t:
        got = davis.evaluate_semisupervised(results, root, threads=_core.MAX_THREADS)
    assert got.metrics == want.metrics
    # the evaluation reads the next sequence on one Python thread while this one counts
    assert t.peak <= t.before + _bound() + 1, (t.before, t.peak)


@pytest.mark.slow
@pytest.mark.skipif(not (HIGHWAY / "mog2").is_dir(), reason="no bundled highway data")
def test_compare_threads_1024_on_300_highway_frames():
    def run(threads):
        return segconsist.compare(
            HIGHWAY / "mog2",
            HIGHWAY / "motion",
            frames=(950, 1250),
            progress=False,
            figures=False,
            threads=threads,
        )

    want = run(2)
    with _PeakThreads() as t:
        got = run(_core.MAX_THREADS)
    np.testing.assert_array_equal(got.frames, want.frames)
    assert got.table.equals(want.table)
    # Decoding and counting on the pool; the job reads ahead on one Python thread.
    assert t.peak <= t.before + _bound() + 1, (t.before, t.peak)
