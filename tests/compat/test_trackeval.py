"""segconsist.compat.trackeval against TrackEval itself, run on the same made-up sequences.

TrackEval's Evaluator reads the txt files of a temporary KITTI-MOTS or MOTSChallenge folder
(single process, nothing printed or plotted); segconsist reads the same sequences as label
stacks, PNG folders and the txt files. Every field of HOTA, CLEAR, Identity and Count must
agree, per class, per sequence and combined, and the CSV files byte for byte.
"""

from __future__ import annotations

import contextlib
import filecmp
import io
import os
import shutil

import numpy as np
import pytest

import mots_sequences as ms

trackeval = pytest.importorskip("trackeval")
pytest.importorskip("pycocotools")
pytest.importorskip("scipy")

from segconsist.compat.trackeval import evaluate_mots, evaluate_mots_benchmark

TOLERANCE = 1e-9
NAMES = {"KITTI-MOTS": ms.kitti_seq_name, "MOTSChallenge": ms.mots_seq_name}


def run_trackeval(gt_root, trackers_root, benchmark, output):
    """TrackEval's output_res[dataset] for a folder, its files written to ``output``."""
    config = {
        "USE_PARALLEL": False,
        "PRINT_RESULTS": False,
        "PRINT_CONFIG": False,
        "TIME_PROGRESS": False,
        "PLOT_CURVES": False,
        "LOG_ON_ERROR": None,
    }
    dataset_config = {
        "GT_FOLDER": str(gt_root),
        "TRACKERS_FOLDER": str(trackers_root),
        "OUTPUT_FOLDER": str(output),
        "PRINT_CONFIG": False,
    }
    quiet = {"PRINT_CONFIG": False}
    with contextlib.redirect_stdout(io.StringIO()):
        if benchmark == "KITTI-MOTS":
            dataset = trackeval.datasets.KittiMOTS(dataset_config)
        else:
            dataset = trackeval.datasets.MOTSChallenge(dataset_config)
        metrics = [
            trackeval.metrics.HOTA(),
            trackeval.metrics.CLEAR(quiet),
            trackeval.metrics.Identity(quiet),
        ]
        res, messages = trackeval.Evaluator(config).evaluate([dataset], metrics)
    name = dataset.get_name()
    assert all(m == "Success" for m in messages[name].values()), messages
    return res[name]


def assert_fields_equal(ours: dict, theirs: dict, where: str):
    """Every metric's every field: integers exactly, floats to TOLERANCE."""
    assert set(ours) == set(theirs), where
    for metric, fields in theirs.items():
        assert set(ours[metric]) == set(fields), f"{where} {metric}"
        for field, expected in fields.items():
            got = ours[metric][field]
            label = f"{where} {metric} {field}"
            if np.ndim(expected):
                np.testing.assert_allclose(got, expected, rtol=0, atol=TOLERANCE, err_msg=label)
            elif isinstance(expected, (int, np.integer)):
                assert got == expected, f"{label}: {got} != {expected}"
                assert isinstance(got, (int, np.integer)), f"{label} is {type(got)}, not int"
            else:
                assert abs(got - expected) <= TOLERANCE, f"{label}: {got} != {expected}"


def assert_sequence_equal(ours: dict, theirs: dict, where: str):
    assert set(ours) == set(theirs), where
    for cls in theirs:
        assert_fields_equal(ours[cls], theirs[cls], f"{where} {cls}")


def make_sequences(benchmark, seeds, **kwargs):
    return {NAMES[benchmark](k): ms.make_sequence(seed, **kwargs) for k, seed in enumerate(seeds)}


