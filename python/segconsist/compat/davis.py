"""The DAVIS 2017 evaluation: region similarity J, boundary accuracy F, both protocols.

The DAVIS evaluation code (github.com/davisvideochallenge/davis2017-evaluation,
``davis2017/metrics.py``, ``evaluation.py``, ``davis.py``, ``results.py``, ``utils.py``
and ``evaluation_method.py``) is not on PyPI; its conventions are reproduced from
reading it, and the numbers are checked against a reference that follows it (with
OpenCV and scikit-image) in the tests.

* ``db_eval_iou``: masks are binarised with ``astype(bool)``; J is
  ``|A ∩ S| / |A ∪ S|`` over the pixels that are not void, summed over the last two
  axes; where the union is empty J is 1 (a plain ``1`` for 2-D input);
* ``f_measure`` / ``db_eval_boundary``: each mask, with its void pixels set to
  background, becomes a one-pixel boundary map: pixel (y, x) is on the boundary when
  the 2×2 block starting there is not uniform (so the boundary lies half a pixel
  toward the origin), on the last row when its right neighbour differs, on the last
  column when the pixel below differs, and the bottom-right pixel never is. Both maps
  are dilated by ``skimage.morphology.disk(r)`` (``cv2.dilate``), ``r = bound_th`` when
  ``bound_th >= 1`` and ``ceil(bound_th · ‖(H, W)‖)`` otherwise (8 pixels at 480×854).
  Precision is the share of the result's boundary pixels inside the truth's dilation,
  recall the reverse, F their harmonic mean. An empty result boundary gives precision
  1 and recall 0, an empty truth boundary precision 0 and recall 1, both empty 1 and
  1; F is 0 when precision + recall is 0;
* ``db_statistics``: mean ``M = nanmean(v)``, recall ``R = nanmean(v > 0.5)``, decay
  ``D = nanmean(first quarter) - nanmean(last quarter)`` with the quarters' bounds
  ``round(linspace(1, n, 5) + 1e-10) - 1`` cast to ``uint8`` and each quarter
  including its right bound;
* the protocols (:func:`evaluate_semisupervised`, :func:`evaluate_unsupervised`):
  sequences are the lines of ``ImageSets/<year>/<set>.txt`` (year 2019 for the
  unsupervised test-dev and test-challenge sets, 2017 otherwise); ground-truth frames
  are the sorted ``*.png`` of ``Annotations/<resolution>/<sequence>``
  (``Annotations_unsupervised`` for the unsupervised task), read as palette indices,
  255 is void and set to 0; the objects are ids 1..max of the *first* frame; results
  are ``<results>/<sequence>/<frame id>.png`` and their proposals ids 1..max over the
  sequence. Semi-supervised: result id k is object k, the first and last frames are
  not scored, a result with fewer ids is padded with empty masks and one with more is
  an error, void pixels are *not* excluded (the official code passes ``None``).
  Unsupervised: at most 20 proposals, padded with empty ones up to the number of
  objects, void pixels excluded from J and F, and proposals assigned to objects by
  ``linear_sum_assignment`` on the mean over frames of (J + F) / 2. Per object, J and
  F are summarised by ``db_statistics``; the global table is the mean over all
  objects of the set, ``J&F-Mean`` the mean of ``J-Mean`` and ``F-Mean``; the CSV
  files ``global_results-<set>.csv`` and ``per-sequence_results-<set>.csv`` are
  written by pandas with ``float_format="%.3f"``.

Where the official code differs: it lists frames from ``JPEGImages`` and stops
(``sys.exit``) on a missing result frame or an id out of range; here frames come from
the annotation folder, and bad input raises an error that names the sequence, frame
and file. No full-frame dilation is computed: one raster pass per image finds the
boundary pixels of every object at once, each object's boundary is dilated by the disk
as bit rows over its bounding box plus the radius, and a pair's count is one bit test
per boundary pixel of the other (in Rust, frames in parallel, the GIL released).

Quirks of the original, matched by default, and the keyword that corrects each:

* :func:`evaluate_sequence` (J only, one sequence) follows an earlier release of the
  code, which never excludes void pixels: it sets 255 to 0 before it looks for 255
  in the (by then boolean) masks. ``ignore_void=True`` excludes the pixels that are
  255 in the ground truth, as ``db_eval_iou``'s ``void_pixels`` intends. Its
  unsupervised assignment uses J alone, as DAVIS run with ``metric=('J',)``;
* the decay's bin bounds are cast to ``uint8``, so they wrap around for sequences of
  more than 256 scored frames. ``uint8_bins=False`` keeps them exact;
* in the unsupervised task, per-object results come out in proposal order, so
  ``M_per_object["<seq>_<k>"]`` belongs to the k-th assigned pair, not necessarily
  to object k (the means over objects are unaffected). Kept as is.

The original's ``db_eval_iou`` calls ``astype(np.bool)``, which fails on numpy 1.24 to
1.26 (the alias was removed in 1.24 and restored in 2.0); this one works on any numpy.
"""

from __future__ import annotations

