"""The comparison job through its Python API, ``segconsist.compare``: formats, tables, the
output folder, in memory, resuming after a kill, bad input, progress and the report."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")
pytest.importorskip("tqdm")
pytest.importorskip("PIL")
pytest.importorskip("tifffile")
from PIL import Image  # noqa: E402

import segconsist  # noqa: E402
from jobdata import (  # noqa: E402
    FAST,
    SHAPE,
    assert_matches_reference,
    manifest,
    outputs_equal,
    read_table,
    temporaries,
    traffic,
    write_folder,
    write_source,
)
from segconsist._job import journal as _journal  # noqa: E402
from segconsist.harness import Interrupted  # noqa: E402
from segconsist.io import ComponentLinker, open_frames  # noqa: E402

FAULTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "faults.py")

# ----------------------------------------------------------------------------------------------
# Formats and the per-frame table


@pytest.mark.parametrize(
    "kind", ["png8", "png16", "palette", "tiff", "multitiff", "npy", "npz", "zarr"]
)
@pytest.mark.slow
def test_formats_give_the_table_of_consistency(tmp_path, kind):
    a, b = traffic()
    path_a = write_source(tmp_path / "a", a, kind)
    path_b = write_source(tmp_path / "b", b, "png16" if kind == "palette" else kind)
    out = tmp_path / "out"
    segconsist.compare(path_a, path_b, out, chunk_frames=5, **FAST, progress=False)

    table = read_table(out)
    reference = segconsist.consistency(a, b, frame_numbers=np.arange(len(a))).table
    assert_matches_reference(table, reference)
    assert set(table["category"].unique()) <= set(segconsist.CATEGORIES)

    csv = pd.read_csv(out / "table.csv")
    assert csv["max_consistency"].tolist() == pytest.approx(table["max_consistency"].tolist())
    summary = pd.read_csv(out / "summary.csv", index_col="object")
    assert summary.loc["total", "n_frames"] == len(table)
    for obj in (1, 2, 3):
        assert (out / "figures" / f"object-{obj:06d}.png").is_file()
    assert (out / "review.csv").is_file()
    page = (out / "report.html").read_text()
    assert page.index('id="summary"') < page.index('id="review"') < page.index('id="objects"')
    assert manifest(out)["complete"] is True
    assert temporaries(out) == []


@pytest.mark.slow
def test_outputs_are_well_formed(tmp_path):
    a, b = traffic(n_frames=20)
    write_folder(tmp_path / "a", a, "png16", first=100)
    write_folder(tmp_path / "b", b, "png16", first=100)
    out = tmp_path / "out"
    segconsist.compare(
        tmp_path / "a",
        tmp_path / "b",
        out,
        threads=2,
        review_crops=3,
        crops_per_stretch=2,
        progress=False,
    )

    table = read_table(out)
    assert table["frame"].min() == 100 and table["frame"].max() == 119
    review = pd.read_csv(out / "review.csv")
    review = review[review["kind"] == "critical"]  # the other patterns follow them
    assert review["n_frames"].tolist() == sorted(review["n_frames"], reverse=True)
    crops = sorted((out / "crops").iterdir())
    assert crops and all(Image.open(p).size[0] > 0 for p in crops)
    for rank in range(min(3, len(review))):
        frames = [int(f) for f in str(review.loc[rank, "crop_frames"]).split()]
        obj = review.loc[rank, "object"]
        for frame in frames:
            assert review.loc[rank, "first_frame"] <= frame <= review.loc[rank, "last_frame"]
            assert (out / "crops" / f"object-{obj:06d}_frame-{frame:06d}_best.png").is_file()
    # one self-contained page: every image embedded, nothing fetched from elsewhere
    page = (out / "report.html").read_text()
    sources = [part.split('"', 1)[0] for part in page.split(' src="')[1:]]
    assert sources and all(src.startswith("data:image/png;base64,") for src in sources)
    assert 'href="http' not in page and "<link" not in page
    written = set(manifest(out)["outputs"])
    assert {"table.parquet", "table.csv", "summary.csv", "review.csv", "report.html"} <= written
    assert all((out / name).is_file() for name in written)


@pytest.mark.slow
def test_threads_do_not_change_the_results(tmp_path):
    a, b = traffic(n_frames=15)
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    for threads in ("1", "2"):
        segconsist.compare(
            tmp_path / "a",
            tmp_path / "b",
            tmp_path / threads,
            threads=int(threads),
            chunk_frames=4,
            **FAST,
            progress=False,
        )
    outputs_equal(tmp_path / "1", tmp_path / "2")


@pytest.mark.slow
def test_components_and_linking_of_a_foreground_mask(tmp_path):
    a, b = traffic(n_frames=14)
    mask = np.where(a > 0, 255, 0).astype(np.uint8)
    mask[:, 0, :] = 170  # a band to ignore
    mask[:, 10, :] = 50  # counts as background
    write_folder(tmp_path / "a", mask, "png8")
    write_folder(tmp_path / "b", b, "png16")
    out = tmp_path / "out"
    segconsist.compare(
        tmp_path / "a",
        tmp_path / "b",
        out,
        components=True,
        link=True,
        foreground_a=[255],
        ignore_a=[170],
        chunk_frames=4,
        **FAST,
        progress=False,
    )

    linker = ComponentLinker()
    ignored = np.uint32(2**32 - 1)
    linked = np.stack([np.where(m == 170, ignored, linker(m == 255)) for m in mask])
    reference = segconsist.consistency(linked, b, ignore_a=[int(ignored)]).table
    assert_matches_reference(read_table(out), reference)


@pytest.mark.slow
def test_mask_and_speeds(tmp_path):
    a, b = traffic(n_frames=12)
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    roi = np.ones(SHAPE, bool)
    roi[:, 25:] = False
    Image.fromarray(roi.astype(np.uint8) * 255).save(tmp_path / "roi.png")
    speeds = pd.DataFrame(
        {
            "frame": np.repeat(np.arange(12), 3),
            "object": np.tile([1, 2, 3], 12),
            "speed": np.tile([1.0, 2.0, 0.0], 12),
        }
    )
    speeds.to_csv(tmp_path / "speeds.csv", index=False)
    out = tmp_path / "out"
    segconsist.compare(
        tmp_path / "a",
        tmp_path / "b",
        out,
        mask=tmp_path / "roi.png",
        speeds=tmp_path / "speeds.csv",
        **FAST,
        progress=False,
    )

    reference = segconsist.consistency(a, b, mask=roi).table
    assert_matches_reference(read_table(out), reference)
    summary = pd.read_csv(out / "summary.csv", index_col="object")
    # object 3 never moves: every step not good is standing
    assert summary.loc["3", "standing"] + summary.loc["3", "good"] == summary.loc["3", "n_frames"]
    assert summary.loc["3", "standing"] > 0


@pytest.mark.slow
def test_mot_boxes_as_a(tmp_path):
    _, b = traffic(n_frames=6)
    write_folder(tmp_path / "b", b, "png16", first=1)
    lines = [
        f"{t},{k},{3 + 2 * t + 8 * k},{4 + 6 * k},6,5,1,-1,-1,-1"
        for t in range(1, 7)
        for k in (1, 2)
    ]
    (tmp_path / "tracks.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    segconsist.compare(
        tmp_path / "tracks.txt", tmp_path / "b", out, mot_origin=1, **FAST, progress=False
    )

    a = open_frames(tmp_path / "tracks.txt", shape=SHAPE, origin=1)
    reference = segconsist.consistency(np.stack(list(a)), b, frame_numbers=a.numbers).table
    assert_matches_reference(read_table(out), reference)


@pytest.mark.slow
def test_mot_boxes_as_a_on_some_frames(tmp_path):
    # frames= chooses frames of the tracker source (FrameSource.select), which once lost the
    # shape its boxes are drawn at: the comparison failed before its first frame.
    _, b = traffic(n_frames=6)
    write_folder(tmp_path / "b", b, "png16", first=1)
    lines = [f"{t},1,{3 + 2 * t},4,6,5" for t in range(1, 7)]
    (tmp_path / "tracks.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    result = segconsist.compare(
        tmp_path / "tracks.txt", tmp_path / "b", out, frames=(3, None), **FAST, progress=False
    )
    assert result.frames.tolist() == [3, 4, 5, 6]
    a = open_frames(tmp_path / "tracks.txt", shape=SHAPE, frames=slice(3, None))
    reference = segconsist.consistency(np.stack(list(a)), b[2:], frame_numbers=a.numbers).table
    assert_matches_reference(read_table(out), reference)
    assert (out / "report.html").is_file()


@pytest.mark.slow
def test_polygons_as_a(tmp_path):
    _, b = traffic(n_frames=4)
    write_folder(tmp_path / "b", b, "png16", first=10)
    document = {
        "frames": {
            str(10 + t): {"5": [[2 + t, 3], [9 + t, 3], [9 + t, 8], [2 + t, 8]]} for t in range(4)
        }
    }
    (tmp_path / "outline.json").write_text(json.dumps(document))
    out = tmp_path / "out"
    segconsist.compare(tmp_path / "outline.json", tmp_path / "b", out, **FAST, progress=False)
    table = read_table(out)
    assert table["object"].unique().tolist() == [5]
    assert table["frame"].tolist() == [10, 11, 12, 13]
    assert (table["area"] == 8 * 6).all()


@pytest.mark.slow
def test_frames_option_selects_numbers(tmp_path):
    a, b = traffic(n_frames=12)
    write_folder(tmp_path / "a", a, "png16", first=100)
    write_folder(tmp_path / "b", b, "png16", first=100)
    out = tmp_path / "out"
    segconsist.compare(
        tmp_path / "a", tmp_path / "b", out, frames=(103, 107), **FAST, progress=False
    )
    assert sorted(read_table(out)["frame"].unique()) == [103, 104, 105, 106]


# ----------------------------------------------------------------------------------------------
# In memory


def assert_same_comparison(first, second) -> None:
    pd.testing.assert_frame_equal(first.table, second.table)
    pd.testing.assert_frame_equal(first.summary, second.summary)
    pd.testing.assert_frame_equal(first.review, second.review)


@pytest.mark.slow
def test_in_memory_gives_the_numbers_of_the_folder_run(tmp_path):
    a, b = traffic(n_frames=13)
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    on_disk = segconsist.compare(
        tmp_path / "a", tmp_path / "b", tmp_path / "out", chunk_frames=4, progress=False, **FAST
    )
    in_memory = segconsist.compare(a, b, progress=False)
    assert in_memory.out is None and in_memory.paths == []
    assert_same_comparison(in_memory, on_disk)
    pd.testing.assert_frame_equal(read_table(tmp_path / "out"), on_disk.table)
    assert on_disk.frames.tolist() == list(range(13)) and on_disk.frame_shape == SHAPE
    assert {path.name for path in on_disk.paths} >= {"report.html", "table.parquet"}
    assert all(path.is_file() for path in on_disk.paths)
    assert isinstance(on_disk.consistency, segconsist.Consistency)
    reference = segconsist.consistency(a, b, frame_numbers=np.arange(13)).table
    assert_matches_reference(in_memory.table, reference)
    # nothing was written for the in-memory call
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "out"]


@pytest.mark.slow
def test_in_memory_links_components_as_the_folder_run(tmp_path):
    a, b = traffic(n_frames=11)
    mask = np.where(a > 0, 255, 0).astype(np.uint8)
    mask[:, 0, :] = 170
    options = dict(components=True, link=True, foreground_a=[255], ignore_a=[170], min_size=2)
    write_folder(tmp_path / "a", mask, "png8")
    write_folder(tmp_path / "b", b, "png16")
    on_disk = segconsist.compare(
        tmp_path / "a",
        tmp_path / "b",
        tmp_path / "out",
        chunk_frames=3,
        progress=False,
        **options,
        **FAST,
    )
    in_memory = segconsist.compare(list(mask), b, progress=False, **options)
    assert_same_comparison(in_memory, on_disk)
    assert in_memory.settings.mode == "link-components"


def test_progress_callable_sees_every_frame():
    a, b = traffic(n_frames=7)
    seen = []
    segconsist.compare(a, b, progress=lambda done, total: seen.append((done, total)))
    assert seen[0] == (0, 7) and seen[-1] == (7, 7)
    assert [done for done, _ in seen] == sorted(done for done, _ in seen)


@pytest.mark.slow
def test_report_switches_and_rewriting_the_report(tmp_path):
    a, b = traffic(n_frames=9)
    out = tmp_path / "out"
    c = segconsist.compare(a, b, out, report=False, progress=False, **FAST)
    assert c.paths == [] and not (out / "report.html").exists()
    assert manifest(out)["complete"] is False and len(manifest(out)["chunks"]) == 1
    written = c.report()
    assert (out / "report.html").is_file() and (out / "figures").is_dir()
    assert set(written) == {out / name for name in manifest(out)["outputs"]}
    assert manifest(out)["complete"] is True
    # called again: nothing recomputed, the stored tables give the same numbers
    again = segconsist.compare(a, b, out, progress=False, **FAST)
    assert_same_comparison(again, c)
    assert len(manifest(out)["attempts"]) == 1

    plain = segconsist.compare(a, b, progress=False, figures=False)
    paths = plain.report(tmp_path / "plain")
    assert (tmp_path / "plain" / "report.html") in paths
    assert not (tmp_path / "plain" / "figures").exists()
    with pytest.raises(segconsist.ComparisonError, match="in memory"):
        plain.report()


# ----------------------------------------------------------------------------------------------
# Bad input: exceptions a caller can catch, never SystemExit


def test_bad_input_raises_what_a_caller_can_catch(tmp_path):
    a, b = traffic(n_frames=4)
    cases = [
        (dict(a=tmp_path / "nowhere", b=b), "no such file or folder"),
        (dict(a=a, b=b, foreground_a=[3]), "--foreground-a needs --components"),
        (dict(a=a, b=b, min_size=5), "--min-size and --connectivity need"),
        (dict(a=a, b=b, threshold=1.5), r"threshold=1.5: must lie in \[0, 1\]"),
        (dict(a=a, b=b, min_frames=0), "min_frames=0: must be 1 or more"),
        (dict(a=a, b=b, mask=np.ones((3, 3))), r"mask has shape \(3, 3\)"),
        (dict(a=a, b=b, frames=(100, 200)), "none of its frames"),
        (dict(a=a, b=b, link=True, dask=True), "--link cannot run with --dask"),
        (dict(a=a[:, :, :5], b=b), "shape"),
    ]
    for options, message in cases:
        with pytest.raises(segconsist.ComparisonError, match=message):
            segconsist.compare(progress=False, **options)
    for options in (dict(threshold="high"), dict(threads=1.5), dict(progress="yes")):
        with pytest.raises(TypeError):
            segconsist.compare(a, b, **options)
    assert issubclass(segconsist.ComparisonError, ValueError)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(segconsist.ComparisonError, match="files segconsist did not write"):
        segconsist.compare(a, b, foreign, progress=False)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    with pytest.raises(TypeError):
        segconsist.compare(a, b, None, False)  # options are keyword-only


# ----------------------------------------------------------------------------------------------
# Interrupted and resumed


@pytest.mark.slow
def test_an_interrupted_compare_resumes_to_the_same_tables(tmp_path, monkeypatch):
    a, b = traffic(n_frames=14)
    whole = segconsist.compare(a, b, tmp_path / "whole", chunk_frames=3, progress=False, **FAST)
    out = tmp_path / "out"
    write_chunk = _journal.OutputFolder.write_chunk
    calls = []

    def stop_after_two(self, *args, **kwargs):
        write_chunk(self, *args, **kwargs)
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(_journal.OutputFolder, "write_chunk", stop_after_two)
    with pytest.raises(Interrupted, match="6 of 14 frames are kept"):
        segconsist.compare(a, b, out, chunk_frames=3, progress=False, **FAST)
    assert sorted(manifest(out)["chunks"]) == ["0", "1"]
    monkeypatch.undo()
    resumed = segconsist.compare(a, b, out, chunk_frames=3, progress=False, **FAST)
    assert_same_comparison(resumed, whole)
    assert {entry["attempt"] for entry in manifest(out)["chunks"].values()} == {1, 2}
    outputs_equal(out, tmp_path / "whole")


@pytest.mark.slow
@pytest.mark.parametrize("link", [False, True])
def test_compare_killed_mid_way_resumes_to_the_same_tables(tmp_path, link):
    a, b = traffic(n_frames=16)
    if link:
        write_folder(tmp_path / "a", np.where(a > 0, 255, 0).astype(np.uint8), "png8")
        options = dict(components=True, link=True)
    else:
        write_folder(tmp_path / "a", a, "png16")
        options = {}
    write_folder(tmp_path / "b", b, "png16")
    options.update(chunk_frames=3, **FAST)
    out = tmp_path / "out"
    # A Python process that calls compare() and is SIGKILLed while writing its third chunk.
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {os.path.dirname(FAULTS)!r})
        import faults, segconsist
        faults.install(crash_after=2)
        segconsist.compare({str(tmp_path / "a")!r}, {str(tmp_path / "b")!r}, {str(out)!r},
                           progress=False, **{options!r})
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == -signal.SIGKILL, done.stderr
    assert sorted(manifest(out)["chunks"]) == ["0", "1"]
    assert [name.split(".tmp-")[0] for name in temporaries(out)] == ["parts/part-000002.npz"]
    assert not (out / "report.html").exists()

    resumed = segconsist.compare(tmp_path / "a", tmp_path / "b", out, progress=False, **options)
    assert temporaries(out) == []
    assert [entry["attempt"] for _, entry in sorted(manifest(out)["chunks"].items())] == [
        1,
        1,
        2,
        2,
        2,
        2,
    ]
    whole = segconsist.compare(
        tmp_path / "a", tmp_path / "b", tmp_path / "whole", progress=False, **options
    )
    assert_same_comparison(resumed, whole)
    outputs_equal(out, tmp_path / "whole")
    in_memory = segconsist.compare(tmp_path / "a", tmp_path / "b", progress=False, **options)
    assert_same_comparison(in_memory, whole)
