"""Drop-in for py-ctcmetrics: the Cell Tracking Challenge measures of a CTC-layout sequence.

``evaluate_sequence(res, gt, metrics=None, threads=0)`` and ``evaluate_all(res_root,
gt_root, ...)`` take py-ctcmetrics' arguments and return its dictionaries: the same keys in
the same order, the same values (to rounding; counts exactly), None where it gives None, and
for an invalid result only the requested names, as None, with ``Valid`` 0. Each frame's
contingency table comes from one kernel call on the two masks (decoded in Rust, frames in
parallel on ``threads``); matching, graph edits and scores are computed from the tables and
the lineage files in vectorised numpy.

Conventions, all py-ctcmetrics' (see also docs/ctc.md):

- Match rule: a reference object G is detected by the result object R with
  ``|R ∩ G| > 0.5 |G|`` (at most one per G; a result object may detect several: a merge).
- Masks are the ``*.tif`` files of a folder sorted by name; a mask's position is its frame
  number. A SEG file ``man_seg<T>.tif`` / ``man_seg_<T>.tif`` is compared with result mask
  T; a 3-D frame annotated on slices ``man_seg_<T>_<Z>.tif`` is compared on those slices and
  counts once per slice file.
- Gap links (a parent with one child) are joined into one track for HOTA, MOTA, IDF1, CHOTA,
  MT/ML and FAF only; DET, TRA, LNK, CT, TF, BC and CCA see the tracks as written.
- AOGM and AOGM_0 are floats (the edge-addition weight is 1.5); AOGM_NS ... AOGM_EC are
  integer counts. ``BC`` asks for BC(0) to BC(3); ``BC(i)`` up to max(3, i).
- ``metrics=["SEG"]`` and ``metrics=["CCA"]`` skip the trajectory matching (and the
  validity check), as the reference does.

One difference, on purpose: py-ctcmetrics adds the largest reference label + 1 to the
result labels in the mask's own dtype, so uint8 masks and uint16 labels near 65,535 wrap
around and it reports wrong matches. segconsist counts every label exactly.
"""

from __future__ import annotations

import os
import warnings

from .._tracking import ctc_biology, ctc_identity
from .._tracking.aogm import graph_edits
from .._tracking.ctc_files import read_sequence, seg_entries
from .._tracking.ctc_matching import Detections, detections, merge_gap_links, seg_score
from .._tracking.frames import positions

__all__ = ["ALL_METRICS", "evaluate_all", "evaluate_sequence", "print_results", "store_results"]

#: The measures py-ctcmetrics evaluates by default, in its order (the order of the keys).
ALL_METRICS = [
    "Valid", "CHOTA", "BC", "CT", "CCA", "TF", "SEG", "TRA", "DET", "MOTA",
    "HOTA", "IDF1", "MTML", "FAF", "LNK", "OP_CTB", "OP_CSB", "BIO", "OP_CLB",
]  # fmt: skip

#: The largest tolerance i of BC(i) evaluated when no larger one is asked for.
DEFAULT_MAX_BC = 3


def _threads(threads):
    return None if threads in (0, None) else int(threads)


def evaluate_sequence(res, gt, metrics=None, threads=0) -> dict:
    """The Cell Tracking Challenge measures of one sequence, as py-ctcmetrics gives them.

    Parameters
    ----------
    res : str or path
        The result folder: ``mask*.tif`` and ``res_track.txt``.
    gt : str or path
        The ground-truth folder: ``TRA/man_track*.tif``, ``TRA/man_track.txt`` and
        ``SEG/man_seg*.tif``.
    metrics : list of str, optional
        Names among :data:`ALL_METRICS` (and ``BC(i)``); default all.
    threads : int, default 0
        Decoding and counting threads; 0 for every core this process may use.

    Returns
    -------
    dict
        py-ctcmetrics' keys and values (see the module docstring).

    Raises
    ------
    ValueError
        If the folders do not hold the same number of masks, there are no TRA masks, a
        mask pair differs in shape, or a lineage file is malformed (the message names it).
    FileNotFoundError
        If a folder or a needed lineage file is missing.

    Examples
    --------
    >>> from segconsist.compat.ctc import evaluate_sequence
    >>> scores = evaluate_sequence("BF-C2DL-HSC/01_RES", "BF-C2DL-HSC/01_GT")  # doctest: +SKIP
    >>> scores["TRA"], scores["SEG"], scores["AOGM_FN"]  # doctest: +SKIP
    (0.981..., 0.842..., 12)
    """
    metrics = list(ALL_METRICS if metrics is None else metrics)
    threads = _threads(threads)
    sequence = read_sequence(res, gt)
    trajectory = metrics not in (["SEG"], ["CCA"])
    if trajectory or "CCA" in metrics:
        lineages = [(sequence.reference_tracks, sequence.reference_tracks_path)]
        if not trajectory:  # a missing result lineage is otherwise an invalid result
            lineages.append((sequence.result_tracks, sequence.result_tracks_path))
        for tracks, path in lineages:
            if tracks is None:
                raise FileNotFoundError(f"{path}: no such lineage file")
    found, problems = None, []
    if trajectory:
        found = detections(
            sequence.result_masks,
            sequence.reference_masks,
            volumes=sequence.volumes,
            threads=threads,
        )
        problems = ctc_biology.validity_problems(
            sequence.result_tracks, found, len(sequence.result_masks)
        )
    segmentation = None
    if "SEG" in metrics:
        segmentation = seg_score(
            sequence.result_masks,
            seg_entries(os.path.join(os.fspath(gt), "SEG")),
            volumes=sequence.volumes,
            threads=threads,
        )
    if problems:
        warnings.warn(f"{res}: invalid result: " + "; ".join(problems), UserWarning, stacklevel=2)
        results = dict.fromkeys(metrics)
        results["Valid"] = 0
        return results
    return _scores(sequence, found, segmentation, metrics)