def compare_benchmark(tmp_path, benchmark, sequences, *, png_too=True):
    gt_root, trackers_root = ms.write_benchmark(
        tmp_path / "txt", sequences, benchmark=benchmark, formats=("txt",)
    )
    theirs = run_trackeval(gt_root, trackers_root, benchmark, tmp_path / "te_out")["trk"]
    ours = evaluate_mots_benchmark(gt_root, trackers_root, benchmark=benchmark)["trk"]
    assert set(ours) == set(theirs)
    for seq in theirs:
        assert_sequence_equal(ours[seq], theirs[seq], f"txt {seq}")
    split = "" if benchmark == "KITTI-MOTS" else "MOTS-train"
    written = os.path.join(trackers_root, split, "trk")
    for cls in theirs["COMBINED_SEQ"]:
        for suffix in ("_summary.txt", "_detailed.csv"):
            te_file = tmp_path / "te_out" / "trk" / f"{cls}{suffix}"
            ours_file = os.path.join(written, f"{cls}{suffix}")
            assert filecmp.cmp(te_file, ours_file, shallow=False), f"{cls}{suffix} differs"

    first = 0 if benchmark == "KITTI-MOTS" else 1
    for seq, sequence in sequences.items():
        from_arrays = evaluate_mots(sequence.gt, sequence.tracker, benchmark=benchmark)
        assert_sequence_equal(from_arrays, theirs[seq], f"arrays {seq}")
    if png_too:
        png_gt, png_trackers = ms.write_benchmark(
            tmp_path / "png", sequences, benchmark=benchmark, formats=("png",)
        )
        from_pngs = evaluate_mots_benchmark(png_gt, png_trackers, benchmark=benchmark)["trk"]
        for seq in theirs:
            assert_sequence_equal(from_pngs[seq], theirs[seq], f"png {seq}")
        png_written = os.path.join(png_trackers, split, "trk")
        for cls in theirs["COMBINED_SEQ"]:
            for suffix in ("_summary.txt", "_detailed.csv"):
                assert filecmp.cmp(
                    tmp_path / "te_out" / "trk" / f"{cls}{suffix}",
                    os.path.join(png_written, f"{cls}{suffix}"),
                    shallow=False,
                ), f"png {cls}{suffix}"
    return theirs, first


@pytest.mark.parametrize("benchmark", ["KITTI-MOTS", "MOTSChallenge"])
def test_benchmark_matches_trackeval(tmp_path, benchmark):
    compare_benchmark(tmp_path, benchmark, make_sequences(benchmark, [1, 2, 3]))


def test_single_sequence_from_txt_pngs_and_arrays(tmp_path):
    sequence = ms.make_sequence(11, n_frames=9)
    # Two sequences: TrackEval's csv.Sniffer cannot read a KITTI seqmap of one line.
    sequences = {"0000": sequence, "0001": ms.make_sequence(12, n_frames=9)}
    theirs, _ = compare_benchmark(tmp_path, "KITTI-MOTS", sequences, png_too=False)
    gt_txt = tmp_path / "gt.txt"
    tracker_txt = tmp_path / "tracker.txt"
    ms.write_txt(gt_txt, sequence.gt, is_gt=True)
    ms.write_txt(tracker_txt, sequence.tracker, is_gt=False)
    gt_png = ms.write_pngs(tmp_path / "gt_png", sequence.gt)
    tracker_png = tmp_path / "tracker_png"
    ms.write_pngs(tracker_png, sequence.tracker)
    for gt, tracker in [
        (gt_txt, tracker_txt),
        (gt_png, tracker_png),  # a list of files and a folder
        (gt_txt, sequence.tracker),
        (tmp_path / "gt_png", tracker_txt),
    ]:
        res = evaluate_mots(gt, tracker, num_frames=len(sequence.gt), threads=2)
        assert_sequence_equal(res, theirs["0000"], f"{type(gt)} {type(tracker)}")


