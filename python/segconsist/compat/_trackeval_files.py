"""TrackEval's MOTS folders and output files: seqmaps, sequence lengths, summary and details.

The layouts are those of TrackEval's ``KittiMOTS`` and ``MOTSChallenge`` datasets; the two
output files are written as its ``write_summary_results`` and ``write_detailed_results``
write them (the same csv module calls, so the same bytes).
"""

from __future__ import annotations

import configparser
import csv
import os
from dataclasses import dataclass

import numpy as np

from .._tracking import clear, count, hota, identity

#: The fields of each metric in TrackEval's summary file, and its float / integer fields.
_SUMMARY_FIELDS = {
    "HOTA": hota.FLOAT_ARRAY_FIELDS + hota.FLOAT_FIELDS,
    "CLEAR": clear.FLOAT_FIELDS[:9] + clear.INTEGER_FIELDS[:8],
    "Identity": identity.FIELDS,
    "Count": count.FIELDS,
}
_FLOAT_FIELDS = {
    "HOTA": hota.FLOAT_FIELDS,
    "CLEAR": clear.FLOAT_FIELDS,
    "Identity": identity.FLOAT_FIELDS,
    "Count": [],
}
_INTEGER_FIELDS = {
    "HOTA": [],
    "CLEAR": clear.INTEGER_FIELDS,
    "Identity": identity.INTEGER_FIELDS,
    "Count": count.FIELDS,
}
_ARRAY_FIELDS = {"HOTA": hota.FLOAT_ARRAY_FIELDS + hota.INTEGER_ARRAY_FIELDS}
#: The order TrackEval puts the summary's fields in.
_SUMMARY_ORDER = [
    "HOTA",
    "DetA",
    "AssA",
    "DetRe",
    "DetPr",
    "AssRe",
    "AssPr",
    "LocA",
    "OWTA",
    "HOTA(0)",
    "LocA(0)",
    "HOTALocA(0)",
    "MOTA",
    "MOTP",
    "MODA",
    "CLR_Re",
    "CLR_Pr",
    "MTR",
    "PTR",
    "MLR",
    "CLR_TP",
    "CLR_FN",
    "CLR_FP",
    "IDSW",
    "MT",
    "PT",
    "ML",
    "Frag",
    "sMOTA",
    "IDF1",
    "IDR",
    "IDP",
    "IDTP",
    "IDFN",
    "IDFP",
    "Dets",
    "GT_Dets",
    "IDs",
    "GT_IDs",
]


@dataclass(frozen=True)
class Benchmark:
    """What differs between KITTI-MOTS and MOTSChallenge."""

    name: str
    classes: dict  # evaluated class name -> class id
    first_frame: int
    default_split: str


BENCHMARKS = {
    "KITTI-MOTS": Benchmark("KITTI-MOTS", {"car": 1, "pedestrian": 2}, 0, "val"),
    "MOTSChallenge": Benchmark("MOTSChallenge", {"pedestrian": 2}, 1, "train"),
}


def benchmark_of(name: str) -> Benchmark:
    if name not in BENCHMARKS:
        raise ValueError(f"benchmark must be one of {sorted(BENCHMARKS)}, not {name!r}")
    return BENCHMARKS[name]


def classes_of(bench: Benchmark, classes) -> dict:
    """The evaluated classes (names to ids), TrackEval's defaults when ``classes`` is None."""
    if classes is None:
        return dict(bench.classes)
    chosen = {}
    for name in [classes] if isinstance(classes, str) else classes:
        if name.lower() not in bench.classes:
            raise ValueError(
                f"{bench.name} evaluates the classes {list(bench.classes)}, not {name!r}"
            )
        chosen[name.lower()] = bench.classes[name.lower()]
    return chosen


@dataclass(frozen=True)
class Layout:
    """Where a benchmark's files are: sequences and lengths, ground truth, trackers, output."""

    sequences: dict  # name -> number of frames
    gt_folder: str
    trackers_folder: str
    bench: Benchmark

    def gt_source(self, seq: str):
        if self.bench.name == "KITTI-MOTS":
            txt = os.path.join(self.gt_folder, "label_02", f"{seq}.txt")
            pngs = [txt[:-4], os.path.join(self.gt_folder, "instances", seq)]
        else:
            txt = os.path.join(self.gt_folder, seq, "gt", "gt.txt")
            pngs = [txt[:-4], os.path.join(self.gt_folder, seq, "instances")]
        return _existing(txt, pngs, f"ground truth of sequence {seq}")

    def tracker_source(self, tracker: str, seq: str):
        txt = os.path.join(self.trackers_folder, tracker, "data", f"{seq}.txt")
        return _existing(txt, [txt[:-4]], f"tracker {tracker}, sequence {seq}")

    def output_folder(self, tracker: str) -> str:
        return os.path.join(self.trackers_folder, tracker)