def _bc_tolerances(metrics: list) -> tuple[list, int]:
    """The metrics with ``BC`` added if a ``BC(i)`` is asked for, and the largest i."""
    metrics, largest = list(metrics), DEFAULT_MAX_BC
    for name in list(metrics):
        if name.startswith("BC("):
            try:
                largest = max(largest, int(name[3:-1]))
            except ValueError:
                warnings.warn(f"{name} is not a valid metric identifier", UserWarning, stacklevel=3)
                continue
            if "BC" not in metrics:
                metrics.append("BC")
    return metrics, largest


def _merged(found: Detections, sequence):
    """The detections with gap links joined on both sides, and the joined lineages."""
    ref_labels, ref_new, ref_merged = merge_gap_links(sequence.reference_tracks)
    comp_labels, comp_new, comp_merged = merge_gap_links(sequence.result_tracks)

    def through(labels, new, lineage):
        def relabel(values):
            try:
                return new[positions(labels, values, what="track")]
            except KeyError as error:
                raise ValueError(
                    f"{lineage}: a label of the masks is not a track ({error})"
                ) from None

        return relabel

    joined = found.relabel(
        through(ref_labels, ref_new, sequence.reference_tracks_path),
        through(comp_labels, comp_new, sequence.result_tracks_path),
    )
    return joined, (ref_merged, comp_merged)


def _scores(sequence, found, segmentation, metrics) -> dict:  # noqa: C901 - one key per branch
    """The result dictionary in py-ctcmetrics' key order: the requested names first (None
    until computed), then each measure's extra keys in the order the reference adds them."""
    results = dict.fromkeys(metrics)
    metrics, largest_bc = _bc_tolerances(metrics)
    ref_tracks, comp_tracks = sequence.reference_tracks, sequence.result_tracks
    merged = merged_tracks = matrix = None
    if found is not None and any(
        m in metrics for m in ("CHOTA", "MOTA", "HOTA", "IDF1", "MTML", "FAF")
    ):
        merged, merged_tracks = _merged(found, sequence)
        matrix = ctc_identity.track_matrix(merged)
    edits = None
    if "DET" in metrics or "TRA" in metrics:
        edits = graph_edits(found, ref_tracks, comp_tracks)
    if "Valid" in metrics:
        results["Valid"] = 1
    if "CHOTA" in metrics:
        results.update(ctc_identity.chota(matrix, *merged_tracks))
    if "DET" in metrics:
        results["DET"] = edits.det()
    if "SEG" in metrics:
        results["SEG"] = segmentation
    if "TRA" in metrics:
        results["TRA"] = edits.tra()
        results["AOGM"] = float(edits.aogm)
        results["AOGM_0"] = float(edits.aogm_empty)
        for key in ("NS", "FN", "FP", "ED", "EA", "EC"):
            results[f"AOGM_{key}"] = getattr(edits, key)
    if "LNK" in metrics:
        results["LNK"] = (edits or graph_edits(found, ref_tracks, comp_tracks)).lnk()
    if "DET" in metrics and "SEG" in metrics:
        results["OP_CSB"] = 0.5 * results["SEG"] + 0.5 * results["DET"]
    if "SEG" in metrics and "TRA" in metrics:
        results["OP_CTB"] = 0.5 * results["SEG"] + 0.5 * results["TRA"]
    if "CT" in metrics:
        results["CT"] = ctc_biology.ct(found, ref_tracks, comp_tracks)
    if "TF" in metrics:
        results["TF"] = ctc_biology.tf(found, ref_tracks)
    if "BC" in metrics:
        _division_scores(results, found, ref_tracks, comp_tracks, largest_bc)
    if "CCA" in metrics:
        results["CCA"] = ctc_biology.cca(ref_tracks, comp_tracks)
    if all(m in metrics for m in ("CT", "BC", "CCA", "TF")):
        for i in range(largest_bc + 1):
            results[f"BIO({i})"] = _bio(
                results["CT"], results["TF"], results[f"BC({i})"], results["CCA"]
            )
    if "BIO" in results and "LNK" in results and "BIO(0)" in results:
        for i in range(largest_bc + 1):
            results[f"OP_CLB({i})"] = 0.5 * results["LNK"] + 0.5 * results[f"BIO({i})"]
    if "MOTA" in metrics:
        results.update(ctc_identity.mota(merged))
    if "HOTA" in metrics:
        results.update(ctc_identity.hota(matrix))
    if "IDF1" in metrics:
        results.update(ctc_identity.idf1(matrix))
    if "MTML" in metrics:
        results.update(ctc_identity.mtml(matrix))
    if "FAF" in metrics:
        results.update(ctc_identity.faf(merged))
    return results


