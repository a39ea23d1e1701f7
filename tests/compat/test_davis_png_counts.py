"""The DAVIS one-call count (``_core.png_pair_counts``) against the stack path it replaces.

Each frame pair is decoded and counted by one worker; its J and F counts must be those of
the frames decoded into a stack and counted by ``boundary_counts`` (itself checked against
the official code in test_davis.py) and of a numpy count of the masks.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("PIL")
pytest.importorskip("cv2")
pytest.importorskip("skimage")
pytest.importorskip("scipy")

from PIL import Image

import davis_reference as ref
from segconsist import _core
from segconsist.compat import _davis_boundary, davis


def _labels(rng, h, w, n_labels):
    """A frame of a few objects: blocks, one-pixel objects, sometimes nothing at all."""
    img = np.zeros((h, w), np.uint16)
    if rng.random() < 0.15:
        return img
    for _ in range(int(rng.integers(1, 5))):
        label = int(rng.integers(1, n_labels + 1))
        if rng.random() < 0.3:  # one pixel, corners included
            img[rng.integers(0, h), rng.integers(0, w)] = label
        else:
            y, x = rng.integers(0, h), rng.integers(0, w)
            img[y : y + rng.integers(1, h + 1), x : x + rng.integers(1, w + 1)] = label
    if rng.random() < 0.3:
        img[rng.integers(0, h), :] = 255  # a void band, as DAVIS's
    return img


def _save(path, labels, kind):
    if kind == "palette":
        ref.save_palette_png(path, labels.astype(np.uint8))
    elif kind == "grey":
        Image.fromarray(labels.astype(np.uint8), mode="L").save(path)
    else:  # 16-bit grey
        Image.fromarray(labels.astype(np.uint16)).save(path)
    return str(path)


def _reference(res, gt, pairs_a, pairs_b, radius):
    """Per frame and pair the 7 counts, through the stack path and numpy."""
    bound = _davis_boundary.boundary_counts(res, gt, None, pairs_a, pairs_b, radius)
    region = np.zeros((len(gt), len(pairs_a), 3), np.int64)
    for t, (r, g) in enumerate(zip(res, gt)):
        for i, (la, lb) in enumerate(zip(pairs_a, pairs_b)):
            region[t, i] = [((r == la) & (g == lb)).sum(), (r == la).sum(), (g == lb).sum()]
    return np.concatenate([bound, region], axis=2)


SHAPES = [(1, 1), (1, 9), (9, 1), (2, 2), (33, 65), (48, 85)]
KINDS = [("palette", "palette"), ("grey", "palette"), ("u16", "u16"), ("palette", "u16")]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize(("kind_res", "kind_gt"), KINDS)
def test_counts_equal_the_stack_path(tmp_path, shape, kind_res, kind_gt):
    rng = np.random.default_rng(sum(shape) + len(kind_res + kind_gt))
    h, w = shape
    n_frames = 6
    res = np.stack([_labels(rng, h, w, 3) for _ in range(n_frames)])
    gt = np.stack([_labels(rng, h, w, 3) for _ in range(n_frames)])
    res_paths = [_save(tmp_path / f"r{t}.png", r, kind_res) for t, r in enumerate(res)]
    gt_paths = [_save(tmp_path / f"g{t}.png", g, kind_gt) for t, g in enumerate(gt)]
    # pairs of one object each, a crossed pair, a label in no frame, and the void label
    pairs_a, pairs_b = [1, 2, 3, 1, 9, 255], [1, 2, 3, 2, 9, 255]
    radius = _davis_boundary.disk_radius(shape, 0.008 if h > 10 else 2)
    want = _reference(res, gt, pairs_a, pairs_b, radius)
    rows = list(_davis_boundary.disk_rows(radius))
    for threads in (1, 2):
        flat, largest = _core.png_pair_counts(
            res_paths, gt_paths, ["r"] * n_frames, ["g"] * n_frames, h, w,
            pairs_a, pairs_b, rows, threads,
        )  # fmt: skip
        np.testing.assert_array_equal(flat.reshape(n_frames, len(pairs_a), 7), want)
        np.testing.assert_array_equal(largest, res.reshape(n_frames, -1).max(axis=1))


def test_bad_files_are_errors_that_name_them(tmp_path):
    frame = np.zeros((10, 12), np.uint8)
    frame[2:5, 3:7] = 1
    good = _save(tmp_path / "good.png", frame, "palette")
    small = _save(tmp_path / "small.png", frame[:, :11], "palette")
    rgb = tmp_path / "rgb.png"
    colour = np.zeros((10, 12, 3), np.uint8)
    colour[..., 1] = 7  # channels that differ: no grey image saved as RGB
    Image.fromarray(colour).save(rgb)
    rows = list(_davis_boundary.disk_rows(2.0))

    def count(res, pairs=(1,)):
        return _core.png_pair_counts(
            [str(res)], [good], ["result frame 00003"], ["annotation"], 10, 12,
            list(pairs), list(pairs), rows, 1,
        )  # fmt: skip

    with pytest.raises(ValueError, match="result frame 00003: cannot read .*missing.png"):
        count(tmp_path / "missing.png")
    with pytest.raises(ValueError, match="frame 0: A holds 110 pixels, expected 120"):
        count(small)
    # files the Python readers take their own way: colour, or not a PNG at all
    (tmp_path / "junk.png").write_bytes(b"not a png")
    for other in (rgb, tmp_path / "junk.png"):
        with pytest.raises(NotImplementedError, match=f"00003: .*{other.name} is not a grey"):
            count(other)
    with pytest.raises(NotImplementedError, match="does not fit"):
        count(good, pairs=(1 << 17,))
    flat, largest = count(good)
    assert flat.tolist() == [14, 14, 14, 14, 12, 12, 12] and largest.tolist() == [1]


@pytest.mark.parametrize("threads", [1, 2])
def test_the_semisupervised_protocol_counts_each_sequence_in_one_call(
    tmp_path, monkeypatch, threads
):
    root, results = tmp_path / "davis", tmp_path / "results"
    ref.make_dataset(root, results, n_sequences=3, n_frames=7, shape=(45, 81), seed=9)
    want = ref.evaluate(str(results), str(root), "semi-supervised")
    calls = []
    monkeypatch.setattr(davis._Reader, "_read", lambda *a: calls.append(a) or 1 / 0)
    got = davis.evaluate_semisupervised(results, root, threads=threads)
    assert calls == []  # no sequence went through the stack of frames
    for m in "JF":
        for s in "MRD":
            np.testing.assert_allclose(got.metrics[m][s], want[m][s], rtol=0, atol=1e-12)
    frame_ids, j, f = got.per_frame["seq00"]
    assert len(frame_ids) == 5 and j.shape == f.shape == (j.shape[0], 5)


def test_a_16_bit_result_among_8_bit_ones_gives_the_official_numbers(tmp_path, monkeypatch):
    root, results = tmp_path / "davis", tmp_path / "results"
    ref.make_dataset(root, results, n_sequences=2, n_frames=6, shape=(30, 40), seed=3)
    want = ref.evaluate(str(results), str(root), "semi-supervised")
    wide = results / "seq01" / "00002.png"
    _save(wide, np.asarray(Image.open(wide)), "u16")
    monkeypatch.setattr(davis._Reader, "_read", lambda *a: 1 / 0)  # the one call only
    got = davis.evaluate_semisupervised(results, root, threads=1)
    for m in "JF":
        np.testing.assert_allclose(got.metrics[m]["M"], want[m]["M"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("kind", ["palette", "grey", "u16"])
def test_largest_labels_leave_the_void_label_out(tmp_path, kind):
    rng = np.random.default_rng(len(kind))
    frames = [_labels(rng, 7, 11, 4) for _ in range(8)]
    frames[0][:] = 255  # void only: no object
    frames[1][:] = 0
    if kind == "u16":
        frames[2][3, 4] = 300
    paths = [_save(tmp_path / f"{t}.png", f, kind) for t, f in enumerate(frames)]
    got = _core.png_largest_labels(paths, ["f"] * len(paths), 255, 1)
    want = [[7, 11, int(f[f != 255].max(initial=0))] for f in frames]
    assert got.tolist() == want
    with pytest.raises(ValueError, match="annotation 00000: cannot read"):
        _core.png_largest_labels([str(tmp_path / "none.png")], ["annotation 00000"], 255, 1)
