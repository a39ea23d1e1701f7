"""segconsist.compat against the originals, on the same inputs, as ratios.

Inputs:

* traffic-like frames from ``synthetic.traffic_frames`` (A: vehicles, B: motion
  segments), scored frame by frame;
* 1024 x 1024 uint32 images with about 3,000 instances each (discs; the prediction is
  the truth shifted by 2 pixels with 2 % of its pixels dropped);
* a dataset of such images for ``matching_dataset``;
* for ``stardist.matching``, also 1024 x 1024 uint32 images of about 3,000 labels painted
  on 4 x 4 blocks (each label on ~22 scattered blocks; the prediction is the truth shifted
  by 2 pixels with 2 % of its pixels dropped), ~70,000 overlapping pairs in one large
  component of the overlap graph: the case where the assignment dominates.

Each timing is the median of at least ``--repeat`` runs, ours and theirs interleaved
(originals that take more than ``--slow`` seconds a run are run once). An original that
is not installed is skipped; cellpose is imported with a stand-in for torch, which
``cellpose.metrics`` does not use
(see ``parity_cellpose.py``). The DAVIS code is not on PyPI: ``db_eval_iou`` is timed
against its formula written in numpy.

    python benches/bench_compat.py                 # the full table (a few minutes on 2 cores)
    python benches/bench_compat.py --quick         # smaller inputs, to try it out
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import statistics
import sys
import time
import types
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def instances(rng, size=1024, n=3000, dtype=np.uint32):
    img = np.zeros((size, size), dtype)
    ys, xs, rs = rng.integers(0, size, n), rng.integers(0, size, n), rng.integers(5, 12, n)
    for k in range(n):
        y, x, r = ys[k], xs[k], rs[k]
        y0, y1, x0, x1 = max(y - r, 0), min(y + r + 1, size), max(x - r, 0), min(x + r + 1, size)
        yy, xx = np.ogrid[y0:y1, x0:x1]
        img[y0:y1, x0:x1][(yy - y) ** 2 + (xx - x) ** 2 <= r * r] = k + 1
    return img


def prediction(rng, truth):
    pred = np.roll(truth, 2, axis=1)
    pred[rng.random(truth.shape) < 0.02] = 0
    return pred


def block_labels(rng, size=1024, n=3000, block=4, dtype=np.uint32):
    grid = rng.integers(1, n + 1, (size // block, size // block))
    return np.kron(grid, np.ones((block, block), np.int64)).astype(dtype)


def _once(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def timed_pair(theirs, ours, repeat, slow, budget=1.0):
    """Medians of interleaved runs (theirs, ours, theirs, ...), so that load from other
    processes falls on both alike. A side whose run is shorter than budget / repeat is run
    more often (up to 25 times); an original slower than `slow` seconds is run once."""
    t_theirs, t_ours = [_once(theirs)], [_once(ours)]
    n_theirs = (
        1 if t_theirs[0] > slow else max(repeat, min(25, int(budget / max(t_theirs[0], 1e-9))))
    )
    n_ours = max(repeat, min(25, int(budget / max(t_ours[0], 1e-9))))
    for k in range(1, max(n_theirs, n_ours)):
        if k < n_theirs:
            t_theirs.append(_once(theirs))
        if k < n_ours:
            t_ours.append(_once(ours))
    return statistics.median(t_theirs), len(t_theirs), statistics.median(t_ours), len(t_ours)


def optional(module):
    try:
        return importlib.import_module(module)
    except ImportError:
        return None


def cellpose_metrics():
    if importlib.util.find_spec("cellpose") is None:
        return None
    if importlib.util.find_spec("torch") is None:
        stand_in = types.ModuleType("torch")
        stand_in.__version__ = "not installed"
        sys.modules["torch"] = stand_in
    return optional("cellpose.metrics")


def davis_formula(annotation, segmentation):
    inters = np.sum(annotation.astype(bool) & segmentation.astype(bool), axis=(-2, -1))
    union = np.sum(annotation.astype(bool) | segmentation.astype(bool), axis=(-2, -1))
    with np.errstate(invalid="ignore", divide="ignore"):
        j = inters / union
    j[union == 0] = 1
    return j


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--slow", type=float, default=20.0, help="run an original once if one run takes longer"
    )
    parser.add_argument("--frames", type=int, default=200, help="traffic frames")
    parser.add_argument(
        "--dataset", type=int, default=100, help="images in the matching_dataset input"
    )
    parser.add_argument(
        "--quick", action="store_true", help="20 frames, a 10-image dataset, 1 repeat"
    )
    parser.add_argument(
        "--no-coco-encode",
        action="store_true",
        help="skip pycocotools (its RLE encoding takes ~40 s)",
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.dataset, args.repeat = 20, 10, 1

    from segconsist.compat import cellpose as our_cp
    from segconsist.compat import coco as our_coco
    from segconsist.compat import davis as our_davis
    from segconsist.compat import skimage as our_sk
    from segconsist.compat import sklearn as our_skl
    from segconsist.compat import stardist as our_sd

    sk = optional("skimage.metrics")
    skl = optional("sklearn.metrics.cluster")
    sdm = optional("stardist.matching")
    cpm = cellpose_metrics()
    coco_mask = None if args.no_coco_encode else optional("pycocotools.mask")

    from synthetic import traffic_frames

    traffic_a, traffic_b = traffic_frames(n_frames=args.frames)
    rng = np.random.default_rng(0)
    big_true = instances(rng)
    big_pred = prediction(rng, big_true)
    n_inst = len(np.unique(big_true)) - 1

    rows = []

    def bench(function, inputs, ours, theirs, note=""):
        if theirs is None:
            rows.append((function, inputs, None, None, None, "original not installed"))
            return
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            theirs()  # warm-up (numba compiles here)
            ours()
            t_theirs, n_theirs, t_ours, n_ours = timed_pair(theirs, ours, args.repeat, args.slow)
        rows.append((function, inputs, t_theirs, t_ours, (n_theirs, n_ours), note))
        print(
            f"  {function:<38} {inputs:<26} {t_theirs * 1e3:10.1f} ms {t_ours * 1e3:9.1f} ms "
            f"{t_theirs / t_ours:7.1f}x",
            flush=True,
        )

    def per_frame(fn):
        return lambda: [fn(a, b) for a, b in zip(traffic_a, traffic_b)]

    traffic = f"traffic {args.frames}x576x768"
    big = f"1024² uint32, {n_inst} inst."
    print(f"inputs: {traffic}; {big}; dataset of {args.dataset}")

    if sk is not None:
        for name, ours, theirs in [
            ("skimage.contingency_table", our_sk.contingency_table, sk.contingency_table),
            (
                "skimage.variation_of_information",
                our_sk.variation_of_information,
                sk.variation_of_information,
            ),
            ("skimage.adapted_rand_error", our_sk.adapted_rand_error, sk.adapted_rand_error),
        ]:
            bench(name, traffic, per_frame(ours), per_frame(theirs))
            bench(
                name,
                big,
                lambda o=ours: o(big_true, big_pred),
                lambda t=theirs: t(big_true, big_pred),
            )
    else:
        bench("skimage.*", "-", None, None)

    if skl is not None:
        flat_t, flat_p = big_true.ravel(), big_pred.ravel()
        bench(
            "sklearn.contingency_matrix",
            traffic,
            per_frame(lambda a, b: our_skl.contingency_matrix(a.ravel(), b.ravel())),
            per_frame(lambda a, b: skl.contingency_matrix(a.ravel(), b.ravel())),
        )
        bench(
            "sklearn.contingency_matrix",
            big,
            lambda: our_skl.contingency_matrix(flat_t, flat_p),
            lambda: skl.contingency_matrix(flat_t, flat_p),
        )
        bench(
            "sklearn.contingency_matrix(sparse)",
            big,
            lambda: our_skl.contingency_matrix(flat_t, flat_p, sparse=True),
            lambda: skl.contingency_matrix(flat_t, flat_p, sparse=True),
        )
    else:
        bench("sklearn.contingency_matrix", "-", None, None)

    if sdm is not None:
        bench("stardist.matching", traffic, per_frame(our_sd.matching), per_frame(sdm.matching))
        bench(
            "stardist.matching",
            big,
            lambda: our_sd.matching(big_true, big_pred),
            lambda: sdm.matching(big_true, big_pred),
        )
        bench(
            "stardist.matching(thresh=0.7)",
            big,
            lambda: our_sd.matching(big_true, big_pred, thresh=0.7),
            lambda: sdm.matching(big_true, big_pred, thresh=0.7),
        )
        block_rng = np.random.default_rng(2)
        block_true = block_labels(block_rng)
        block_pred = prediction(block_rng, block_true)
        blocks = "1024² 4×4 blocks, 3000 labels"
        for thresh in (0.5, 0.7):
            bench(
                f"stardist.matching(thresh={thresh})",
                blocks,
                lambda t=thresh: our_sd.matching(block_true, block_pred, thresh=t),
                lambda t=thresh: sdm.matching(block_true, block_pred, thresh=t),
            )
        bench(
            "stardist.matching(3 thresholds)",
            big,
            lambda: our_sd.matching(big_true, big_pred, thresh=(0.3, 0.5, 0.7)),
            lambda: sdm.matching(big_true, big_pred, thresh=(0.3, 0.5, 0.7)),
        )
        data_rng = np.random.default_rng(1)
        data_true = [instances(data_rng) for _ in range(args.dataset)]
        data_pred = [prediction(data_rng, t) for t in data_true]
        bench(
            "stardist.matching_dataset",
            f"{args.dataset} x 1024², ~3000 inst.",
            lambda: our_sd.matching_dataset(data_true, data_pred, show_progress=False),
            lambda: sdm.matching_dataset(data_true, data_pred, show_progress=False),
        )
        del data_true, data_pred
    else:
        bench("stardist.matching", "-", None, None)

    if cpm is not None:
        bench(
            "cellpose.average_precision",
            big,
            lambda: our_cp.average_precision(big_true, big_pred),
            lambda: cpm.average_precision(big_true, big_pred),
        )
        bench(
            "cellpose.mask_ious",
            big,
            lambda: our_cp.mask_ious(big_true, big_pred),
            lambda: cpm.mask_ious(big_true, big_pred),
        )
        bench(
            "cellpose.aggregated_jaccard_index",
            big,
            lambda: our_cp.aggregated_jaccard_index([big_true], [big_pred]),
            lambda: cpm.aggregated_jaccard_index([big_true], [big_pred]),
        )
    else:
        bench("cellpose.*", "-", None, None)

    binary_a, binary_b = traffic_a > 0, traffic_b > 1
    bench(
        "davis.db_eval_iou (vs its numpy formula)",
        traffic,
        lambda: our_davis.db_eval_iou(binary_a, binary_b),
        lambda: davis_formula(binary_a, binary_b),
    )

    if coco_mask is not None:
        ids_t = np.unique(big_true[big_true != 0])
        ids_p = np.unique(big_pred[big_pred != 0])

        def encode(labels, ids):
            return [
                coco_mask.encode(np.asfortranarray((labels == i).astype(np.uint8))) for i in ids
            ]

        t0 = time.perf_counter()
        rle_t, rle_p = encode(big_true, ids_t), encode(big_pred, ids_p)
        t_encode = time.perf_counter() - t0
        crowd = np.zeros(len(ids_t), np.uint8)
        bench(
            "pycocotools.mask.iou (RLEs given)",
            big,
            lambda: our_coco.iou(big_pred, big_true, crowd),
            lambda: coco_mask.iou(rle_p, rle_t, crowd),
        )
        rows.append(("  + encoding the masks to RLE", big, t_encode, None, (1, 0), "once"))
        print(f"  encoding {len(ids_t) + len(ids_p)} masks to RLE took {t_encode:.1f} s (once)")
    else:
        bench("pycocotools.mask.iou", "-", None, None)

    print()
    print("| function | input | original | segconsist.compat | speed-up |")
    print("|---|---|---:|---:|---:|")
    for function, inputs, t_theirs, t_ours, runs, note in rows:
        if t_theirs is None:
            print(f"| {function} | {inputs} | – | – | {note} |")
        elif t_ours is None:
            print(f"| {function} | {inputs} | {t_theirs * 1e3:.0f} ms | – | {note} |")
        else:
            runs_note = " (original: 1 run)" if runs[0] == 1 else ""
            print(
                f"| {function} | {inputs} | {t_theirs * 1e3:.1f} ms | {t_ours * 1e3:.1f} ms | "
                f"{t_theirs / t_ours:.1f}×{runs_note} |"
            )
    print(
        f"\nmedians of interleaved runs (at least {args.repeat} each, more for fast ones); "
        f"numpy {np.__version__}; python {sys.version.split()[0]}"
    )


if __name__ == "__main__":
    main()
