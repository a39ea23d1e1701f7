"""TrackEval's MOTS evaluation (HOTA, CLEAR, Identity, Count) from label images or its txt.

TrackEval (github.com/JonathonLuiten/TrackEval, ``trackeval`` on PyPI) scores multi-object
tracking and segmentation on KITTI-MOTS and MOTSChallenge from text files of run-length
encoded masks, one sequence after another, with an IoU matrix per frame from pycocotools.
Here the ground truth and the tracker output may also be 16-bit PNG instance maps or label
stacks in memory (KITTI-MOTS encoding: value = class id × 1000 + instance, 0 background,
10000 an ignore region); every frame pair is counted by one kernel call and the measures
work on the overlapping pairs. The numbers, and the CSV files, are TrackEval's.

TrackEval's rules, kept here:

* KITTI-MOTS evaluates ``car`` (class 1) and ``pedestrian`` (2), numbers frames from 0 and
  takes a sequence's length from the seqmap (last frame + 1); MOTSChallenge evaluates
  ``pedestrian`` only, numbers frames from 1 and reads the length from ``seqinfo.ini``;
* a mask's class is its class column (value // 1000 in a label map); other classes are
  never evaluated, but their masks still count for the overlap check;
* the ground truth's class-10 masks are merged into one ignore region per frame; a tracker
  mask of the evaluated class that is not matched to a ground-truth mask at IoU >= 0.5 and
  lies more than half inside that region is dropped before scoring. A tracker's class-10
  masks are ordinary masks of a class nobody evaluates;
* masks of one frame that share pixels, the same id twice in a frame, and a time outside
  the sequence are errors (label maps cannot have the first two);
* ids are renumbered per class in increasing order; masks keep their input order (line
  order, ascending value in a label map), which decides TrackEval's ties in matching.

Different from TrackEval: PNG folders and arrays are accepted; errors are ``ValueError``
(``FileNotFoundError`` for missing files) naming the file, frame or id rather than a
``TrackEvalException`` printed with a traceback; no plots are drawn and nothing is printed.
"""

from __future__ import annotations

import os

from .._shared.threads import resolve_threads
from .._tracking import clear, count, hota, identity
from .._tracking.mots_classes import class_frames
from .._tracking.mots_data import sequence_tables
from ._trackeval_files import benchmark_of, classes_of, layout, write_detailed, write_summary

__all__ = ["METRICS", "evaluate_mots", "evaluate_mots_benchmark"]

#: The measures by TrackEval's names; Count always runs, as in TrackEval.
METRICS = {"HOTA": hota, "CLEAR": clear, "Identity": identity, "Count": count}


def _metric_list(metrics) -> list[str]:
    names = [metrics] if isinstance(metrics, str) else list(metrics)
    for name in names:
        if name not in METRICS:
            raise ValueError(f"metrics must be among {list(METRICS)}, not {name!r}")
    # TrackEval's order: the metrics as given, then Count (its CSV columns follow it).
    return list(dict.fromkeys(name for name in names if name != "Count")) + ["Count"]


def _evaluate(tables, classes: dict, metric_names: list[str]) -> dict:
    results = {}
    for name, class_id in classes.items():
        data = class_frames(tables, class_id)
        results[name] = {metric: METRICS[metric].evaluate(data) for metric in metric_names}
    return results


def evaluate_mots(
    gt,
    tracker,
    *,
    metrics=("HOTA", "CLEAR", "Identity"),
    benchmark: str = "KITTI-MOTS",
    classes=None,
    num_frames: int | None = None,
    threads=None,
) -> dict:
    """TrackEval's MOTS measures of one sequence.

    Parameters
    ----------
    gt, tracker : ndarray, str or path, or list of paths
        Each a (T, H, W) integer label stack (KITTI-MOTS encoding), a folder of 16-bit PNG
        instance maps (taken in name order), a list of PNG files, or a MOTS txt file
        (``time id class height width rle`` per line, TrackEval's own input).
    metrics : sequence of str, default ("HOTA", "CLEAR", "Identity")
        Any of those; ``Count`` is always added, as TrackEval adds it.
    benchmark : {"KITTI-MOTS", "MOTSChallenge"}
        Decides the classes evaluated by default and the number of the first frame in txt
        files (0 and 1).
    classes : sequence of str, optional
        Class names to evaluate (``car``, ``pedestrian``); default the benchmark's.
    num_frames : int, optional
        The sequence length: default the frames of a stack or folder, else one past the last
        time in the txt files (TrackEval takes it from the seqmap).
    threads : int, optional
        Threads for decoding and counting the frames; default every usable core.

    Returns
    -------
    dict
        ``{class: {metric: {field: value}}}``, the fields and values TrackEval puts in
        ``output_res[dataset][tracker][sequence][class][metric]``: HOTA's per-threshold
        fields as arrays over α = 0.05, ..., 0.95, ``HOTA(0)``, ``LocA(0)``,
        ``HOTALocA(0)`` as numbers; CLEAR's and Identity's fields; Count's
        ``Dets``, ``GT_Dets``, ``IDs``, ``GT_IDs``, ``Frames``.

    Raises
    ------
    ValueError
        If the two sides differ in frames or frame size, masks of a txt frame overlap, an id
        appears twice in a frame, a time lies outside the sequence, or a name is unknown.
    FileNotFoundError
        If a file or folder does not exist.

    Examples
    --------
    >>> import numpy as np
    >>> gt = np.zeros((3, 20, 20), np.uint16)
    >>> gt[:, 2:10, 2:10] = 1001                      # a car, id 1001, in every frame
    >>> tracker = gt.copy()
    >>> tracker[2] = np.where(tracker[2] == 1001, 1007, 0)  # its id switches in frame 2
    >>> res = evaluate_mots(gt, tracker)
    >>> res["car"]["CLEAR"]["IDSW"], round(float(res["car"]["HOTA"]["HOTA(0)"]), 4)
    (1, 0.7454)
    """
    bench = benchmark_of(benchmark)
    chosen = classes_of(bench, classes)
    names = _metric_list(metrics)
    tables = sequence_tables(
        gt,
        tracker,
        first_frame=bench.first_frame,
        num_frames=num_frames,
        threads=resolve_threads(threads),
    )
    return _evaluate(tables, chosen, names)


