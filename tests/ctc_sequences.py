"""Random Cell Tracking Challenge sequences: a ground truth and a result with tracking errors.

Cells are discs (balls in 3-D) that drift, divide and sometimes leave or enter. The ground
truth is written as CTC markers (``TRA``, cells shrunk to 60 %) and segmentations (``SEG``,
the whole cells, on some frames; in 3-D optionally as single annotated slices). The result
starts from the true cells and adds, with the given rates: shape noise, misses (which cut a
track; the rest is linked back as a gap link or not), false positives, splits, merges of
neighbours, identity switches, divisions found a frame late, and daughters linked to a wrong
parent. Lineages are derived from what is painted, so both are valid CTC lineages.

Nothing here knows the measures; the tests compare segconsist with py-ctcmetrics on what it
writes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Errors:
    """Rates of each error of the result (per cell and frame unless said otherwise)."""

    jitter: float = 1.0  # pixels of centre noise
    radius_noise: float = 0.12
    miss: float = 0.03
    false_positive: float = 0.4  # per frame
    split: float = 0.01
    merge: float = 0.05  # per pair of close neighbours and frame
    switch: float = 0.05  # per frame
    late_division: float = 0.3  # per division
    wrong_parent: float = 0.15  # per division
    gap_link: float = 0.5  # share of cut tracks linked back to their first part


@dataclass
class Cell:
    label: int
    centre: np.ndarray
    velocity: np.ndarray
    radius: float
    born: int
    parent: int = 0


@dataclass
class Truth:
    """Per frame, the cells (label, centre, radius), and each label's parent."""

    frames: list = field(default_factory=list)
    parents: dict = field(default_factory=dict)
    divisions: list = field(default_factory=list)  # (mother, daughters, first daughter frame)


def simulate(rng, *, frames: int, shape: tuple, cells: int, divide: float = 0.03) -> Truth:
    """Cells moving and dividing in a box of ``shape`` (2-D or 3-D) for ``frames`` frames."""
    shape = np.asarray(shape, float)
    ndim = len(shape)
    scale = float(
        np.sqrt(np.prod(shape) / max(cells, 1))
        if ndim == 2
        else np.cbrt(np.prod(shape) / max(cells, 1))
    )
    base_radius = max(2.5, 0.28 * scale)
    truth, next_label, alive = Truth(), 1, []

    def new_cell(t, centre=None, parent=0):
        nonlocal next_label
        if centre is None:
            centre = rng.uniform(base_radius, shape - base_radius)
        cell = Cell(
            next_label,
            centre,
            rng.normal(0, 0.6, ndim),
            base_radius * rng.uniform(0.8, 1.2),
            t,
            parent,
        )
        truth.parents[next_label] = parent
        next_label += 1
        return cell

    alive = [new_cell(0) for _ in range(cells)]
    for t in range(frames):
        if t:
            survivors = []
            for cell in alive:
                cell.centre = np.clip(
                    cell.centre + cell.velocity + rng.normal(0, 0.4, ndim),
                    cell.radius,
                    shape - cell.radius,
                )
                if t - cell.born > 4 and rng.random() < divide and len(alive) < 2 * cells:
                    offset = rng.normal(0, 1, ndim)
                    offset *= 0.9 * cell.radius / np.linalg.norm(offset)
                    daughters = [
                        new_cell(
                            t, np.clip(cell.centre + s * offset, 1, shape - 1), parent=cell.label
                        )
                        for s in (1, -1)
                    ]
                    truth.divisions.append((cell.label, [d.label for d in daughters], t))
                    survivors += daughters
                elif rng.random() > 0.005:
                    survivors.append(cell)
            if rng.random() < 0.1:
                survivors.append(new_cell(t))
            alive = survivors
        truth.frames.append([(c.label, c.centre.copy(), c.radius) for c in alive])
    return truth


def _paint(image, centre, radius, value, half=None):
    """Paint a disc/ball (or one half of it, split along the first axis) into ``image``."""
    lo = np.maximum(np.floor(centre - radius).astype(int), 0)
    hi = np.minimum(np.ceil(centre + radius).astype(int) + 1, image.shape)
    if np.any(hi <= lo):
        return
    grids = np.ogrid[tuple(slice(a, b) for a, b in zip(lo, hi))]
    inside = sum((g - c) ** 2 for g, c in zip(grids, centre)) <= radius**2
    if half is not None:
        along = grids[0] - centre[0]
        inside = inside & ((along < 0) if half == 0 else (along >= 0))
    view = image[tuple(slice(a, b) for a, b in zip(lo, hi))]
    view[inside] = value