import os
import warnings
from collections import namedtuple
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .. import _core
from .. import overlap_frames as _overlap_frames
from .._shared.threads import resolve_threads, usable_cores
from ._davis_boundary import (
    BOUND_TH,
    boundary_counts,
    check_frames,
    db_eval_boundary,
    disk_radius,
    disk_rows,
    f_from_counts,
    f_measure,
)

__all__ = [
    "db_eval_iou",
    "db_eval_boundary",
    "f_measure",
    "db_statistics",
    "evaluate_semisupervised",
    "evaluate_unsupervised",
    "DavisEvaluation",
    "evaluate_sequence",
    "SequenceJ",
]

VOID_LABEL = 255
MAX_PROPOSALS = 20

SequenceJ = namedtuple("SequenceJ", ["J", "frame_ids", "M", "R", "D", "M_per_object"])
SequenceJ.__doc__ = """Region similarity of one sequence.

Attributes
----------
J : ndarray of float64, shape (n_objects, n_frames)
    J per object per scored frame.
frame_ids : list of str
    The scored frames' ids (file stems).
M, R, D : ndarray of float64, shape (n_objects,)
    Mean, recall and decay per object.
M_per_object : dict
    ``"<sequence>_<k>"`` to M, as in DAVIS's ``metrics_res['J']``.
"""


def db_eval_iou(annotation, segmentation, void_pixels=None):
    """Region similarity J (Jaccard index) of binary masks, DAVIS conventions.

    Parameters
    ----------
    annotation : ndarray
        Ground-truth mask(s), shape (..., H, W); non-zero is foreground.
    segmentation : ndarray
        Segmentation mask(s) of the same shape.
    void_pixels : ndarray, optional
        Mask of the same shape; non-zero pixels are not counted.

    Returns
    -------
    float or ndarray of float64
        J per mask (shape ``annotation.shape[:-2]``); 1 where the union is empty (the
        Python int ``1`` for a single 2-D mask, as in DAVIS).

    Raises
    ------
    ValueError
        If the shapes differ, the masks have fewer than two dimensions, or a frame has
        no pixels (height or width 0).

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.metrics.db_eval_iou``.
    .. [2] J. Pont-Tuset et al., "The 2017 DAVIS Challenge on Video Object
       Segmentation", arXiv:1704.00675 (2017).

    Examples
    --------
    >>> a = np.zeros((4, 4), bool); a[:2] = True
    >>> float(db_eval_iou(a, np.roll(a, 1, axis=0)))
    0.3333333333333333
    """
    annotation = np.asarray(annotation)
    segmentation = np.asarray(segmentation)
    if annotation.shape != segmentation.shape:
        raise ValueError(
            f"Annotation({annotation.shape}) and segmentation:{segmentation.shape} dimensions do "
            "not match."
        )
    check_frames(annotation.shape)
    if void_pixels is not None:
        void_pixels = np.asarray(void_pixels)
        if void_pixels.shape != annotation.shape:
            raise ValueError(
                f"Annotation({annotation.shape}) and void pixels:{void_pixels.shape} dimensions "
                "do not match."
            )
    lead = annotation.shape[:-2]
    frame = annotation.shape[-2:]
    a = annotation.astype(bool, copy=False).reshape((-1, *frame))
    s = segmentation.astype(bool, copy=False).reshape((-1, *frame))
    mask = None if void_pixels is None else ~void_pixels.astype(bool).reshape((-1, *frame))
    inters, union = _inter_union(a, s, mask)
    if not lead:
        inter0, union0 = inters[0], union[0]
        return 1 if union0 == 0 else inter0 / union0
    with np.errstate(invalid="ignore", divide="ignore"):
        j = inters / union
    j[union == 0] = 1
    return j.reshape(lead)


def _inter_union(a, s, mask):
    """Per frame: pixels foreground in both, and in either (counted pixels only)."""
    n = len(a)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    fo = _overlap_frames(a, s, mask=mask)
    frames = fo.frames
    both = (fo.pairs_a != 0) & (fo.pairs_b != 0)
    neither = (fo.pairs_a == 0) & (fo.pairs_b == 0)
    counted = np.bincount(frames, weights=fo.intersections, minlength=n).astype(np.int64)
    inters = np.bincount(frames[both], weights=fo.intersections[both], minlength=n).astype(np.int64)
    background = np.bincount(
        frames[neither], weights=fo.intersections[neither], minlength=n
    ).astype(np.int64)
    return inters, counted - background


