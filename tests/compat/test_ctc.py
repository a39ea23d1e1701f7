"""segconsist.compat.ctc against py-ctcmetrics, on sequences written by ctc_sequences."""

from __future__ import annotations

import math
import os
import shutil
import sys
import warnings

import numpy as np
import pytest

pytest.importorskip("tifffile")
ctc_metrics = pytest.importorskip("ctc_metrics")
import tifffile

import ctc_sequences
from segconsist.cli import main as segconsist_main
from segconsist.compat import ctc

#: Keys whose values are counts and must be equal exactly.
COUNT_KEYS = {"Valid", "AOGM_NS", "AOGM_FN", "AOGM_FP", "AOGM_ED", "AOGM_EA", "AOGM_EC",
              "gt_divisions", "TP", "FP", "FN", "IDSW", "MULTI-ASSIGNMENTS", "Frames",
              "IDTP", "IDFP", "IDFN"}  # fmt: skip


def reference(res, gt, metrics=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ctc_metrics.evaluate_sequence(
            str(res), str(gt), metrics=None if metrics is None else list(metrics), threads=1
        )


def ours(res, gt, metrics=None, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ctc.evaluate_sequence(res, gt, metrics=metrics, threads=1, **kwargs)


def assert_same(got: dict, want: dict):
    assert list(got) == list(want), "keys or their order differ"
    for key, expected in want.items():
        value = got[key]
        if expected is None or value is None:
            assert value is None and expected is None, (key, value, expected)
        elif key in COUNT_KEYS or key.startswith(("tp_div", "fp_div", "fn_div")):
            assert value == expected, (key, value, expected)
        elif math.isnan(float(expected)):
            assert math.isnan(float(value)), (key, value)
        else:
            assert float(value) == pytest.approx(float(expected), rel=1e-9, abs=1e-12), key


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("ctc_small")
    res, gt = ctc_sequences.write_sequence(root, seed=11, frames=14, cells=10)
    return res, gt, reference(res, gt)


@pytest.mark.slow
def test_all_metrics_equal_the_reference(small):
    res, gt, want = small
    assert_same(ours(res, gt), want)


@pytest.mark.parametrize(
    "metrics",
    [
        ["SEG"],
        ["CCA"],
        ["DET", "TRA"],
        ["HOTA", "IDF1"],
        ["BC(5)", "CT"],
        ["CT", "TF", "BC", "CCA", "LNK", "BIO", "OP_CLB", "DET"],
        ["MOTA", "MTML", "FAF", "CHOTA", "Valid"],
    ],
)
def test_subsets_equal_the_reference_subset(small, metrics):
    res, gt, _ = small
    assert_same(ours(res, gt, list(metrics)), reference(res, gt, metrics))


def test_segmentation_only_needs_no_lineage(small, tmp_path):
    res, gt, want = small
    copy = tmp_path / "res"
    shutil.copytree(res, copy)
    os.remove(copy / "res_track.txt")
    assert ours(copy, gt, ["SEG"]) == {"SEG": pytest.approx(want["SEG"], rel=1e-9)}


@pytest.mark.slow
def test_invalid_result_gives_none_and_valid_zero(small, tmp_path):
    res, gt, _ = small
    copy = tmp_path / "res"
    shutil.copytree(res, copy)
    tracks = np.loadtxt(copy / "res_track.txt", dtype=np.int64, ndmin=2)
    tracks[0, 2] += 1  # the track now claims a frame where its label is not in the mask
    np.savetxt(copy / "res_track.txt", tracks, fmt="%d")
    want = reference(copy, gt)
    assert want["Valid"] == 0
    with pytest.warns(UserWarning, match="invalid result"):
        got = ctc.evaluate_sequence(copy, gt, threads=1)
    assert_same(got, want)
    assert_same(ours(copy, gt, ["DET", "SEG"]), reference(copy, gt, ["DET", "SEG"]))


def test_mismatched_mask_counts_name_the_folder(small, tmp_path):
    res, gt, _ = small
    copy = tmp_path / "res"
    shutil.copytree(res, copy)
    os.remove(sorted(copy.glob("mask*.tif"))[-1])
    with pytest.raises(ValueError, match="result masks but"):
        ctc.evaluate_sequence(copy, gt)


def test_threads_do_not_change_the_numbers(small):
    res, gt, want = small
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert_same(ctc.evaluate_sequence(res, gt, threads=2), want)


def test_missing_reference_lineage_names_the_file(small, tmp_path):
    res, gt, _ = small
    copy = tmp_path / "gt"
    shutil.copytree(gt, copy)
    os.remove(copy / "TRA" / "man_track.txt")
    with pytest.raises(FileNotFoundError, match="man_track.txt"):
        ctc.evaluate_sequence(res, copy, ["DET"])


def test_a_mask_pair_of_different_shapes_is_an_error(small, tmp_path):
    res, gt, _ = small
    copy = tmp_path / "res"
    shutil.copytree(res, copy)
    first = sorted(copy.glob("mask*.tif"))[0]
    tifffile.imwrite(first, np.zeros((5, 5), np.uint16))
    with pytest.raises(ValueError, match="shape"):
        ctc.evaluate_sequence(copy, gt, ["DET"])


def test_malformed_lineage_names_the_line(tmp_path):
    from segconsist._tracking.ctc_files import read_tracks

    path = tmp_path / "res_track.txt"
    path.write_text("1 0 3 0\n2 4 x 1\n")
    with pytest.raises(ValueError, match="line 2"):
        read_tracks(path)
    path.write_text("1\t0\t3\t0\n2\t4\t5\t1\n")
    assert read_tracks(path).tolist() == [[1, 0, 3, 0], [2, 4, 5, 1]]


def _plain_seg(result: np.ndarray, truth: np.ndarray) -> float:
    """SEG of one frame, by masks in plain numpy (no table, no shift)."""
    total, cells = 0.0, 0
    for g in np.unique(truth[truth > 0]):
        cell = truth == g
        cells += 1
        for r in np.unique(result[cell & (result > 0)]):
            other = result == r
            shared = np.sum(cell & other)
            if 2 * shared > cell.sum():
                total += shared / np.sum(cell | other)
    return total / max(cells, 1)


@pytest.mark.parametrize(
    ("dtype", "truth_labels", "result_labels"),
    [(np.uint8, (1, 200), (60, 100)), (np.uint16, (40000, 40010), (40005, 65000))],
)
def test_labels_that_wrap_in_the_reference_are_counted_exactly(
    tmp_path, dtype, truth_labels, result_labels
):
    truth = np.zeros((40, 40), dtype)
    truth[2:12, 2:12], truth[20:34, 20:34] = truth_labels
    result = np.zeros((40, 40), dtype)
    result[3:12, 2:12], result[21:36, 20:30] = result_labels
    gt, res = tmp_path / "GT", tmp_path / "RES"
    for folder in (gt / "TRA", gt / "SEG", res):
        folder.mkdir(parents=True)
    tifffile.imwrite(gt / "TRA" / "man_track000.tif", truth)
    tifffile.imwrite(gt / "SEG" / "man_seg000.tif", truth)
    tifffile.imwrite(res / "mask000.tif", result)
    (gt / "TRA" / "man_track.txt").write_text("".join(f"{v} 0 0 0\n" for v in truth_labels))
    (res / "res_track.txt").write_text("".join(f"{v} 0 0 0\n" for v in result_labels))
    expected = _plain_seg(result.astype(np.int64), truth.astype(np.int64))
    assert expected > 0.5
    got = ours(res, gt, ["SEG", "DET"])
    assert got["SEG"] == pytest.approx(expected, rel=1e-12)
    assert got["DET"] == 1.0  # both cells found, no false positive
    # py-ctcmetrics adds max truth label + 1 in the mask dtype, which wraps here.
    wrong = reference(res, gt, ["SEG"])["SEG"]
    assert wrong != pytest.approx(expected, rel=1e-6)


def test_four_digit_names_and_3d_slices_read_like_the_reference(tmp_path):
    res, gt = ctc_sequences.write_sequence(
        tmp_path,
        seed=5,
        frames=6,
        shape=(12, 40, 40),
        cells=5,
        seg_slices=True,
        seg_every=2,
        digits=4,
    )
    assert any("_" in name[len("man_seg_") :] for name in os.listdir(os.path.join(gt, "SEG")))
    assert_same(ours(res, gt), reference(res, gt))


def test_command_writes_the_reference_csv(small, tmp_path, capsys, monkeypatch):
    from ctc_metrics.scripts import evaluate as reference_script

    res, gt, _ = small
    ours_csv, theirs_csv = tmp_path / "ours.csv", tmp_path / "theirs.csv"
    assert (
        segconsist_main(
            ["ctc", "--res", str(res), "--gt", str(gt), "--csv-file", str(ours_csv), "-n", "1"]
        )
        == 0
    )
    printed = capsys.readouterr().out.splitlines()
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "ctc_evaluate",
            "--res",
            str(res),
            "--gt",
            str(gt),
            "--csv-file",
            str(theirs_csv),
            "-n",
            "1",
        ],
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference_script.main()
    theirs_printed = [
        line
        for line in capsys.readouterr().out.splitlines()
        if ": " in line and not line.startswith("Evaluate")
    ]
    assert [line.split(":")[0] for line in printed] == [
        line.split(":")[0] for line in theirs_printed
    ]
    ours_rows = [line.split(";") for line in ours_csv.read_text().splitlines()]
    theirs_rows = [line.split(";") for line in theirs_csv.read_text().splitlines()]
    assert ours_rows[0] == theirs_rows[0]
    for key, a, b in zip(ours_rows[0], ours_rows[1], theirs_rows[1]):
        if b == "None":
            assert a == "None", key
        else:
            assert float(a) == pytest.approx(float(b), rel=1e-9, abs=1e-12), key
    for key in ("DET", "SEG", "TRA"):
        assert key in ours_rows[0]


def test_command_reports_a_missing_folder(tmp_path, capsys):
    assert segconsist_main(["ctc", "--res", str(tmp_path / "no"), "--gt", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    # One line, worded like every other subcommand's errors.
    assert err.startswith("segconsist: error: ") and "no such folder" in err
    assert err.count("\n") == 1


@pytest.mark.slow
@pytest.mark.parametrize("seed", [21, 22, 23, 24])
def test_random_2d_sequences_equal_the_reference(tmp_path, seed):
    res, gt = ctc_sequences.write_sequence(
        tmp_path, seed=seed, frames=30, cells=14, shape=(128, 128)
    )
    assert_same(ours(res, gt), reference(res, gt))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [31, 32])
def test_random_3d_sequences_equal_the_reference(tmp_path, seed):
    res, gt = ctc_sequences.write_sequence(
        tmp_path, seed=seed, frames=12, cells=8, shape=(16, 64, 64), seg_slices=seed % 2 == 0
    )
    assert_same(ours(res, gt), reference(res, gt))


@pytest.mark.slow
def test_evaluate_all_equals_the_reference(tmp_path):
    from ctc_metrics.scripts import evaluate as reference_script

    for challenge, seed in (("A", 41), ("B", 42)):
        res, gt = ctc_sequences.write_sequence(tmp_path / "gt" / challenge, seed=seed)
        (tmp_path / "res" / challenge).mkdir(parents=True)
        shutil.move(res, tmp_path / "res" / challenge / "01_RES")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        want = reference_script.evaluate_all(
            str(tmp_path / "res"), str(tmp_path / "gt"), metrics=["DET", "TRA", "HOTA"], threads=1
        )
        got = ctc.evaluate_all(
            tmp_path / "res", tmp_path / "gt", metrics=["DET", "TRA", "HOTA"], threads=1
        )
    assert [name for name, _ in got] == [name for name, _ in want] == ["A_01", "B_01"]
    for (_, a), (_, b) in zip(got, want):
        assert_same(a, b)


HEAVY = ctc_sequences.Errors(
    miss=0.1, false_positive=1.0, split=0.05, merge=0.2, switch=0.3, late_division=0.6,
    wrong_parent=0.4, jitter=2.0, radius_noise=0.25,
)  # fmt: skip
CLEAN = ctc_sequences.Errors(
    miss=0, false_positive=0, split=0, merge=0, switch=0, late_division=0, wrong_parent=0,
    jitter=0.3, radius_noise=0.02,
)  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(
    ("seed", "options"),
    [
        (101, dict(errors=HEAVY)),
        (102, dict(errors=HEAVY, cells=25)),
        (103, dict(errors=CLEAN)),
        (104, dict(errors=HEAVY, shape=(10, 48, 48), cells=6, seg_slices=True)),
        (105, dict(dtype=np.uint32, label_offset=100_000)),
    ],
)
def test_error_rates_and_label_ranges_equal_the_reference(tmp_path, seed, options):
    res, gt = ctc_sequences.write_sequence(tmp_path, seed=seed, frames=20, **options)
    assert_same(ours(res, gt), reference(res, gt))
