"""``segconsist.compare`` through the Rust decoder and through Pillow: the same results.

With ``decoder="auto"`` (the default) folders and TIFF files are read in Rust a chunk at a
time: plain labels decoded and counted in one call per chunk (``_scoring.ChunkReader``),
components and linking from frames decoded in Rust into stacks. ``decoder="pillow"`` reads
pair by pair with Pillow and tifffile, as before. Every test here compares the two.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")
pytest.importorskip("PIL")
tifffile = pytest.importorskip("tifffile")
import segconsist  # noqa: E402
from jobdata import FAST, outputs_equal, traffic, write_folder, write_source  # noqa: E402
from segconsist import io  # noqa: E402
from segconsist._job import scoring as _scoring  # noqa: E402
from segconsist.cli import main  # noqa: E402

HIGHWAY = Path(__file__).resolve().parents[2] / "data" / "highway"
MODES = {
    "labels": dict(ignore_a=[3], ignore_b=[11]),
    "components": dict(components=True, min_size=2),
    "link-components": dict(components=True, link=True),
    "link-labels": dict(link=True),
}


def _same(first, second) -> None:
    """Two comparisons agree on every stored table and on every table derived from them."""
    pd.testing.assert_frame_equal(first.table, second.table)
    pd.testing.assert_frame_equal(first.summary, second.summary)
    pd.testing.assert_frame_equal(first.review, second.review)
    for name in ("numbers", "touching", "map_offsets", "map_keys", "map_ids"):
        np.testing.assert_array_equal(
            getattr(first._tables, name), getattr(second._tables, name), err_msg=name
        )
    overlaps = (first._tables.frame_overlaps, second._tables.frame_overlaps)
    for name in overlaps[0].COLUMNS:
        got, want = (getattr(o, name) for o in overlaps)
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)


def _both(a, b, **options):
    """compare() with the Rust decoder and with Pillow."""
    return [
        segconsist.compare(a, b, progress=False, decoder=decoder, **options)
        for decoder in ("auto", "pillow")
    ]


@pytest.fixture
def no_frame_by_frame(monkeypatch):
    """Fail if the scoring reads a pair of frames through read_pairs (the Pillow path)."""

    def refuse(*args, **kwargs):
        raise AssertionError("read_pairs was called: the Rust chunk reader was not used")

    monkeypatch.setattr(_scoring, "read_pairs", refuse)


@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("kind", ["png16", "png8", "palette", "tiff", "multitiff"])
def test_both_decoders_give_the_same_comparison(tmp_path, kind, mode):
    a, b = traffic(n_frames=11)
    if mode.startswith(("components", "link-components")):
        a = np.where(a > 0, 255, 0).astype(np.uint16)
        a[:, 0, :5] = 3  # an ignored value on the image border
    a_path = write_source(tmp_path / "a", a, kind)
    b_path = write_source(tmp_path / "b", b, kind)
    mask = np.ones(a.shape[1:], bool)
    mask[:, :3] = False  # the mask's edge is then the edge of the view
    options = dict(MODES[mode], chunk_frames=4, threads=2)
    if mode.startswith("components"):
        options["ignore_a"] = [3]
    for extra in ({}, {"mask": mask}):
        rust, pillow = _both(a_path, b_path, **options, **extra)
        _same(rust, pillow)
        touching = rust._tables.touching
        assert touching.any() and not touching.all()


def test_the_rust_chunk_reader_is_used_and_counts_once_per_chunk(
    tmp_path, monkeypatch, no_frame_by_frame
):
    a, b = traffic(n_frames=10)
    a_path, b_path = (write_source(tmp_path / s, x, "png16") for s, x in (("a", a), ("b", b)))
    calls = []
    count_items = _scoring.count_items

    def counted(items_a, items_b, **kwargs):
        calls.append(len(items_a))
        return count_items(items_a, items_b, **kwargs)

    monkeypatch.setattr(_scoring, "count_items", counted)
    segconsist.compare(a_path, b_path, progress=False, chunk_frames=4)
    assert calls == [4, 4, 2]
    calls.clear()
    # objects from A: frames decoded in Rust and linked here, never a call of read_pairs
    segconsist.compare(a_path, b_path, progress=False, chunk_frames=4, link=True)
    assert calls == []
    monkeypatch.undo()
    # Pillow: pair by pair, through read_pairs
    reads = []
    read_pairs = _scoring.read_pairs

    def logged(source_a, source_b, numbers, **kwargs):
        numbers = list(numbers)
        reads.append(len(numbers))
        return read_pairs(source_a, source_b, numbers, **kwargs)

    monkeypatch.setattr(_scoring, "read_pairs", logged)
    segconsist.compare(a_path, b_path, progress=False, chunk_frames=4, decoder="pillow")
    assert reads == [10]


@pytest.mark.slow
def test_synthetic_16_bit_frames(tmp_path):
    """Labels over the whole 16-bit range, a mask, ignored labels, several chunks."""
    rng = np.random.default_rng(7)
    n, shape = 9, (40, 56)
    ids = rng.choice(np.arange(1, 2**16, dtype=np.uint16), size=30, replace=False)
    rows, cols = np.indices(shape)
    a = np.zeros((n,) + shape, np.uint16)
    b = np.zeros((n,) + shape, np.uint16)
    for t in range(n):
        cells = ((rows + 3 * t) // 8) * 7 + (cols + t) // 8
        a[t] = ids[cells % len(ids)]
        a[t][rng.random(shape) < 0.05] = 0
        b[t] = ids[(cells + (rows % 3 == 0)) % len(ids)] ^ 0x8000
    a[:, :, -1] = 65535
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    mask = np.ones(shape, bool)
    mask[5:9, 10:30] = False
    options = dict(
        ignore_a=[int(ids[0])], ignore_b=[int(ids[1]) ^ 0x8000], mask=mask, chunk_frames=4
    )
    for threads in (1, 2):
        rust, pillow = _both(tmp_path / "a", tmp_path / "b", threads=threads, **options)
        _same(rust, pillow)
        assert rust._tables.frame_overlaps.labels_a.max() == 65535
        touching = rust._tables.touching
        assert touching.any() and not touching.all()
    # written out, both give the same files
    for decoder in ("auto", "pillow"):
        segconsist.compare(
            tmp_path / "a",
            tmp_path / "b",
            tmp_path / decoder,
            progress=False,
            decoder=decoder,
            **options,
            **FAST,
        )
    outputs_equal(tmp_path / "auto", tmp_path / "pillow")
    for name in sorted(p.name for p in (tmp_path / "auto" / "parts").iterdir()):
        got = np.load(tmp_path / "auto" / "parts" / name)
        want = np.load(tmp_path / "pillow" / "parts" / name)
        assert got.files == want.files
        for key in want.files:
            assert got[key].dtype == want[key].dtype, key
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)


@pytest.mark.skipif(not (HIGHWAY / "groundtruth").is_dir(), reason="no bundled demo data")
@pytest.mark.parametrize(
    "options",
    [
        dict(components=True, link=True, foreground_a=(255,), ignore_a=(85, 170), min_size=30),
        dict(ignore_a=(85, 170), ignore_b=(0,)),
    ],
    ids=["demo", "labels"],
)
@pytest.mark.slow
def test_demo_data_through_both_decoders(options, no_frame_by_frame):
    frames = (470, 590)
    rust = segconsist.compare(
        HIGHWAY / "groundtruth", HIGHWAY / "motion", progress=False, frames=frames, **options
    )
    with pytest.MonkeyPatch.context() as patch:  # the Pillow path reads through read_pairs
        patch.setattr(_scoring, "read_pairs", io.read_pairs)
        pillow = segconsist.compare(
            HIGHWAY / "groundtruth",
            HIGHWAY / "motion",
            progress=False,
            frames=frames,
            decoder="pillow",
            **options,
        )
    _same(rust, pillow)
    assert len(rust.frames) == 120


def test_files_only_tifffile_reads_fall_back_to_it(tmp_path):
    """Grey saved as RGB TIFF: the Rust decoder leaves it to tifffile, with the same result;
    decoder="rust" refuses it with the file's name."""
    a, b = traffic(n_frames=7)
    write_folder(tmp_path / "a", a, "tiff")
    write_folder(tmp_path / "b", b, "png16")
    colour = np.repeat(a[4, :, :, None], 3, axis=2).astype(np.uint8)
    tifffile.imwrite(tmp_path / "a" / "f000004.tif", colour, photometric="rgb")
    for mode in ("labels", "link-labels"):
        rust, pillow = _both(tmp_path / "a", tmp_path / "b", chunk_frames=3, **MODES[mode])
        _same(rust, pillow)
        with pytest.raises(segconsist.ComparisonError, match=r"f000004.tif \(frame 4\).*rust"):
            segconsist.compare(
                tmp_path / "a", tmp_path / "b", progress=False, decoder="rust", **MODES[mode]
            )