def _division_scores(results, found, ref_tracks, comp_tracks, largest: int) -> None:
    matches = ctc_biology.frame_matches(found)
    for i in range(largest + 1):
        tp, fp, fn = ctc_biology.division_counts(found, ref_tracks, comp_tracks, i, matches=matches)
        results.setdefault("gt_divisions", tp + fn)
        results[f"tp_div({i})"] = tp
        results[f"fp_div({i})"] = fp
        results[f"fn_div({i})"] = fn
        results[f"BC({i})"] = ctc_biology.bc(tp, fp, fn)


def _bio(*scores) -> float:
    """BIO: the mean of CT, TF, BC(i) and CCA over those that are defined."""
    defined = [score for score in scores if score is not None]
    return sum(defined) / len(defined)


def evaluate_all(res_root, gt_root, metrics=None, threads=0) -> list:
    """:func:`evaluate_sequence` for every sequence of a challenge folder.

    ``res_root/<challenge>/01_RES`` is compared with ``gt_root/<challenge>/01_GT`` (and 02),
    as py-ctcmetrics pairs them.

    Returns
    -------
    list of [name, dict]
        ``name`` is ``<challenge>_<sequence>``, e.g. ``"Fluo-N2DH-SIM+_01"``.

    Examples
    --------
    >>> rows = evaluate_all("results", "ground_truth", metrics=["DET", "TRA"])  # doctest: +SKIP
    """
    res_root, gt_root = os.fspath(res_root), os.fspath(gt_root)
    challenges = [
        name for name in sorted(os.listdir(res_root)) if os.path.isdir(os.path.join(res_root, name))
    ]
    if not challenges:
        raise ValueError(f"{res_root}: no challenge folders")
    rows, seen = [], set()
    for challenge in challenges:
        folder = os.path.join(res_root, challenge)
        for entry in sorted(os.listdir(folder)):
            sequence = entry[:2]
            if not os.path.isdir(os.path.join(folder, entry)) or sequence not in ("01", "02"):
                continue
            res = os.path.join(folder, sequence + "_RES")
            if res in seen:
                continue
            seen.add(res)
            gt = os.path.join(gt_root, challenge, sequence + "_GT")
            rows.append([f"{challenge}_{sequence}", evaluate_sequence(res, gt, metrics, threads)])
    return rows


def _format(value) -> str:
    return f"{'N/A' if value is None else float(value):.5}"


def print_results(results) -> None:
    """Print ``name: value`` lines (5 significant digits, N/A for None), as ``ctc_evaluate``."""
    if isinstance(results, dict):
        for key, value in results.items():
            print(f"{key}: {_format(value)}")
        return
    for name, scores in results:
        print(name, end=":\t\t")
        print_results(scores)


def store_results(path, results, delimiter: str = ";") -> str:
    """Write the results as ``ctc_evaluate --csv-file`` does (".csv" added if missing).

    Returns
    -------
    str
        The path written.
    """
    path = os.fspath(path)
    if not path.endswith(".csv"):
        path += ".csv"
    if isinstance(results, dict):
        lines = [delimiter.join(results), delimiter.join(str(v) for v in results.values())]
    else:
        lines = ["dataset" + delimiter + delimiter.join(results[0][1])]
        lines += [
            name + delimiter + delimiter.join(str(v) for v in scores.values())
            for name, scores in results
        ]
    with open(path, "w", encoding="utf-8") as handle:
        handle.write("\n".join(lines) + "\n")
    return path