def evaluate_mots_benchmark(
    gt_root,
    trackers_root,
    *,
    benchmark: str = "KITTI-MOTS",
    trackers=None,
    split: str | None = None,
    seqmap_file=None,
    classes=None,
    metrics=("HOTA", "CLEAR", "Identity"),
    write_files: bool = True,
    output_folder=None,
    threads=None,
) -> dict:
    """TrackEval's evaluation of a KITTI-MOTS or MOTSChallenge folder: every tracker, every
    sequence, COMBINED_SEQ, and its summary and detailed files.

    Parameters
    ----------
    gt_root, trackers_root : str or path
        TrackEval's ``GT_FOLDER`` and ``TRACKERS_FOLDER``. KITTI-MOTS:
        ``GT/evaluate_mots.seqmap.<split>``, ``GT/label_02/<seq>.txt``,
        ``TRACKERS/<tracker>/data/<seq>.txt``. MOTSChallenge: ``GT/seqmaps/MOTS-<split>.txt``,
        ``GT/MOTS-<split>/<seq>/{seqinfo.ini,gt/gt.txt}``,
        ``TRACKERS/MOTS-<split>/<tracker>/data/<seq>.txt``. Where a txt file is missing, a
        folder of PNG instance maps at the same path without ``.txt`` is read instead (and,
        for the ground truth, ``GT/instances/<seq>/`` or ``<seq>/instances/``).
    benchmark : {"KITTI-MOTS", "MOTSChallenge"}
    trackers : sequence of str, optional
        Trackers to evaluate; default every folder in the trackers folder.
    split : str, optional
        TrackEval's ``SPLIT_TO_EVAL``: default ``val`` (KITTI-MOTS), ``train`` (MOTSChallenge).
    seqmap_file : str or path, optional
        TrackEval's ``SEQMAP_FILE``.
    classes, metrics, threads
        As in :func:`evaluate_mots`.
    write_files : bool, default True
        Write ``<class>_summary.txt`` and ``<class>_detailed.csv`` into each tracker's
        folder, as TrackEval does (every class, even one without detections).
    output_folder : str or path, optional
        TrackEval's ``OUTPUT_FOLDER``: the files go to ``<output_folder>/<tracker>/``
        instead.

    Returns
    -------
    dict
        ``{tracker: {sequence or "COMBINED_SEQ": {class: {metric: {field: value}}}}}``,
        TrackEval's ``output_res[dataset]``.

    Raises
    ------
    FileNotFoundError
        If the seqmap, a ``seqinfo.ini``, a sequence's ground truth or a tracker's file is
        missing.
    ValueError
        As :func:`evaluate_mots`, the message naming the tracker and sequence.

    Examples
    --------
    >>> from segconsist.compat.trackeval import evaluate_mots_benchmark
    >>> res = evaluate_mots_benchmark("gt/kitti_mots_val", "trk/kitti_mots_val")  # doctest: +SKIP
    >>> res["my_tracker"]["COMBINED_SEQ"]["car"]["HOTA"]["HOTA"].mean()  # doctest: +SKIP
    """
    bench = benchmark_of(benchmark)
    chosen = classes_of(bench, classes)
    names = _metric_list(metrics)
    threads = resolve_threads(threads)
    where = layout(gt_root, trackers_root, bench, split=split, seqmap_file=seqmap_file)
    if not where.sequences:
        raise ValueError(f"the sequence map of {gt_root} lists no sequences")
    if trackers is None:
        trackers = sorted(
            name
            for name in os.listdir(where.trackers_folder)
            if os.path.isdir(os.path.join(where.trackers_folder, name))
        )
    output = {}
    for tracker in trackers:
        per_seq = {}
        for seq in sorted(where.sequences):
            try:
                tables = sequence_tables(
                    where.gt_source(seq),
                    where.tracker_source(tracker, seq),
                    first_frame=bench.first_frame,
                    num_frames=where.sequences[seq],
                    threads=threads,
                )
            except ValueError as error:
                raise ValueError(f"tracker {tracker}, sequence {seq}: {error}") from error
            per_seq[seq] = _evaluate(tables, chosen, names)
        combined = {
            cls: {
                m: METRICS[m].combine_sequences({s: r[cls][m] for s, r in per_seq.items()})
                for m in names
            }
            for cls in chosen
        }
        if write_files:
            folder = (
                where.output_folder(tracker)
                if output_folder is None
                else os.path.join(os.fspath(output_folder), tracker)
            )
            os.makedirs(folder, exist_ok=True)
            for cls in chosen:
                seq_rows = {seq: res[cls] for seq, res in per_seq.items()}
                write_summary(os.path.join(folder, f"{cls}_summary.txt"), combined[cls])
                write_detailed(os.path.join(folder, f"{cls}_detailed.csv"), seq_rows, combined[cls])
        output[tracker] = {**per_seq, "COMBINED_SEQ": combined}
    return output