@pytest.mark.parametrize("mode", ["labels", "link-labels"])
def test_bad_frames_give_the_errors_of_the_frame_by_frame_path(tmp_path, mode):
    a, b = traffic(n_frames=9)
    write_folder(tmp_path / "a", a, "png16")
    write_folder(tmp_path / "b", b, "png16")
    options = dict(MODES[mode], chunk_frames=3)
    # a truncated file of A in the second chunk and a broken one of B before it
    data = (tmp_path / "a" / "f000005.png").read_bytes()
    (tmp_path / "a" / "f000005.png").write_bytes(data[: len(data) // 2])
    (tmp_path / "b" / "f000004.png").write_bytes(b"not a png at all")
    messages = []
    for decoder in ("auto", "pillow"):
        out = tmp_path / f"out-{decoder}"
        with pytest.raises(segconsist.ComparisonError) as caught:
            segconsist.compare(
                tmp_path / "a", tmp_path / "b", out, progress=False, decoder=decoder, **options
            )
        messages.append(str(caught.value))
        assert "f000004.png (frame 4)" in messages[-1]
        assert "3 frames computed so far are kept" in messages[-1]
    # The frames of a chunk with another shape than the source's are refused as before,
    # even when A and B agree within the chunk.
    a, b = traffic(n_frames=9)
    for side, stack in (("c", a), ("d", b)):
        write_folder(tmp_path / side, stack, "png16")
        write_folder(tmp_path / side, stack[3:6, :20], "png16", first=3)
    for decoder in ("auto", "pillow"):
        with pytest.raises(segconsist.ComparisonError, match=r"f000003.png \(frame 3\) has shape"):
            segconsist.compare(
                tmp_path / "c", tmp_path / "d", progress=False, decoder=decoder, **options
            )


@pytest.mark.slow
def test_decoder_option_on_the_command_and_in_python(tmp_path, capsys):
    a, b = traffic(n_frames=6)
    write_folder(tmp_path / "a", a, "png8")
    write_folder(tmp_path / "b", b, "png16")
    for decoder in ("auto", "rust", "pillow"):
        out = tmp_path / decoder
        argv = ["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out)]
        argv += ["--decoder", decoder, "--quiet", "--review-crops", "1"]
        assert main(argv) == 0
    capsys.readouterr()
    outputs_equal(tmp_path / "auto", tmp_path / "pillow")
    outputs_equal(tmp_path / "auto", tmp_path / "rust")
    with pytest.raises(segconsist.ComparisonError, match="decoder='fast': expected one of"):
        segconsist.compare(a, b, decoder="fast")
    # arrays in memory have no files to decode: the option changes nothing for them
    _same(*_both(a, b))
    npy = write_source(tmp_path / "stack", a, "npy")
    _same(*_both(npy, tmp_path / "b"))