def db_statistics(per_frame_values, *, uint8_bins=True):
    """Mean, recall and decay of per-frame values, DAVIS conventions.

    Parameters
    ----------
    per_frame_values : ndarray of float
        One value per frame (nan for frames to skip).
    uint8_bins : bool, optional
        DAVIS casts the decay's bin bounds to ``uint8``, which wraps around past 256
        frames. ``True`` (default) keeps that; ``False`` uses exact bounds.

    Returns
    -------
    M, R, D : float
        ``nanmean(v)``, ``nanmean(v > 0.5)``, and the mean of the first quarter minus
        that of the last quarter.

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.utils.db_statistics``.
    """
    values = np.asarray(per_frame_values)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        mean = np.nanmean(values)
        recall = np.nanmean(values > 0.5)
    n_bins = 4
    bounds = np.round(np.linspace(1, len(values), n_bins + 1) + 1e-10) - 1
    bounds = bounds.astype(np.uint8) if uint8_bins else bounds.astype(np.int64)
    with np.errstate(over="ignore"):  # uint8 bounds of fewer than 1 frame wrap, as in DAVIS
        bins = [values[bounds[i] : bounds[i + 1] + 1] for i in range(n_bins)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        decay = np.nanmean(bins[0]) - np.nanmean(bins[n_bins - 1])
    return mean, recall, decay


def _read_png(path):
    from PIL import Image

    with Image.open(path) as im:
        return np.array(im)


def _pair_j(res, gt, n_res, n_gt, void=None, threads=None):
    """J[r, g, t] of result id r+1 against ground-truth id g+1 in frame t.

    One contingency table per frame pair gives every (result id, ground-truth id)
    pair at once. A pair absent from both images of a frame has J = 1, as in
    ``db_eval_iou``. ``res`` and ``gt`` are (T, H, W) stacks or lists of frames,
    ``void`` None or bool frames of the pixels not to count.
    """
    n_frames = len(gt)
    mask = None if void is None else [~v for v in void]
    fo = _overlap_frames(res, gt, mask=mask, threads=threads)
    area_res = np.zeros((n_frames, n_res + 1), np.int64)
    area_gt = np.zeros((n_frames, n_gt + 1), np.int64)
    for area, labels, areas, frames in (
        (area_res, fo.labels_a, fo.areas_a, fo.label_frames_a),
        (area_gt, fo.labels_b, fo.areas_b, fo.label_frames_b),
    ):
        keep = (labels >= 1) & (labels < area.shape[1])
        area[frames[keep], labels[keep].astype(np.int64)] = areas[keep]
    inter = np.zeros((n_frames, n_res + 1, n_gt + 1), np.int64)
    pa, pb = fo.pairs_a, fo.pairs_b
    both = (pa >= 1) & (pa <= n_res) & (pb >= 1) & (pb <= n_gt)
    inter[fo.frames[both], pa[both].astype(np.int64), pb[both].astype(np.int64)] = fo.intersections[
        both
    ]
    inter = inter[:, 1:, 1:]
    j = _jaccard(inter, area_res[:, 1:, None] + area_gt[:, None, 1:] - inter)
    return np.ascontiguousarray(j.transpose(1, 2, 0))


def _jaccard(inter: np.ndarray, union: np.ndarray) -> np.ndarray:
    """J from pixel counts: 1 where the union is empty (a pair absent from both images)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        j = inter / union
    j[union == 0] = 1
    return j


def evaluate_sequence(
    gt_dir,
    res_dir,
    *,
    task="semi-supervised",
    ignore_void=False,
    uint8_bins=True,
    sequence=None,
):
    """J per object and frame, and its mean, recall and decay, for one DAVIS sequence.

    Parameters
    ----------
    gt_dir : str or path
        Folder of the ground-truth palette PNGs of the sequence (DAVIS's
        ``Annotations/480p/<sequence>`` or ``Annotations_unsupervised/...``).
    res_dir : str or path
        Folder of the results, one ``<frame id>.png`` per ground-truth frame.
    task : {"semi-supervised", "unsupervised"}, optional
        Semi-supervised scores result id k against object k and skips the first and
        last frames; unsupervised assigns up to 20 proposals to the objects.
    ignore_void : bool, optional
        Exclude pixels that are 255 in the ground truth (DAVIS's evaluation never does).
    uint8_bins : bool, optional
        As in :func:`db_statistics`.
    sequence : str, optional
        Name used in ``M_per_object`` (default: the name of ``gt_dir``).

    Returns
    -------
    SequenceJ
        ``J`` (n_objects, n_scored_frames), ``frame_ids``, per-object ``M``, ``R``,
        ``D``, and ``M_per_object``.

    Raises
    ------
    FileNotFoundError
        If the ground-truth folder has no PNG or a result frame is missing.
    ValueError
        If a result holds an id above the number of objects (semi-supervised), more
        than 20 proposals (unsupervised), or frames of another size.

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.evaluation.DAVISEvaluation`` (J only).
    """
    if task not in ("semi-supervised", "unsupervised"):
        raise ValueError(f"task must be 'semi-supervised' or 'unsupervised', got {task!r}")
    gt_dir, res_dir = os.fspath(gt_dir), os.fspath(res_dir)
    names = sorted(f for f in os.listdir(gt_dir) if f.endswith(".png"))
    if not names:
        raise FileNotFoundError(f"no .png ground-truth frames in {gt_dir}")
    frame_ids = [os.path.splitext(f)[0] for f in names]
    gt = [_read_png(os.path.join(gt_dir, f)) for f in names]
    void = [g == VOID_LABEL for g in gt] if ignore_void else None
    gt = [np.where(g == VOID_LABEL, 0, g) for g in gt]
    n_objects = int(gt[0].max())
    if task == "semi-supervised":
        gt, frame_ids = gt[1:-1], frame_ids[1:-1]
        void = None if void is None else void[1:-1]

    res = []
    for fid, g in zip(frame_ids, gt):
        path = os.path.join(res_dir, f"{fid}.png")
        if not os.path.isfile(path):
            raise FileNotFoundError(
                f"{sequence or os.path.basename(gt_dir)} frame {fid} not found: {path}"
            )
        r = _read_png(path)
        if r.shape != g.shape:
            raise ValueError(f"result frame {path} is {r.shape}, ground truth {g.shape}")
        res.append(r)
    n_res = int(max((int(r.max()) for r in res), default=0))

    if task == "semi-supervised":
        if n_res > n_objects:
            raise ValueError(
                f"a result PNG of {res_dir} holds id {n_res}, higher than the number of objects "
                f"({n_objects})"
            )
        full = _pair_j(res, gt, n_objects, n_objects, void)
        j = full[np.arange(n_objects), np.arange(n_objects)]
    else:
        if n_res > MAX_PROPOSALS:
            raise ValueError(
                f"a result PNG of {res_dir} holds id {n_res}, more than {MAX_PROPOSALS} proposals"
            )
        n_prop = max(n_res, n_objects)  # DAVIS pads missing proposals with empty masks
        full = _pair_j(res, gt, n_prop, n_objects, void)
        from scipy.optimize import linear_sum_assignment

        prop_ind, obj_ind = linear_sum_assignment(-np.mean(full, axis=2))
        j = full[prop_ind, obj_ind]

    stats = [db_statistics(j[k], uint8_bins=uint8_bins) for k in range(len(j))]
    m = np.array([s[0] for s in stats], np.float64)
    r = np.array([s[1] for s in stats], np.float64)
    d = np.array([s[2] for s in stats], np.float64)
    name = sequence if sequence is not None else os.path.basename(os.path.normpath(gt_dir))
    per_object = {f"{name}_{k + 1}": s[0] for k, s in enumerate(stats)}
    return SequenceJ(j, frame_ids, m, r, d, per_object)


# --------------------------------------------------------------------------- protocols


class DavisEvaluation:
    """The result of a DAVIS evaluation over a set of sequences.

    Attributes
    ----------
    task : str
        ``"semi-supervised"`` or ``"unsupervised"``.
    gt_set : str
        The set evaluated (``"val"``, ...), used in the CSV file names.
    metrics : dict
        As DAVIS's ``DAVISEvaluation.evaluate``: ``metrics["J"]`` and ``metrics["F"]``
        each hold lists ``"M"``, ``"R"``, ``"D"`` (one entry per object, sequence after
        sequence) and ``"M_per_object"`` (``"<sequence>_<k>"`` to M).
    per_frame : dict
        Sequence name to ``(frame_ids, J, F)``, J and F of shape (n_objects, n_frames):
        the scored frames' values from which the statistics come.
    """

    def __init__(self, task: str, gt_set: str, metrics: dict, per_frame: dict):
        self.task = task
        self.gt_set = gt_set
        self.metrics = metrics
        self.per_frame = per_frame

    def __repr__(self) -> str:
        n = len(self.metrics["J"]["M"])
        return (
            f"DavisEvaluation({self.task}, set {self.gt_set!r}, {len(self.per_frame)} sequences, "
            f"{n} objects)"
        )

    def global_values(self) -> np.ndarray:
        """J&F-Mean, J-Mean, J-Recall, J-Decay, F-Mean, F-Recall, F-Decay (float64)."""
        j, f = self.metrics["J"], self.metrics["F"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", category=RuntimeWarning)
            final_mean = (np.mean(j["M"]) + np.mean(f["M"])) / 2.0
            return np.array(
                [
                    final_mean,
                    np.mean(j["M"]),
                    np.mean(j["R"]),
                    np.mean(j["D"]),
                    np.mean(f["M"]),
                    np.mean(f["R"]),
                    np.mean(f["D"]),
                ]
            )

    @property
    def global_results(self):
        """The official global table: one row, columns J&F-Mean … F-Decay (pandas)."""
        pd = _pandas()
        return pd.DataFrame(self.global_values()[None, :], columns=GLOBAL_COLUMNS)

    @property
    def per_sequence_results(self):
        """The official per-object table: columns Sequence, J-Mean, F-Mean (pandas)."""
        pd = _pandas()
        names = list(self.metrics["J"]["M_per_object"])
        j = [self.metrics["J"]["M_per_object"][k] for k in names]
        f = [self.metrics["F"]["M_per_object"][k] for k in names]
        return pd.DataFrame(list(zip(names, j, f)), columns=["Sequence", "J-Mean", "F-Mean"])

    def csv_names(self) -> tuple[str, str]:
        """The official file names (``global_results-<set>.csv``, ``per-sequence_results-…``)."""
        return f"global_results-{self.gt_set}.csv", f"per-sequence_results-{self.gt_set}.csv"

    def write_csv(self, folder) -> tuple[str, str]:
        """Write both official CSV files into `folder` (each replaced whole, never half-written).

        Returns
        -------
        (str, str)
            The paths of the global and the per-sequence file.
        """
        folder = os.fspath(folder)
        os.makedirs(folder, exist_ok=True)
        paths = []
        for name, table in zip(self.csv_names(), (self.global_results, self.per_sequence_results)):
            path = os.path.join(folder, name)
            tmp = f"{path}.part"
            try:
                with open(tmp, "w", newline="") as fh:
                    table.to_csv(fh, index=False, float_format="%.3f")
                os.replace(tmp, path)
            except OSError as err:
                raise OSError(f"cannot write {path}: {err}") from err
            finally:
                if os.path.exists(tmp):
                    os.remove(tmp)
            paths.append(path)
        return paths[0], paths[1]


GLOBAL_COLUMNS = ["J&F-Mean", "J-Mean", "J-Recall", "J-Decay", "F-Mean", "F-Recall", "F-Decay"]


def _pandas():
    try:
        import pandas
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError("the DAVIS tables need pandas: pip install 'segconsist[pandas]'") from err
    return pandas


def _label_png(path: str, what: str) -> np.ndarray:
    """One PNG of object ids (palette indices or grey levels) as a 2-D array."""
    try:
        from PIL import Image
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "DAVIS PNGs are read with pillow: pip install segconsist[compat]"
        ) from err
    try:
        with Image.open(path) as im:
            mode = im.mode
            im.load()
            arr = _pixels(im)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} not found: {path}") from None
    except OSError as err:
        raise ValueError(f"{what} {path} is not a readable image: {err}") from None
    if arr.ndim != 2:
        raise ValueError(
            f"{what} {path} is a {mode} image of shape {arr.shape}; DAVIS masks are palette "
            "or grey-level PNGs holding one object id per pixel"
        )
    return arr


#: The PNG signature and, at byte 25, the colour type in the IHDR chunk that must follow it.
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR"
_COLOUR_TYPE_AT = 25
#: Grey levels (0) and palette indices (3): the PNGs whose pixels are object ids as they are.
_ID_COLOUR_TYPES = (0, 3)


def _holds_ids(path: str) -> bool:
    """Whether ``path`` starts as a grey-level or palette PNG.

    The Rust decoder also takes grey saved as RGB or grey+alpha (as one grey channel), which
    Pillow gives as several channels and :func:`_label_png` refuses: those, and anything
    that is not a PNG, are left to Pillow so that every file reads as it always has.
    """
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        head = os.read(fd, _COLOUR_TYPE_AT + 1)
    except OSError:
        return False
    finally:
        os.close(fd)
    return (
        len(head) > _COLOUR_TYPE_AT
        and head.startswith(_PNG_SIGNATURE)
        and head[_COLOUR_TYPE_AT] in _ID_COLOUR_TYPES
    )


def _label_pngs(paths: list[str], whats: list[str], threads: int, pool=None):
    """The PNGs of object ids at ``paths``, each as :func:`_label_png` reads it: a (T, H, W)
    stack, or a list of frames.

    Decoded by the Rust decoder into one stack, on up to ``threads`` threads, when every
    file is a grey-level or palette PNG of one size (a stack is also what the tables and the
    boundary measure take fastest); any other file, or any error, sends the whole list
    through :func:`_label_png` (on ``pool`` if given), whose arrays are the same and whose
    messages name the file and the problem.
    """
    if paths and all(_holds_ids(p) for p in paths):
        try:
            return _core.decode_frames(paths, [None] * len(paths), whats, threads)
        except (ValueError, NotImplementedError):
            pass

    def one(k):
        return _label_png(paths[k], whats[k])

    indices = range(len(paths))
    return list(pool.map(one, indices) if pool is not None else map(one, indices))


def _largest_id(frames) -> int:
    """The largest id in a (T, H, W) stack (one pass) or a list of frames; 0 for none."""
    if isinstance(frames, np.ndarray):
        return int(frames.max()) if frames.size else 0
    return max((int(f.max()) for f in frames), default=0)


def _pixels(im) -> np.ndarray:
    """A decoded Pillow image as an array, the same values as ``np.array(im)``.

    ``np.array`` goes through ``tobytes`` and costs three times the decoding itself;
    one-byte images are taken through Pillow's Arrow export (zero-copy) when pyarrow
    is there, else from one ``tobytes`` buffer.
    """
    if im.mode not in ("P", "L"):
        return np.array(im)
    w, h = im.size
    try:
        import pyarrow
    except ImportError:
        return np.frombuffer(im.tobytes(), np.uint8).reshape(h, w)
    try:
        flat = pyarrow.array(im).to_numpy(zero_copy_only=True)
    except (TypeError, ValueError, AttributeError, pyarrow.ArrowException):
        return np.frombuffer(im.tobytes(), np.uint8).reshape(h, w)
    return flat.reshape(h, w)


def _frame_id(name: str) -> str:
    # DAVIS names a frame by its file name with every dot-separated suffix part joined
    return "".join(name.split(".")[:-1])


def _sequence_list(davis_root: str, task: str, gt_set: str, sequences) -> list[str]:
    if not os.path.isdir(davis_root):
        raise FileNotFoundError(f"DAVIS root not found: {davis_root}")
    if sequences is not None:
        names = [sequences] if isinstance(sequences, str) else [str(s) for s in sequences]
        return names
    year = "2019" if task == "unsupervised" and gt_set in ("test-dev", "test-challenge") else "2017"
    listing = os.path.join(davis_root, "ImageSets", year, f"{gt_set}.txt")
    if not os.path.isfile(listing):
        raise FileNotFoundError(f"the sequence list of set {gt_set!r} is not there: {listing}")
    with open(listing) as fh:
        return [line.strip() for line in fh if line.strip()]


class _Reader:
    """Reads a sequence's ground truth and results, PNGs decoded in parallel by the Rust
    decoder (or by Pillow on a thread pool, for files it does not take)."""

    def __init__(self, davis_root, results_dir, task, resolution, threads):
        folder = "Annotations" if task == "semi-supervised" else "Annotations_unsupervised"
        self.gt_root = os.path.join(davis_root, folder, resolution)
        if not os.path.isdir(self.gt_root):
            raise FileNotFoundError(
                f"the {task} annotations are not there: {self.gt_root} (DAVIS layout: "
                f"{folder}/{resolution}/<sequence>/*.png)"
            )
        self.results_dir = results_dir
        self.task = task
        self.threads = threads
        # Pillow's workers, for files the Rust decoder leaves to it: no more than the cores.
        workers = min(threads, usable_cores())
        self.pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None

    def _read(self, paths, whats):
        return _label_pngs(paths, whats, self.threads, self.pool)

    def close(self):
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)

    def _annotations(self, seq: str) -> tuple[str, list[str]]:
        """The sequence's annotation folder and its sorted PNG names."""
        gt_dir = os.path.join(self.gt_root, seq)
        try:
            names = sorted(f for f in os.listdir(gt_dir) if f.endswith(".png") and f[0] != ".")
        except FileNotFoundError:
            raise FileNotFoundError(f"sequence {seq}: no annotation folder {gt_dir}") from None
        if not names:
            raise FileNotFoundError(f"sequence {seq}: no .png annotations in {gt_dir}")
        return gt_dir, names

    def sequence(self, seq: str) -> _Sequence:
        """The sequence's scored frames: counted already (:meth:`_counted`) where it can be,
        else decoded for :func:`_score_frames`."""
        gt_dir, names = self._annotations(seq)
        if self.task == "semi-supervised":
            counted = self._counted(seq, gt_dir, names)
            if counted is not None:
                return counted
        paths = [os.path.join(gt_dir, f) for f in names]
        gt = self._read(paths, [f"sequence {seq}: annotation"] * len(paths))
        for p, g in zip(paths, gt):
            if g.shape != gt[0].shape:
                raise ValueError(
                    f"sequence {seq}: annotation {p} is {g.shape}, the first frame {gt[0].shape}"
                )
        # Void pixels (255) are no object: DAVIS sets them to 0, which changes no
        # object's mask, so only the first frame's count and the void masks need them.
        n_objects = _object_count(gt[0])
        if n_objects >= VOID_LABEL:  # ids past 255 (16-bit PNGs): object 255 is void
            gt = [np.where(g == VOID_LABEL, 0, g) for g in gt]
        frame_ids = [_frame_id(f) for f in names]
        if self.task == "semi-supervised":
            gt, void, frame_ids = gt[1:-1], None, frame_ids[1:-1]
        else:
            void = [g == VOID_LABEL for g in gt]

        res = self._read(
            [os.path.join(self.results_dir, seq, f"{fid}.png") for fid in frame_ids],
            [f"sequence {seq}: result frame {fid}" for fid in frame_ids],
        )
        for fid, r, g in zip(frame_ids, res, gt):
            if r.shape != g.shape:
                raise ValueError(
                    f"sequence {seq}: result frame {fid} is {r.shape}, its annotation {g.shape}"
                )
        return _Sequence(n_objects, frame_ids, _largest_id(res), None, _Frames(gt, void, res))

    def _counted(self, seq: str, gt_dir: str, names: list[str]) -> _Sequence | None:
        """A semi-supervised sequence decoded and counted in one call (rust/boundary.rs):
        each frame pair is decoded and its J and F counted by one worker while its pixels
        are in cache, with no stack of frames made. None when a file is not a grey-level or
        palette PNG of the first annotation's size (the call checks what :func:`_holds_ids`
        does), or anything else is not as this call takes it: then :meth:`sequence` reads
        the sequence as before, and raises its errors.
        """
        if len(names) < 3:  # no scored frame
            return None
        paths = [os.path.join(gt_dir, f) for f in names]
        frame_ids = [_frame_id(f) for f in names[1:-1]]
        res_paths = [os.path.join(self.results_dir, seq, f"{fid}.png") for fid in frame_ids]
        # The first annotation names the objects; the last is not scored but read, as the
        # general path reads it (the one call checks the others' colour types itself).
        if not (_holds_ids(paths[0]) and _holds_ids(paths[-1])):
            return None
        try:
            ends = _core.png_largest_labels([paths[0], paths[-1]], ["", ""], VOID_LABEL, 1)
        except (ValueError, NotImplementedError):
            return None
        (height, width, n_objects), last = ends.tolist()
        if last[:2] != [height, width] or n_objects >= VOID_LABEL:
            return None
        ids = list(range(1, n_objects + 1))
        try:
            flat, largest = _core.png_pair_counts(
                res_paths,
                paths[1:-1],
                [f"sequence {seq}: result frame {fid}" for fid in frame_ids],
                [f"sequence {seq}: annotation {p}" for p in paths[1:-1]],
                height,
                width,
                ids,
                ids,
                list(disk_rows(disk_radius((height, width), BOUND_TH))),
                self.threads,
            )
        except (ValueError, NotImplementedError):
            return None
        counts = flat.reshape(len(frame_ids), n_objects, 7)
        return _Sequence(n_objects, frame_ids, int(largest.max()), counts, None)


#: The frames of a sequence as :func:`_score_frames` takes them: (T, H, W) stacks or lists of
#: frames, and the void masks (None in the semi-supervised task).
_Frames = namedtuple("_Frames", ["gt", "void", "res"])

#: A sequence read for scoring: the objects, the scored frames' ids, the largest result id,
#: and either ``counts`` (T, objects, 7) from :meth:`_Reader._counted` (the four boundary
#: counts, then the pixels in both masks, the result's and the truth's, of result id k
#: against object k) or the ``frames``.
_Sequence = namedtuple("_Sequence", ["n_objects", "frame_ids", "n_results", "counts", "frames"])


def _object_count(first) -> int:
    """The objects of a sequence: the largest id of its first annotation, void left out."""
    ids = first[first != VOID_LABEL]
    return int(ids.max()) if ids.size else 0


def _scores(seq: str, data: _Sequence, task: str, threads: int):
    """J and F (each objects × frames) of a sequence, after the protocol's check of the ids."""
    n_obj, n_res = data.n_objects, data.n_results
    if task == "semi-supervised" and n_res > n_obj:
        raise ValueError(
            f"sequence {seq}: a result PNG holds id {n_res}, but the sequence has "
            f"{n_obj} objects (ids 1..{n_obj} in its first annotation)"
        )
    if task == "unsupervised" and n_res > MAX_PROPOSALS:
        raise ValueError(
            f"sequence {seq}: a result PNG holds id {n_res}, more than the "
            f"{MAX_PROPOSALS} proposals allowed"
        )
    if data.counts is not None:
        both, area_res, area_gt = (data.counts[..., k] for k in (4, 5, 6))
        j = _jaccard(both, area_res + area_gt - both)
        f = f_from_counts(data.counts[..., :4])
        return np.ascontiguousarray(j.T), np.ascontiguousarray(f.T)
    return _score_frames(data.frames, n_obj, n_res, task, threads)


def _score_frames(frames: _Frames, n_obj: int, n_res: int, task: str, threads: int):
    """J and F of decoded frames: the tables' J, the boundary counts' F."""
    gt, void, res = frames
    radius = disk_radius(gt[0].shape, BOUND_TH) if len(gt) else 0.0
    if task == "semi-supervised":
        ids = np.arange(1, n_obj + 1)
        j_all = _pair_j(res, gt, n_obj, n_obj, None, threads)
        j = np.ascontiguousarray(j_all[ids - 1, ids - 1])
        counts = boundary_counts(res, gt, None, ids, ids, radius, threads)
        return j, np.ascontiguousarray(f_from_counts(counts).T)
    n_prop = max(n_res, n_obj)
    j_all = _pair_j(res, gt, n_prop, n_obj, void, threads)
    props, objs = np.meshgrid(np.arange(1, n_prop + 1), np.arange(1, n_obj + 1), indexing="ij")
    counts = boundary_counts(res, gt, void, props.ravel(), objs.ravel(), radius, threads)
    f_all = f_from_counts(counts).reshape(len(gt), n_prop, n_obj)
    f_all = np.ascontiguousarray(f_all.transpose(1, 2, 0))
    score = (np.mean(j_all, axis=2) + np.mean(f_all, axis=2)) / 2
    rows, cols = _linear_sum_assignment()(-score)
    return j_all[rows, cols, :], f_all[rows, cols, :]


def _linear_sum_assignment():
    try:
        from scipy.optimize import linear_sum_assignment
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the unsupervised protocol needs scipy: pip install segconsist[compat]"
        ) from err
    return linear_sum_assignment


def _evaluate(results_dir, davis_root, task, gt_set, sequences, resolution, threads, progress):
    results_dir, davis_root = os.fspath(results_dir), os.fspath(davis_root)
    threads = resolve_threads(threads)
    names = _sequence_list(davis_root, task, gt_set, sequences)
    reader = _Reader(davis_root, results_dir, task, resolution, threads)
    metrics = {m: {"M": [], "R": [], "D": [], "M_per_object": {}} for m in ("J", "F")}
    per_frame = {}
    if progress:
        try:
            from tqdm import tqdm
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ImportError("progress bars need tqdm: pip install tqdm") from err
        names_iter = tqdm(names, desc=f"DAVIS {task} {gt_set}", unit="seq")
    else:
        names_iter = names
    if task == "unsupervised":
        _linear_sum_assignment()  # a missing scipy stops the run before any file is read
    # With more than one thread, the next sequence is read while this one is counted.
    prefetch = ThreadPoolExecutor(max_workers=1) if threads > 1 else None
    pending = None
    try:
        for i, seq in enumerate(names_iter):
            if prefetch is None:
                data = reader.sequence(seq)
            else:
                data = (pending or prefetch.submit(reader.sequence, seq)).result()
                more = i + 1 < len(names)
                pending = prefetch.submit(reader.sequence, names[i + 1]) if more else None
            j, f = _scores(seq, data, task, threads)
            n_obj, frame_ids = data.n_objects, data.frame_ids
            per_frame[seq] = (frame_ids, j, f)
            for k in range(n_obj):
                for name, values in (("J", j[k]), ("F", f[k])):
                    m, r, d = db_statistics(values)
                    metrics[name]["M"].append(m)
                    metrics[name]["R"].append(r)
                    metrics[name]["D"].append(d)
                    metrics[name]["M_per_object"][f"{seq}_{k + 1}"] = m
    finally:
        if prefetch is not None:
            if pending is not None:
                pending.cancel()
            prefetch.shutdown(wait=True)
        reader.close()
        if progress:
            names_iter.close()
    return DavisEvaluation(task, gt_set, metrics, per_frame)


_PROTOCOL_DOC = """{summary}

    Parameters
    ----------
    results_dir : str or path
        The results: ``<results_dir>/<sequence>/<frame id>.png``, palette or grey-level
        PNGs of {ids}.
    davis_root : str or path
        The DAVIS folder: ``{annotations}/<resolution>/<sequence>/*.png`` and
        ``ImageSets/<year>/<set>.txt``.
    gt_set : str, optional
        The set (the name of the ``ImageSets`` file), default ``"val"``.
    sequences : list of str, optional
        Evaluate these sequences instead of the set's list.
    resolution : str, optional
        The annotations' resolution folder, default ``"480p"``.
    threads : int or None, optional
        Threads for decoding PNGs and counting (default: all usable cores).
    csv_dir : str or path, optional
        Write the official CSV files here (DAVIS writes them into the results folder).
    progress : bool, optional
        Show a progress bar over the sequences (needs tqdm).

    Returns
    -------
    DavisEvaluation
        ``metrics`` as DAVIS returns them, ``global_results`` and
        ``per_sequence_results`` as DataFrames, ``per_frame`` J and F.

    Raises
    ------
    FileNotFoundError
        If the DAVIS root, the set's list, an annotation folder or a result frame is
        missing (naming the sequence, frame and path).
    ValueError
        {value_error}

    References
    ----------
    .. [1] davis2017-evaluation, ``davis2017.evaluation.DAVISEvaluation`` and
       ``evaluation_method.py``.
    .. [2] J. Pont-Tuset et al., "The 2017 DAVIS Challenge on Video Object
       Segmentation", arXiv:1704.00675 (2017).
    """


def _protocol(task: str, name: str, doc: str):
    def evaluate(
        results_dir,
        davis_root,
        *,
        gt_set="val",
        sequences=None,
        resolution="480p",
        threads=None,
        csv_dir=None,
        progress=False,
    ):
        out = _evaluate(
            results_dir, davis_root, task, gt_set, sequences, resolution, threads, progress
        )
        if csv_dir is not None:
            out.write_csv(csv_dir)
        return out

    evaluate.__name__ = evaluate.__qualname__ = name
    evaluate.__doc__ = doc
    return evaluate


evaluate_semisupervised = _protocol(
    "semi-supervised",
    "evaluate_semisupervised",
    _PROTOCOL_DOC.format(
        summary="The DAVIS semi-supervised evaluation: J and F of result id k against object k.",
        ids="object ids (id k is the k-th object of the sequence's first annotation)",
        annotations="Annotations",
        value_error="If a result holds an id above the sequence's number of objects, or a "
        "frame's size differs from its annotation's.",
    ),
)
evaluate_unsupervised = _protocol(
    "unsupervised",
    "evaluate_unsupervised",
    _PROTOCOL_DOC.format(
        summary="The DAVIS unsupervised evaluation: up to 20 proposals assigned to the objects.",
        ids="proposal ids (1 to at most 20)",
        annotations="Annotations_unsupervised",
        value_error="If a result holds more than 20 proposals, or a frame's size differs from "
        "its annotation's.",
    ),
)