def test_txt_equals_arrays_for_large_masks(tmp_path):
    # Masks of thousands of pixels (pycocotools' own area() overflows past 255 on numpy 2).
    sequence = ms.make_sequence(21, n_frames=5, shape=(120, 160), n_objects=4)
    gt_txt, tracker_txt = tmp_path / "gt.txt", tmp_path / "tracker.txt"
    ms.write_txt(gt_txt, sequence.gt, is_gt=True)
    ms.write_txt(tracker_txt, sequence.tracker, is_gt=False)
    assert np.bincount(sequence.gt[sequence.gt > 0]).max() > 300
    from_txt = evaluate_mots(gt_txt, tracker_txt, num_frames=5)
    from_arrays = evaluate_mots(sequence.gt, sequence.tracker)
    for cls in from_arrays:
        assert_fields_equal(from_txt[cls], from_arrays[cls], f"txt vs arrays {cls}")


def test_crowded_frames_and_ties(tmp_path):
    # Many large objects: rows and columns with three and more pairs (the dense sim_iou),
    # HOTA frames that need the assignment, and the split rectangles' exact 0.5 ties.
    sequences = make_sequences("KITTI-MOTS", [5, 6], n_objects=14, n_frames=10)
    compare_benchmark(tmp_path, "KITTI-MOTS", sequences, png_too=False)


def test_empty_sides(tmp_path):
    sequence = ms.make_sequence(4, n_frames=6)
    empty = np.zeros_like(sequence.gt)
    sequences = {
        "0000": ms.Sequence(sequence.gt, empty),
        "0001": ms.Sequence(empty, sequence.tracker),
        "0002": ms.Sequence(empty, empty),
    }
    compare_benchmark(tmp_path, "KITTI-MOTS", sequences, png_too=False)


@pytest.mark.slow
@pytest.mark.parametrize("benchmark", ["KITTI-MOTS", "MOTSChallenge"])
def test_many_sequences_match_trackeval(tmp_path, benchmark):
    seeds = range(100, 112)
    sequences = make_sequences(benchmark, seeds, n_frames=40, n_objects=10, shape=(60, 90))
    compare_benchmark(tmp_path, benchmark, sequences)


@pytest.mark.slow
def test_long_sequences_match_trackeval(tmp_path):
    # Past 128 frames and many matches, where a different order of adding would show.
    sequences = make_sequences("KITTI-MOTS", [7, 8], n_frames=150, n_objects=20, shape=(60, 90))
    compare_benchmark(tmp_path, "KITTI-MOTS", sequences, png_too=False)


# ----------------------------------------------------------------------------- bad input


def _lines(tmp_path, name, lines):
    path = tmp_path / name
    path.write_text("".join(line + "\n" for line in lines))
    return path


def test_overlapping_masks_are_an_error(tmp_path):
    sequence = ms.make_sequence(3, n_frames=4)
    gt = _lines(tmp_path, "gt.txt", ms.rle_lines(sequence.gt, is_gt=True))
    lines = ms.rle_lines(sequence.tracker, is_gt=False)
    first = lines[0].split()
    lines.append(" ".join([first[0], "77", first[2], *first[3:]]))  # the same mask, new id
    tracker = _lines(tmp_path, "tracker.txt", lines)
    with pytest.raises(ValueError, match=r"tracker .*tracker.txt has overlapping masks"):
        evaluate_mots(gt, tracker)


def test_ground_truth_overlapping_its_ignore_region_is_an_error(tmp_path):
    stack = np.zeros((1, 10, 10), np.uint16)
    stack[0, :5] = 1001
    lines = ms.rle_lines(stack, is_gt=True)
    ignore = lines[0].split()
    lines.append(" ".join([ignore[0], "10000", "10", *ignore[3:]]))
    gt = _lines(tmp_path, "gt.txt", lines)
    with pytest.raises(ValueError, match="ground truth .*overlapping masks"):
        evaluate_mots(gt, stack)


