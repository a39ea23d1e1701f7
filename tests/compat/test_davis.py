"""segconsist.compat.davis: J, F and both protocols against the official code path."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("skimage")
pytest.importorskip("PIL")
pytest.importorskip("scipy")

import davis_reference as ref
from segconsist.compat import davis

# ------------------------------------------------------------------------------ masks


def _shapes(rng, h, w):
    """A mask of one of the kinds that stress the boundary rules."""
    kind = rng.integers(0, 9)
    m = np.zeros((h, w), bool)
    if kind == 0:  # empty
        pass
    elif kind == 1:  # full frame: only the image edge is no boundary
        m[:] = True
    elif kind == 2:  # one pixel, anywhere (corners included)
        m[rng.integers(0, h), rng.integers(0, w)] = True
    elif kind == 3:  # a thin line
        if rng.random() < 0.5:
            m[rng.integers(0, h), rng.integers(0, w) :] = True
        else:
            m[rng.integers(0, h) :, rng.integers(0, w)] = True
    elif kind == 4:  # a block touching the border
        y, x = rng.integers(0, h), rng.integers(0, w)
        m[y:, x:] = True if rng.random() < 0.5 else False
        m[:y, :x] = rng.random() < 0.5
    elif kind == 5:  # a ring (a hole)
        yy, xx = np.mgrid[:h, :w]
        cy, cx = rng.uniform(0, h), rng.uniform(0, w)
        q = ((yy - cy) / max(h / 3, 1)) ** 2 + ((xx - cx) / max(w / 3, 1)) ** 2
        m = (q < 1) & (q > 0.2)
    elif kind == 6:  # noise
        m = rng.random((h, w)) < rng.uniform(0.05, 0.95)
    else:  # a rectangle
        y0, x0 = rng.integers(0, h), rng.integers(0, w)
        m[y0 : y0 + rng.integers(1, h + 1), x0 : x0 + rng.integers(1, w + 1)] = True
    return m


def _perturb(rng, m):
    kind = rng.integers(0, 4)
    if kind == 0:
        return m.copy()
    if kind == 1:
        return np.roll(m, (rng.integers(-3, 4), rng.integers(-3, 4)), axis=(0, 1))
    if kind == 2:
        return m ^ (rng.random(m.shape) < 0.05)
    return _shapes(rng, *m.shape)


BOUND_THS = [0.008, 0.02, 0.05, 0.0, 1, 2, 3, 2.5, 4.7]


@pytest.mark.slow
def test_f_measure_equals_the_official_formula_on_random_masks():
    rng = np.random.default_rng(20240)
    for case in range(2500):
        h, w = (int(v) for v in rng.integers(1, 70, 2))
        if case % 50 == 0:
            h, w = (480, 854) if case % 100 == 0 else (int(rng.integers(200, 500)), 37)
        gt = _shapes(rng, h, w)
        fg = _perturb(rng, gt)
        void = (rng.random((h, w)) < rng.uniform(0, 0.3)) if case % 3 == 0 else None
        bound_th = BOUND_THS[case % len(BOUND_THS)]
        want = ref.f_measure(fg.astype(np.uint8), gt.astype(np.uint8), void, bound_th)
        got = davis.f_measure(fg, gt, void, bound_th)
        assert type(got) is float
        assert got == pytest.approx(want, abs=1e-12), (case, h, w, bound_th)


@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (9, 1), (2, 2), (480, 854), (1080, 1920)])
@pytest.mark.slow
def test_boundary_stack_matches_per_frame_official_on_every_frame_size(shape):
    # the radius follows the frame's diagonal: 1 px up to 3x3, 8 px at 480p, 18 px at 1080p
    rng = np.random.default_rng(sum(shape))
    n = 4 if shape[0] * shape[1] > 10**5 else 12
    gt = np.stack([_shapes(rng, *shape) for _ in range(n)]).astype(np.uint8) * 3
    seg = np.stack([_perturb(rng, g > 0) for g in gt])
    void = rng.random(gt.shape) < 0.02
    for v in (None, void):
        want = ref.boundary(gt, seg, v)
        got = davis.db_eval_boundary(gt, seg, v, threads=2)
        assert got.dtype == np.float64 and got.shape == (n,)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert davis.db_eval_boundary(gt[1], seg[1], None if v is None else v[1]) == pytest.approx(
            want[1], abs=1e-12
        )


def test_f_conventions_for_empty_boundaries():
    empty = np.zeros((10, 12), bool)
    full = np.ones((10, 12), bool)  # a full frame has no boundary either
    block = empty.copy()
    block[3:6, 4:9] = True
    far = empty.copy()
    far[0, 0] = True
    for fg, gt, want in [
        (empty, empty, 1.0),  # both empty: precision 1, recall 1
        (full, empty, 1.0),
        (empty, block, 0.0),  # no result boundary: precision 1, recall 0
        (block, empty, 0.0),  # no truth boundary: precision 0, recall 1
        (far, block, 0.0),  # both boundaries, none within reach: precision + recall 0
        (block, block, 1.0),
    ]:
        assert davis.f_measure(fg, gt, bound_th=1) == want
        assert ref.f_measure(fg, gt, None, 1) == want


def test_f_hand_worked():
    # a 2x2 block: its boundary map is the 3x3 square one pixel up and left of its corner
    # minus the block's last pixel, 8 pixels; shifted right by 2 with radius 1 the maps
    # share the middle column, and each point reaches a point of the other within 1 px
    gt = np.zeros((8, 8), bool)
    gt[3:5, 3:5] = True
    fg = np.roll(gt, 2, axis=1)
    b = ref.boundary_map(gt)
    assert b.sum() == 8 and b[2:5, 2:5].sum() == 8
    assert davis.f_measure(fg, gt, bound_th=1) == ref.f_measure(fg, gt, None, 1)
    assert davis.f_measure(fg, gt, bound_th=2) == 1.0
    # a trailing axis of length 1 is accepted as one frame (the original returns a
    # meaningless value there: cv2 drops the axis and numpy broadcasts to H×W×W)
    assert davis.f_measure(fg[..., None], gt[..., None]) == davis.f_measure(fg, gt)
    assert ref.f_measure(fg[..., None].astype(np.uint8), gt[..., None].astype(np.uint8)) > 1


def test_void_pixels_are_background_in_both_masks():
    gt = np.zeros((20, 30), bool)
    gt[5:15, 5:25] = True
    seg = gt.copy()
    seg[5:15, 20:25] = False
    void = np.zeros_like(gt)
    void[:, 18:] = True  # where they differ: ignored, but the void edge is a new boundary
    assert davis.f_measure(seg, gt, void, 1) == ref.f_measure(seg, gt, void, 1) == 1.0
    assert davis.f_measure(seg, gt, None, 1) == ref.f_measure(seg, gt, None, 1) < 1


def test_any_mask_dtype_and_layout():
    rng = np.random.default_rng(5)
    gt = _shapes(rng, 40, 50) | _shapes(rng, 40, 50)
    seg = _perturb(rng, gt)
    want = ref.f_measure(seg.astype(np.uint8), gt.astype(np.uint8))
    for cast in (np.uint8, np.int64, np.float32, bool):
        g = gt.astype(cast) * cast(7)  # any non-zero value is foreground
        s = seg.astype(cast)
        assert davis.f_measure(s, g) == pytest.approx(want, abs=1e-12)
        assert davis.f_measure(np.asfortranarray(s), g) == pytest.approx(want, abs=1e-12)
    wide_gt = np.zeros((40, 100), bool)
    wide_gt[:, ::2] = gt
    wide_seg = np.zeros((40, 100), bool)
    wide_seg[:, ::2] = seg
    strided = davis.f_measure(wide_seg[:, ::2], wide_gt[:, ::2])
    assert strided == pytest.approx(want, abs=1e-12)


def test_threads_do_not_change_f():
    rng = np.random.default_rng(9)
    gt = np.stack([_shapes(rng, 33, 47) for _ in range(40)])
    seg = np.stack([_perturb(rng, g) for g in gt])
    one = davis.db_eval_boundary(gt, seg, threads=1)
    np.testing.assert_array_equal(one, davis.db_eval_boundary(gt, seg, threads=2))
    np.testing.assert_array_equal(one, davis.db_eval_boundary(gt, seg, threads=None))


def test_bad_input_is_named():
    a = np.zeros((4, 5), bool)
    with pytest.raises(ValueError, match="shapes differ"):
        davis.db_eval_boundary(a, a[:3])
    with pytest.raises(ValueError, match="4 dimensions"):
        davis.db_eval_boundary(a[None, None], a[None, None])
    with pytest.raises(ValueError, match="void_pixels"):
        davis.db_eval_boundary(a, a, a[:2])
    with pytest.raises(ValueError, match="no pixels"):
        davis.db_eval_boundary(np.zeros((0, 0)), np.zeros((0, 0)))
    with pytest.raises(ValueError, match="no pixels"):
        davis.db_eval_boundary(np.zeros((3, 4, 0)), np.zeros((3, 4, 0)))
    with pytest.raises(ValueError, match="bound_th"):
        davis.f_measure(a, a, bound_th=-0.1)
    with pytest.raises(ValueError, match="bound_th"):
        davis.f_measure(a, a, bound_th=float("nan"))
    with pytest.raises(TypeError, match="bound_th"):
        davis.f_measure(a, a, bound_th="8")
    with pytest.raises(ValueError, match="one 2-D frame"):
        davis.f_measure(np.zeros((2, 4, 5)), np.zeros((2, 4, 5)))
    with pytest.raises(ValueError, match="threads"):
        davis.db_eval_boundary(a, a, threads=0)
    # 3-D stacks of zero frames are fine: no frame, no value
    assert davis.db_eval_boundary(np.zeros((0, 4, 5)), np.zeros((0, 4, 5))).shape == (0,)


def test_db_eval_iou_on_frames_without_pixels_says_so():
    # issue 10: this used to fail with "cannot reshape array of size 0 into shape (0,newaxis)"
    for shape in [(0, 0), (5, 0), (0, 7), (3, 0, 0), (2, 4, 0)]:
        with pytest.raises(ValueError, match="no pixels"):
            davis.db_eval_iou(np.zeros(shape), np.zeros(shape))
    assert davis.db_eval_iou(np.zeros((0, 4, 5)), np.zeros((0, 4, 5))).shape == (0,)


# -------------------------------------------------------------------------- protocols


def _protocol(task):
    if task == "semi-supervised":
        return davis.evaluate_semisupervised
    return davis.evaluate_unsupervised


def _assert_same_metrics(got, want):
    for m in "JF":
        for s in "MRD":
            np.testing.assert_allclose(got[m][s], want[m][s], rtol=0, atol=1e-12)
        assert list(got[m]["M_per_object"]) == list(want[m]["M_per_object"])
        np.testing.assert_allclose(
            list(got[m]["M_per_object"].values()),
            list(want[m]["M_per_object"].values()),
            rtol=0,
            atol=1e-12,
        )


def _folder(folder, task):
    return folder / ("Annotations" if task == "semi-supervised" else "Annotations_unsupervised")


def _add_sequence(root, results, task, name, gt, res):
    gt_dir = _folder(root, task) / "480p" / name
    gt_dir.mkdir(parents=True)
    (results / name).mkdir(parents=True)
    for t, (g, r) in enumerate(zip(gt, res)):
        ref.save_palette_png(gt_dir / f"{t:05d}.png", g)
        ref.save_palette_png(results / name / f"{t:05d}.png", r)
    with open(root / "ImageSets" / "2017" / "val.txt", "a") as fh:
        fh.write(name + "\n")


def _edge_sequences(root, results, task):
    """Sequences the generator does not make: a result missing an object, an object
    that leaves, a ground truth whose later frames hold an id above the first's."""
    h, w = 30, 41
    gt = np.zeros((5, h, w), np.uint8)
    gt[:, 3:12, 4:15] = 1
    gt[:, 15:25, 20:38] = 2
    gt[3:, 15:25, 20:38] = 0  # object 2 leaves
    gt[2, 0:4, 0:4] = 3  # id 3 appears after the first frame: not an object
    gt[:, 12, :] = 255
    res = np.zeros_like(gt)
    res[:, 4:12, 4:16] = 1  # object 2 never found
    res[4, 20:25, 20:30] = 1
    _add_sequence(root, results, task, "edge-missing", gt, res)
    res2 = np.where((gt == 255) | (gt == 3), 0, gt)
    res2[1, 0, 0] = 2
    _add_sequence(root, results, task, "edge-exact", gt, res2)
    if task == "unsupervised":
        empty_first = gt.copy()
        empty_first[0] = 0  # no objects at all
        _add_sequence(root, results, task, "edge-no-objects", empty_first, res)
        many = np.zeros_like(gt)
        for k in range(12):  # twelve proposals for two objects
            many[:, 2 * k : 2 * k + 2, : w // 2 + k] = k + 1
        _add_sequence(root, results, task, "edge-proposals", gt, many)


@pytest.mark.parametrize("task", ["semi-supervised", "unsupervised"])
@pytest.mark.parametrize(("shape", "seed"), [((48, 85), 1), ((120, 40), 2), ((9, 13), 3)])
@pytest.mark.slow
def test_protocols_equal_the_official_code_path(tmp_path, task, shape, seed):
    root, results = tmp_path / "davis", tmp_path / "results"
    ref.make_dataset(root, results, n_sequences=3, n_frames=8, shape=shape, seed=seed, task=task)
    _edge_sequences(root, results, task)
    want = ref.evaluate(str(results), str(root), task)
    for threads in (1, 2):
        got = _protocol(task)(results, root, threads=threads)
        _assert_same_metrics(got.metrics, want)
    # the official CSV files, byte for byte
    got.write_csv(tmp_path / "ours")
    want_global, want_seq = ref.tables(want)
    names = got.csv_names()
    assert names == ("global_results-val.csv", "per-sequence_results-val.csv")
    for name, table in zip(names, (want_global, want_seq)):
        written = (tmp_path / "ours" / name).read_text()
        assert written == table.to_csv(index=False, float_format="%.3f")
    assert list(got.global_results.columns) == list(want_global.columns)
    np.testing.assert_allclose(got.global_results.to_numpy(), want_global.to_numpy(), atol=1e-12)
    assert got.per_sequence_results["Sequence"].tolist() == want_seq["Sequence"].tolist()
    # per-frame values behind the statistics
    frame_ids, j, f = got.per_frame["edge-exact"]
    n_scored = 3 if task == "semi-supervised" else 5
    assert len(frame_ids) == n_scored and j.shape == f.shape == (2, n_scored)


def test_semi_supervised_hand_worked(tmp_path):
    root, results = tmp_path / "davis", tmp_path / "res"
    (root / "ImageSets" / "2017").mkdir(parents=True)
    gt = np.zeros((4, 20, 20), np.uint8)
    gt[:, 5:15, 5:15] = 1
    res = gt.copy()
    res[2] = 0  # frame 2: nothing found, J 0 and F 0
    _add_sequence(root, results, "semi-supervised", "s", gt, res)
    out = davis.evaluate_semisupervised(results, root, csv_dir=tmp_path / "csv")
    frame_ids, j, f = out.per_frame["s"]
    assert frame_ids == ["00001", "00002"]  # the first and last frames are not scored
    assert j.tolist() == [[1.0, 0.0]] and f.tolist() == [[1.0, 0.0]]
    assert out.metrics["J"]["M_per_object"] == {"s_1": 0.5}
    text = (tmp_path / "csv" / "global_results-val.csv").read_text().splitlines()
    assert text[0] == "J&F-Mean,J-Mean,J-Recall,J-Decay,F-Mean,F-Recall,F-Decay"
    assert text[1] == "0.500,0.500,0.500,1.000,0.500,0.500,1.000"
    assert "DavisEvaluation(semi-supervised" in repr(out)


def test_protocol_errors_name_sequence_frame_and_file(tmp_path):
    root, results = tmp_path / "davis", tmp_path / "res"
    (root / "ImageSets" / "2017").mkdir(parents=True)
    gt = np.zeros((4, 10, 12), np.uint8)
    gt[:, 2:6, 2:6] = 1
    _add_sequence(root, results, "semi-supervised", "a", gt, gt)
    with pytest.raises(FileNotFoundError, match="DAVIS root"):
        davis.evaluate_semisupervised(results, tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="test-dev"):
        davis.evaluate_semisupervised(results, root, gt_set="test-dev")
    with pytest.raises(FileNotFoundError, match="unsupervised annotations"):
        davis.evaluate_unsupervised(results, root)
    with pytest.raises(FileNotFoundError, match="sequence b: no annotation folder"):
        davis.evaluate_semisupervised(results, root, sequences=["b"])
    (results / "a" / "00002.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"sequence a: result frame 00002 not found: .*"):
        davis.evaluate_semisupervised(results, root)
    ref.save_palette_png(results / "a" / "00002.png", gt[2] * 2)
    with pytest.raises(ValueError, match="sequence a: a result PNG holds id 2, but the sequence"):
        davis.evaluate_semisupervised(results, root)
    from PIL import Image

    Image.fromarray(np.zeros((10, 12, 3), np.uint8)).save(results / "a" / "00002.png")
    with pytest.raises(ValueError, match="RGB image of shape"):
        davis.evaluate_semisupervised(results, root)
    ref.save_palette_png(results / "a" / "00002.png", np.zeros((10, 13), np.uint8))
    with pytest.raises(ValueError, match=r"result frame 00002 is \(10, 13\)"):
        davis.evaluate_semisupervised(results, root)
    (results / "a" / "00002.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="not a readable image"):
        davis.evaluate_semisupervised(results, root)
    # unsupervised: more than 20 proposals
    uroot, ures = tmp_path / "u", tmp_path / "ures"
    (uroot / "ImageSets" / "2017").mkdir(parents=True)
    many = np.arange(10 * 12).reshape(10, 12).astype(np.uint8) % 22
    _add_sequence(uroot, ures, "unsupervised", "m", gt, [many] * 4)
    with pytest.raises(ValueError, match="more than the 20 proposals"):
        davis.evaluate_unsupervised(ures, uroot)


# ---------------------------------------------------------------------------- command


def _command(argv):
    """``segconsist davis ...`` through the command's own entry point."""
    from segconsist import cli

    return cli.main(argv)


def test_command_writes_the_official_csv_files(tmp_path, capsys):
    root, results = tmp_path / "davis", tmp_path / "results"
    ref.make_dataset(root, results, n_sequences=2, n_frames=6, shape=(40, 71), seed=4)
    rc = _command(["davis", str(results), "--davis-root", str(root), "--threads", "2"])
    assert rc == 0
    out = capsys.readouterr()
    assert "Global results for val" in out.out and "J&F-Mean" in out.out
    assert "seq01_1" in out.out
    want_global, want_seq = ref.tables(ref.evaluate(str(results), str(root), "semi-supervised"))
    written = (results / "global_results-val.csv").read_text()
    assert written == want_global.to_csv(index=False, float_format="%.3f")
    written = (results / "per-sequence_results-val.csv").read_text()
    assert written == want_seq.to_csv(index=False, float_format="%.3f")
    # --out elsewhere, the unsupervised task, quiet
    uroot, ures = tmp_path / "u", tmp_path / "ures"
    ref.make_dataset(uroot, ures, n_sequences=2, n_frames=5, shape=(30, 50), task="unsupervised")
    argv = ["davis", str(ures), "--davis-root", str(uroot), "--task", "unsupervised"]
    assert _command([*argv, "--out", str(tmp_path / "o"), "--quiet", "--set", "val"]) == 0
    assert capsys.readouterr().out == ""
    want_global, _ = ref.tables(ref.evaluate(str(ures), str(uroot), "unsupervised"))
    written = (tmp_path / "o" / "global_results-val.csv").read_text()
    assert written == want_global.to_csv(index=False, float_format="%.3f")
    assert not (ures / "global_results-val.csv").exists()


def test_command_bad_input_is_one_message(tmp_path, capsys):
    root, results = tmp_path / "davis", tmp_path / "results"
    ref.make_dataset(root, results, n_sequences=1, n_frames=4, shape=(20, 30))
    (results / "seq00" / "00001.png").unlink()
    assert _command(["davis", str(results), "--davis-root", str(root), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("segconsist: error: sequence seq00: result frame 00001 not found")
    assert not (results / "global_results-val.csv").exists()
    assert _command(["davis", str(results), "--davis-root", str(tmp_path / "no")]) == 1
    assert "DAVIS root not found" in capsys.readouterr().err
    # a bad command line is exit status 2, as for the other commands
    assert _command(["davis", str(results), "--davis-root", str(root), "--threads", "0"]) == 2


def test_a_sequence_without_scored_frames_gives_nan(tmp_path):
    # two frames: the semi-supervised task scores none (the official code fails here)
    root, results = tmp_path / "davis", tmp_path / "res"
    (root / "ImageSets" / "2017").mkdir(parents=True)
    gt = np.zeros((2, 10, 10), np.uint8)
    gt[:, 2:5, 2:5] = 1
    _add_sequence(root, results, "semi-supervised", "short", gt, gt)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = davis.evaluate_semisupervised(results, root)
    assert out.per_frame["short"][1].shape == (1, 0)
    assert np.isnan(out.global_values()).all()