def _lineage(painted: list, parents: dict, rng, gap_link: float):
    """Relabel what was painted so every track is contiguous; returns (relabel per frame,
    tracks rows). A label seen in separate runs of frames becomes one track per run, the
    later runs linked to the earlier one (a gap link) with probability ``gap_link``."""
    frames_of: dict = {}
    for t, labels in enumerate(painted):
        for label in labels:
            frames_of.setdefault(label, []).append(t)
    next_label = max(list(frames_of) + list(parents) + [0]) + 1
    relabel = [dict() for _ in painted]
    last_run, rows, first_runs = {}, [], []
    for label in sorted(frames_of, key=lambda lab: (frames_of[lab][0], lab)):
        ts = frames_of[label]
        runs = np.split(np.asarray(ts), np.flatnonzero(np.diff(ts) > 1) + 1)
        previous = None
        for k, run in enumerate(runs):
            new = label if k == 0 else next_label
            next_label += k > 0
            if k == 0:
                first_runs.append(len(rows))
                parent = parents.get(label, 0)
            else:
                parent = previous if rng.random() < gap_link else 0
            rows.append([new, int(run[0]), int(run[-1]), parent])
            for t in run.tolist():
                relabel[t][label] = new
            previous = new
        last_run[label] = previous
    # A daughter's parent is the last run of its mother (0 if the mother was never painted).
    for i in first_runs:
        rows[i][3] = last_run.get(rows[i][3], 0)
    ends = {row[0]: row[2] for row in rows}
    for row in rows:
        if row[3] and ends[row[3]] >= row[1]:
            row[3] = 0
    return relabel, np.asarray(rows, np.int64).reshape(-1, 4)


def _result_objects(truth: Truth, rng, errors: Errors, ndim: int):
    """The result's objects per frame: (label, centre, radius, half) with result labels."""
    n_labels = max(truth.parents) + 1
    ids = rng.permutation(np.arange(1, n_labels + 1))
    ids = dict(enumerate(ids.tolist()))  # true label -> result label, changed by switches
    next_label = n_labels + 1
    late = {d: m for m, ds, _ in truth.divisions if rng.random() < errors.late_division for d in ds}
    first_frame: dict = {}
    for t, cells in enumerate(truth.frames):
        for label, _, _ in cells:
            first_frame.setdefault(label, t)
    frames, fp_tracks = [], []
    for t, cells in enumerate(truth.frames):
        if len(cells) > 1 and rng.random() < errors.switch:
            a, b = rng.choice(len(cells), 2, replace=False)
            la, lb = cells[a][0], cells[b][0]
            ids[la], ids[lb] = ids[lb], ids[la]
        objects, merged_away = [], set()
        for label, centre, radius in cells:
            if label in merged_away or rng.random() < errors.miss:
                continue
            centre = centre + rng.normal(0, errors.jitter, ndim)
            radius = radius * (1 + rng.normal(0, errors.radius_noise))
            mother = late.get(label)
            if mother is not None and first_frame[label] == t:
                # Found a frame late: the mother's label covers the first daughter; the other
                # daughter is not segmented yet.
                sisters = [d for m, ds, _ in truth.divisions if m == mother for d in ds]
                if label == sisters[0]:
                    objects.append((ids[mother], centre, radius, None))
                continue
            if rng.random() < errors.split:
                objects.append((ids[label], centre, radius, 0))
                objects.append((next_label, centre, radius, 1))
                next_label += 1
                continue
            for other, other_centre, other_radius in cells:
                if (
                    other > label
                    and other not in merged_away
                    and rng.random() < errors.merge
                    and np.linalg.norm(other_centre - centre) < 1.3 * (radius + other_radius)
                ):
                    merged_away.add(other)
                    objects.append((ids[label], other_centre, other_radius, None))
                    break
            objects.append((ids[label], centre, radius, None))
        for track in fp_tracks:
            if track[2] > 0:
                objects.append((track[0], track[1], track[3], None))
                track[2] -= 1
        if rng.random() < errors.false_positive:
            fp_tracks.append([next_label, rng.uniform(5, 40, ndim), 2, 3.0])
            next_label += 1
        frames.append(objects)
    parents = {ids[d]: ids[m] for m, ds, _ in truth.divisions for d in ds}
    return frames, parents


