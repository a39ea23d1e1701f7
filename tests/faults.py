"""Run the ``segconsist`` command (or ``segconsist.compare``) with a fault injected.

``python tests/faults.py [FAULT ...] -- ARGS`` monkeypatches the job, then runs
``segconsist.cli.main(ARGS)`` and exits with its status. The faults, each counted in this
process only:

- ``--stop-after N``: Ctrl-C (KeyboardInterrupt) right after the N-th chunk is written;
- ``--crash-after N``: SIGKILL after the N+1-th chunk's temporary file is written, before it
  is renamed into place (so N chunks are whole);
- ``--chunk-delay S``: sleep S seconds after each chunk (time for a test to send a signal);
- ``--curve-delay S``: sleep S seconds before drawing each consistency curve;
- ``--pool-min-curves N``: draw the curves in worker processes from N curves on (the job
  forks workers only for many curves, more than a small test makes).

The production code has no hooks for these; the tests reach the same points by patching.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

_SLOW_CURVE: dict = {}


def slow_curve(job):
    """report._draw_curve after a pause (module level: the curve workers unpickle it)."""
    time.sleep(_SLOW_CURVE["delay"])
    return _SLOW_CURVE["draw"](job)


def install(
    *, stop_after=None, crash_after=None, chunk_delay=None, curve_delay=None, pool_min_curves=None
) -> None:
    """Patch segconsist's journal (and report) in this process."""
    from segconsist import report
    from segconsist._job import journal as _journal

    written = {"chunks": 0, "saves": 0}
    write_chunk = _journal.OutputFolder.write_chunk
    save_arrays = _journal.save_arrays
    draw_curve = report._draw_curve

    def patched_write_chunk(self, *args, **kwargs):
        write_chunk(self, *args, **kwargs)
        written["chunks"] += 1
        if stop_after is not None and written["chunks"] >= stop_after:
            raise KeyboardInterrupt
        if chunk_delay:
            time.sleep(chunk_delay)

    def patched_save_arrays(path, arrays):
        save_arrays(path, arrays)
        written["saves"] += 1
        if crash_after is not None and written["saves"] > crash_after:
            os.kill(os.getpid(), signal.SIGKILL)

    _journal.OutputFolder.write_chunk = patched_write_chunk
    _journal.save_arrays = patched_save_arrays
    if curve_delay:
        _SLOW_CURVE.update(delay=curve_delay, draw=draw_curve)
        report._draw_curve = slow_curve
    if pool_min_curves is not None:
        report.POOL_MIN_CURVES = pool_min_curves


def main(argv: list[str]) -> int:
    split = argv.index("--") if "--" in argv else len(argv)
    parser = argparse.ArgumentParser(prog="faults.py")
    parser.add_argument("--stop-after", type=int)
    parser.add_argument("--crash-after", type=int)
    parser.add_argument("--chunk-delay", type=float)
    parser.add_argument("--curve-delay", type=float)
    parser.add_argument("--pool-min-curves", type=int)
    faults = parser.parse_args(argv[:split])
    # A process started with SIGINT ignored keeps it ignored (Python installs its handler only
    # where the disposition is the default); a shell gives a command the default, so do we,
    # whatever the test process that started this one did with its own.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    install(**vars(faults))
    from segconsist import cli

    return cli.main(argv[split + 1 :])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