def test_repeated_id_is_an_error(tmp_path):
    stack = np.zeros((1, 10, 10), np.uint16)
    stack[0, :3] = 1001
    stack[0, 6:] = 1002
    lines = ms.rle_lines(stack, is_gt=False)
    lines[1] = lines[1].replace(" 1002 ", " 1001 ")
    tracker = _lines(tmp_path, "tracker.txt", lines)
    with pytest.raises(ValueError, match="id 1001 more than once in frame 0"):
        evaluate_mots(stack, tracker)


def test_time_outside_the_sequence_is_an_error(tmp_path):
    stack = np.zeros((2, 10, 10), np.uint16)
    stack[:, :3] = 1001
    lines = ms.rle_lines(stack, is_gt=False, first_frame=5)
    tracker = _lines(tmp_path, "tracker.txt", lines)
    with pytest.raises(ValueError, match=r"times \[5, 6\] outside the sequence's 2 frames"):
        evaluate_mots(stack, tracker)


def test_mismatched_inputs_are_errors(tmp_path):
    stack = np.zeros((2, 10, 10), np.uint16)
    with pytest.raises(ValueError, match=r"has 2 frames but the tracker array \(3, 10, 10\) has 3"):
        evaluate_mots(stack, np.zeros((3, 10, 10), np.uint16))
    with pytest.raises(ValueError, match="frames are"):
        evaluate_mots(stack, np.zeros((2, 10, 12), np.uint16))
    with pytest.raises(TypeError, match="integers"):
        evaluate_mots(stack, stack.astype(float))
    with pytest.raises(ValueError, match="not 'truck'"):
        evaluate_mots(stack, stack, classes=["truck"])
    with pytest.raises(ValueError, match="benchmark must be"):
        evaluate_mots(stack, stack, benchmark="MOT17")
    with pytest.raises(FileNotFoundError):
        evaluate_mots(tmp_path / "missing.txt", stack)
    bad = _lines(tmp_path, "bad.txt", ["0 1 1 10 10"])
    with pytest.raises(ValueError, match="line 1: 5 columns"):
        evaluate_mots(stack, bad)
    corrupt = _lines(tmp_path, "corrupt.txt", ["0 1001 1 10 10 PP"])
    with pytest.raises(ValueError, match="corrupt.txt: the RLE does not describe 100 pixels"):
        evaluate_mots(stack, corrupt)


def test_missing_tracker_file_names_it(tmp_path):
    sequences = make_sequences("KITTI-MOTS", [1])
    gt_root, trackers_root = ms.write_benchmark(tmp_path, sequences, benchmark="KITTI-MOTS")
    os.remove(os.path.join(trackers_root, "trk", "data", "0000.txt"))
    with pytest.raises(FileNotFoundError, match="tracker trk, sequence 0000"):
        evaluate_mots_benchmark(gt_root, trackers_root, write_files=False)
    shutil.rmtree(trackers_root)


def test_command_writes_trackevals_files(tmp_path, capsys):
    from segconsist.cli import main

    sequences = make_sequences("MOTSChallenge", [31, 32])
    gt_root, trackers_root = ms.write_benchmark(tmp_path, sequences, benchmark="MOTSChallenge")
    run_trackeval(gt_root, trackers_root, "MOTSChallenge", tmp_path / "te_out")
    status = main(
        [
            "mots",
            "--benchmark",
            "MOTSChallenge",
            "--gt",
            str(gt_root),
            "--trackers",
            str(trackers_root),
            "--out",
            str(tmp_path / "ours"),
        ]
    )
    assert status == 0
    assert "pedestrian" in capsys.readouterr().out
    for name in ("pedestrian_summary.txt", "pedestrian_detailed.csv"):
        ours, theirs = tmp_path / "ours" / "trk" / name, tmp_path / "te_out" / "trk" / name
        assert ours.read_bytes() == theirs.read_bytes(), name
    status = main(["mots", "--gt", str(tmp_path / "nowhere"), "--trackers", str(trackers_root)])
    assert status == 1
    assert "no sequence map" in capsys.readouterr().err