def _write(folder, name, image):
    import tifffile

    os.makedirs(folder, exist_ok=True)
    tifffile.imwrite(os.path.join(folder, name), image)


def _rewire_parents(tracks, rng, rate: float):
    """Link some daughters to a wrong (but valid: ended earlier) parent."""
    for row in tracks:
        if row[3] and rng.random() < rate:
            earlier = tracks[(tracks[:, 2] < row[1]) & (tracks[:, 0] != row[3])]
            if len(earlier):
                row[3] = earlier[rng.integers(len(earlier)), 0]


def write_sequence(
    root,
    *,
    seed: int = 0,
    frames: int = 12,
    shape: tuple = (96, 96),
    cells: int = 12,
    errors: Errors | None = None,
    dtype=np.uint16,
    label_offset: int = 0,
    seg_every: int = 3,
    seg_slices: bool = False,
    digits: int = 3,
):
    """Write ``root/01_GT`` and ``root/01_RES`` in the CTC layout; returns their paths.

    ``label_offset`` is added to every label (to test large labels); ``seg_slices`` writes 3-D
    SEG frames as two annotated slices ``man_seg_T_Z.tif`` instead of the whole volume.
    """
    rng = np.random.default_rng(seed)
    errors = Errors() if errors is None else errors
    truth = simulate(rng, frames=frames, shape=shape, cells=cells)
    ndim = len(shape)
    gt, res = os.path.join(root, "01_GT"), os.path.join(root, "01_RES")

    def paint_all(objects_per_frame, scale):
        images, painted = [], []
        for objects in objects_per_frame:
            image = np.zeros(shape, np.int64)
            for label, centre, radius, *half in objects:
                _paint(image, centre, radius * scale, label, half[0] if half else None)
            images.append(image)
            painted.append(sorted(set(np.unique(image).tolist()) - {0}))
        return images, painted

    true_objects = [[(lab, c, r, None) for lab, c, r in cells] for cells in truth.frames]
    markers, painted = paint_all(true_objects, 0.6)
    relabel, gt_tracks = _lineage(painted, truth.parents, rng, gap_link=1.0)
    cells_full, _ = paint_all(true_objects, 1.0)
    fmt = f"{{:0{digits}d}}"
    for t, (marker, full) in enumerate(zip(markers, cells_full)):
        lut = relabel[t]
        marker = _apply(marker, lut) + (marker > 0) * label_offset
        _write(os.path.join(gt, "TRA"), f"man_track{fmt.format(t)}.tif", marker.astype(dtype))
        if t % seg_every == 0:
            full = (full + (full > 0) * label_offset).astype(dtype)
            if seg_slices and ndim == 3:
                for z in (shape[0] // 3, 2 * shape[0] // 3):
                    _write(
                        os.path.join(gt, "SEG"),
                        f"man_seg_{fmt.format(t)}_{fmt.format(z)}.tif",
                        full[z],
                    )
            else:
                _write(os.path.join(gt, "SEG"), f"man_seg{fmt.format(t)}.tif", full)
    _write_tracks(os.path.join(gt, "TRA", "man_track.txt"), gt_tracks, label_offset)

    objects, parents = _result_objects(truth, rng, errors, ndim)
    images, painted = paint_all(objects, 1.0)
    relabel, res_tracks = _lineage(painted, parents, rng, gap_link=errors.gap_link)
    _rewire_parents(res_tracks, rng, errors.wrong_parent)
    for t, image in enumerate(images):
        image = _apply(image, relabel[t])
        image = image + (image > 0) * label_offset
        _write(res, f"mask{fmt.format(t)}.tif", image.astype(dtype))
    _write_tracks(os.path.join(res, "res_track.txt"), res_tracks, label_offset)
    return res, gt


def _apply(image, lut: dict) -> np.ndarray:
    table = np.zeros(int(image.max()) + 1, np.int64)
    for old, new in lut.items():
        table[old] = new
    return table[image]


def _write_tracks(path, tracks, offset: int):
    rows = tracks.copy()
    rows[:, 0] += offset
    rows[rows[:, 3] > 0, 3] += offset
    with open(path, "w", encoding="utf-8") as handle:
        for row in rows.tolist():
            handle.write(" ".join(str(v) for v in row) + "\n")