def _existing(txt: str, folders: list, what: str) -> str:
    if os.path.isfile(txt):
        return txt
    for folder in folders:
        if os.path.isdir(folder):
            return folder
    raise FileNotFoundError(f"{what}: neither {txt} nor a PNG folder {' or '.join(folders)}")


def layout(gt_root, trackers_root, bench: Benchmark, *, split=None, seqmap_file=None) -> Layout:
    """Read the sequence map (and ``seqinfo.ini`` files) as TrackEval's dataset does."""
    gt_root, trackers_root = os.fspath(gt_root), os.fspath(trackers_root)
    split = split or bench.default_split
    if bench.name == "KITTI-MOTS":
        seqmap = seqmap_file or os.path.join(gt_root, f"evaluate_mots.seqmap.{split}")
        sequences = {}
        for fields in _seqmap_rows(seqmap, delimiter=None):
            if len(fields) >= 4:
                sequences[f"{int(fields[0]):04d}"] = int(fields[3]) + 1
        return Layout(sequences, gt_root, trackers_root, bench)
    gt_folder = os.path.join(gt_root, f"MOTS-{split}")
    seqmap = seqmap_file or os.path.join(gt_root, "seqmaps", f"MOTS-{split}.txt")
    sequences = {}
    for i, fields in enumerate(_seqmap_rows(seqmap, delimiter=",")):
        if i == 0 or not fields or fields[0] == "":
            continue
        ini = os.path.join(gt_folder, fields[0], "seqinfo.ini")
        if not os.path.isfile(ini):
            raise FileNotFoundError(f"sequence {fields[0]} has no {ini}")
        parser = configparser.ConfigParser()
        parser.read(ini)
        sequences[fields[0]] = int(parser["Sequence"]["seqLength"])
    return Layout(sequences, gt_folder, os.path.join(trackers_root, f"MOTS-{split}"), bench)


def _seqmap_rows(path: str, *, delimiter):
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no sequence map {path}")
    with open(path, newline="") as f:
        if delimiter is None:
            return [line.split() for line in f]
        return list(csv.reader(f, delimiter=delimiter))


def _summary_value(metric: str, field: str, value) -> str:
    if metric in _ARRAY_FIELDS and field in _ARRAY_FIELDS[metric]:
        return f"{100 * np.mean(value):1.5g}"
    if field in _FLOAT_FIELDS[metric]:
        return f"{100 * float(value):1.5g}"
    return f"{int(value):d}"


def write_summary(path: str, combined: dict) -> None:
    """``<class>_summary.txt``: the COMBINED_SEQ summary fields of every metric."""
    values = {}
    for metric, fields in combined.items():
        for field in _SUMMARY_FIELDS[metric]:
            values[field] = _summary_value(metric, field, fields[field])
    ordered = [f for f in _SUMMARY_ORDER if f in values] + [
        f for f in values if f not in _SUMMARY_ORDER
    ]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, delimiter=" ")
        writer.writerow(ordered)
        writer.writerow([values[field] for field in ordered])


def _detailed_columns(metric: str, fields: dict | None):
    names = list(_FLOAT_FIELDS[metric]) + list(_INTEGER_FIELDS[metric])
    values = None if fields is None else [fields[name] for name in names]
    for field in _ARRAY_FIELDS.get(metric, []):
        labels = [int(100 * x) for x in hota.ALPHAS]
        names += [f"{field}___{alpha}" for alpha in labels] + [f"{field}___AUC"]
        if values is not None:
            values += [fields[field][i] for i in range(len(labels))] + [np.mean(fields[field])]
    return names, values


def write_detailed(path: str, per_seq: dict, combined: dict) -> None:
    """``<class>_detailed.csv``: every field of every metric, per sequence and COMBINED."""
    metrics = list(combined)
    header = ["seq"] + sum((_detailed_columns(m, None)[0] for m in metrics), [])
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for seq in sorted(per_seq):
            writer.writerow(
                [seq] + sum((_detailed_columns(m, per_seq[seq][m])[1] for m in metrics), [])
            )
        writer.writerow(
            ["COMBINED"] + sum((_detailed_columns(m, combined[m])[1] for m in metrics), [])
        )
