"""segconsist.compat.cellpose against the real cellpose, on demand.

cellpose depends on PyTorch, too heavy for CI, but ``cellpose.metrics`` itself never
uses it: the package only imports torch for its version string. So by default this
script installs cellpose *without* its dependencies (plus the two small ones its
``utils`` module imports, fastremap and fill-voids), puts a stand-in ``torch`` module
in ``sys.modules`` if torch is absent, and compares. ``--full`` installs cellpose with
all its dependencies instead.

    python benches/parity_cellpose.py            # prints one line per check, exits 1 on a mismatch
    python benches/parity_cellpose.py --full     # real torch too (large download)
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import subprocess
import sys
import types
import warnings
from pathlib import Path

import numpy as np

CDNET = (
    Path(__file__).resolve().parent.parent.parent
    / "shared"
    / "data"
    / "cdnet2014_highway"
    / "groundtruth"
)


def load_cellpose_metrics(full: bool):
    if importlib.util.find_spec("cellpose") is None:
        cmd = [sys.executable, "-m", "pip", "install", "-q"]
        cmd += ["cellpose"] if full else ["--no-deps", "cellpose", "fastremap", "fill-voids"]
        print("installing:", " ".join(cmd[3:]), flush=True)
        subprocess.run(cmd, check=True)
    try:
        importlib.import_module("torch")
    except ImportError:
        stand_in = types.ModuleType("torch")
        stand_in.__version__ = "not installed (cellpose.metrics does not use it)"
        sys.modules["torch"] = stand_in
    from importlib.metadata import version

    import cellpose.metrics as metrics

    return metrics, version("cellpose")


def discs(rng, shape, n, rmax=9, first=1):
    img = np.zeros(shape, np.int32)
    yy, xx = np.ogrid[: shape[0], : shape[1]]
    for k in range(n):
        y, x, r = rng.integers(0, shape[0]), rng.integers(0, shape[1]), rng.integers(1, rmax)
        img[(yy - y) ** 2 + (xx - x) ** 2 <= r * r] = first + k
    return img


def cases(seed=0):
    rng = np.random.default_rng(seed)
    for i in range(60):
        shape = ((32, 48), (64, 64), (100, 80))[i % 3]
        true = discs(rng, shape, int(rng.integers(0, 40)))
        if i % 2:
            pred = np.roll(true, int(rng.integers(-3, 4)), axis=1)
            pred[rng.random(shape) < 0.05] = 0
        else:
            pred = discs(rng, shape, int(rng.integers(0, 40)), first=int(rng.integers(1, 20)))
        yield f"random {i}", true, pred
    empty = np.zeros((8, 8), np.int32)
    full = np.ones((8, 8), np.int32)
    full[:, 5:] = 2
    yield "two empty", empty, empty
    yield "empty true", empty, full
    yield "empty pred", full, empty
    yield "no background", full, full
    if CDNET.is_dir():
        from PIL import Image
        from scipy import ndimage

        files = sorted(CDNET.glob("*.png"))[900:1000:10]
        frames = []
        for f in files:
            with Image.open(f) as im:
                frames.append(ndimage.label(np.array(im) == 255)[0].astype(np.int32))
        for k in range(len(frames) - 1):
            yield f"cdnet {k}", frames[k], frames[k + 1]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--full", action="store_true", help="install cellpose with all its dependencies"
    )
    args = parser.parse_args(argv)
    metrics, cellpose_version = load_cellpose_metrics(args.full)
    from segconsist.compat import cellpose as ours

    print(f"cellpose {cellpose_version}")
    thresholds = [0.0, 0.1, 0.5, 0.75, 0.9, 1.0]
    checked = mismatched = 0
    for name, true, pred in cases():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            want = metrics.average_precision(true, pred, threshold=thresholds)
            got = ours.average_precision(true, pred, threshold=thresholds)
            same_ap = all(
                w.dtype == g.dtype and np.array_equal(w, g, equal_nan=True)
                for w, g in zip(want, got)
            )
            want_aji = metrics.aggregated_jaccard_index([true], [pred])
            got_aji = ours.aggregated_jaccard_index([true], [pred])
            same_aji = np.array_equal(want_aji, got_aji, equal_nan=True)
            w_iout, w_preds = metrics.mask_ious(true, pred)
            g_iout, g_preds = ours.mask_ious(true, pred)
        # pairs with overlap must agree; zero-overlap fillers are the solver's choice
        overlapping = w_iout > 0
        same_ious = (
            np.array_equal(w_iout, g_iout)
            and np.array_equal(w_preds[overlapping], g_preds[overlapping])
            and np.array_equal(w_preds > 0, g_preds > 0)
        )
        ok = same_ap and same_aji and same_ious
        checked += 1
        mismatched += not ok
        if not ok:
            print(
                f"MISMATCH {name}: average_precision {same_ap}, aji {same_aji}, mask_ious "
                f"{same_ious}"
            )
    print(f"{checked - mismatched} passed, {mismatched} failed")
    return 1 if mismatched else 0


if __name__ == "__main__":
    sys.exit(main())
