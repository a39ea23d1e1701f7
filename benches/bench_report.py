"""The fixed cost of a comparison's outputs: tables, figures, crops and ``report.html``.

Runs the demo's comparison once (CDnet highway ground truth against the bundled motion
segmentation, the options of ``segconsist demo``), then times :meth:`Comparison.report` (the
step the command announces as "writing tables, figures and the report") ``--repeat`` times
into fresh folders and prints the median, the report's size and the machine's load.

Also times the curves alone, one process: a new matplotlib figure per object (laid out and
saved as ``plot_series(..., ax=...)`` does) against one reused :class:`CurveCanvas`.

    python benches/bench_report.py [--repeat 3] [--threads 2] [--no-video]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
try:
    import segconsist
except ImportError:  # a checkout without the package installed
    sys.path.insert(0, str(HERE.parent / "python"))
    import segconsist

from segconsist.cli import DEMO_OPTIONS  # noqa: E402

DATA = HERE.parent / "data" / "highway"


def time_curves(consistency, root: Path) -> None:
    from matplotlib.figure import Figure

    from segconsist.plot import CurveCanvas, plot_series

    objects = [int(obj) for obj in consistency.objects]
    start = time.perf_counter()
    for obj in objects:
        ax = Figure(figsize=(CurveCanvas.WIDTH, CurveCanvas.HEIGHT)).add_subplot()
        plot_series(consistency, obj, weak=True, ax=ax, path=root / "fresh.png")
    fresh = time.perf_counter() - start
    start = time.perf_counter()
    canvas = CurveCanvas(consistency)
    for obj in objects:
        canvas.draw(obj)
        canvas.save(root / "reused.png")
    reused = time.perf_counter() - start
    print(
        f"{len(objects)} curves, one process: a figure each {fresh:.2f} s, one reused canvas "
        f"{reused:.2f} s ({fresh / reused:.1f}x)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-video", action="store_true", help="crops on grey, no --video")
    args = parser.parse_args()
    options = dict(DEMO_OPTIONS, threads=args.threads, progress=False)
    if not args.no_video and (DATA / "input").is_dir():
        options["video"] = DATA / "input"
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        start = time.perf_counter()
        comparison = segconsist.compare(
            DATA / "groundtruth", DATA / "motion", out=root / "run", figures=False, **options
        )
        print(f"comparison (no figures): {time.perf_counter() - start:.1f} s")
        time_curves(comparison.consistency, root)
        times = []
        for k in range(args.repeat):
            start = time.perf_counter()
            comparison.report(root / f"report-{k}", figures=True)
            times.append(time.perf_counter() - start)
        size = (root / "report-0" / "report.html").stat().st_size
    print(
        f"writing tables, figures and the report: median {statistics.median(times):.2f} s "
        f"of {args.repeat} ({', '.join(f'{t:.2f}' for t in times)}); report.html "
        f"{size / 1e6:.1f} MB; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
