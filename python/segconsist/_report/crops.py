"""The report's crops, drawn with numpy and Pillow: one object of A against B's segments.

Colours as in :func:`segconsist.plot.plot_overlay`: A_i green, its best segment red, their
intersection blue, over the video frame when there is one (else grey); the other segments in
shades of purple and a background-like one in ochre, so that no two meanings share a hue
(:data:`SWATCHES`). The outlines of A_i and of the best segment are drawn over the fills, so a
segment that lies inside the object still shows red. The video is scaled smoothly to the crop's
size and the labels by nearest neighbour, so that fills and outlines stay exact at the crop's
pixel size. The frame-by-frame strips of the review (:class:`StripWriter`) are tiles of one
JPEG image, shown a tile at a time.
"""

from __future__ import annotations

import functools
import io
from typing import Any

import numpy as np

from ..plot import ALPHA, BLUE, GREEN, RED, best_segment, blend

__all__ = [
    "overlay_crop",
    "StripWriter",
    "strip_tile",
    "TILE",
    "SWATCHES",
    "OBJECT",
    "BEST",
    "INTERSECTION",
    "OTHER",
    "BACKGROUND_SEGMENT",
]

#: The size (width, height) of one tile of a review strip, in pixels.
TILE = (192, 144)
_TILE_COLUMNS = 12
# the largest segment of a "segments" crop (B's stationary, background-like segment)
LARGEST = np.array([0.85, 0.72, 0.35])
_OUTLINE_GREEN = np.array([0.0, 0.95, 0.0])
_OUTLINE_RED = np.array([1.0, 0.1, 0.1])
#: A segment this many times the object's area is drawn as the background-like one.
BACKGROUND_LIKE = 5
#: The other segments of a "segments" crop: shades of one hue (purple), none of the others'.
OTHER_SEGMENTS = np.array(
    [
        [0.58, 0.40, 0.74],
        [0.85, 0.45, 0.85],
        [0.42, 0.22, 0.58],
        [0.76, 0.62, 0.92],
        [0.66, 0.20, 0.56],
        [0.95, 0.70, 0.95],
    ]
)

#: What each colour of a crop means, as the legends say it.
OBJECT = "object (A)"
BEST = "best segment (B)"
INTERSECTION = "intersection"
OTHER = "other segments (a shade of purple each)"
BACKGROUND_SEGMENT = "large, background-like segment"
#: The colour of each meaning: no two share a hue.
SWATCHES = {
    OBJECT: GREEN,
    BEST: RED,
    INTERSECTION: BLUE,
    OTHER: OTHER_SEGMENTS[0],
    BACKGROUND_SEGMENT: LARGEST,
}
_VIDEO_ALPHA = 0.45  # the fills over a video frame: the vehicle must show through


def _u8(colour: np.ndarray) -> tuple[int, int, int]:
    r, g, b = (int(v * 255 + 0.5) for v in colour)
    return (r, g, b)


#: The fill of a best-segment crop's pixel by its code: 1 the object, 2 the best segment, 3 both.
_CODE_PALETTE = [v for colour in ((0, 0, 0), _u8(GREEN), _u8(RED), _u8(BLUE)) for v in colour]


def _edge(mask: np.ndarray) -> np.ndarray:
    """The pixels of ``mask`` with a 4-neighbour outside it (or on the picture's border)."""
    inner = np.zeros_like(mask)
    inner[1:-1, 1:-1] = mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
    return mask & ~inner


def _base(video: np.ndarray | None, box: tuple[slice, slice], size: tuple[int, int]):
    """The crop's background as a Pillow image of ``size``: the video frame, a little darkened
    and scaled smoothly (bilinear), else grey."""
    from PIL import Image

    if video is None:
        return Image.new("RGB", size, (128, 128, 128))
    crop = np.asarray(video[box], dtype=np.float32) * np.float32(0.8) + np.float32(12.75)
    image = Image.fromarray(crop.astype(np.uint8))
    return image if image.size == size else image.resize(size, Image.Resampling.BILINEAR)


def _enlarged(values: np.ndarray, size: tuple[int, int]):
    """A uint8 image (H, W) or (H, W, 3) at ``size``, by nearest neighbour (Pillow's)."""
    from PIL import Image

    return Image.fromarray(values).resize(size, Image.Resampling.NEAREST)


@functools.lru_cache(maxsize=1)
def _font():
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=11)
    except TypeError:  # Pillow < 10.1: the bitmap font
        return ImageFont.load_default()


def _with_legend(picture: np.ndarray, items: list[tuple[tuple[int, int, int], str]]):
    """The picture with a white band below it naming each colour (rows as needed)."""
    from PIL import Image, ImageDraw

    font = _font()
    width = max(picture.shape[1], 180)
    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    rows: list[list[tuple[tuple[int, int, int], str, int]]] = [[]]
    x = 4
    for colour, text in items:
        size = 14 + int(measure.textlength(text, font=font)) + 10
        if x + size > width and rows[-1]:
            rows.append([])
            x = 4
        rows[-1].append((colour, text, x))
        x += size
    band = 15 * len(rows) + 3
    image = Image.new("RGB", (width, picture.shape[0] + band), (255, 255, 255))
    image.paste(Image.fromarray(picture), (0, 0))
    draw = ImageDraw.Draw(image)
    for k, row in enumerate(rows):
        y = picture.shape[0] + 3 + 15 * k
        for colour, text, x in row:
            draw.rectangle((x, y + 1, x + 10, y + 11), fill=colour, outline=(60, 60, 60))
            draw.text((x + 14, y), text, fill=(30, 30, 30), font=font)
    return np.asarray(image)


def _paint(
    a: np.ndarray,
    b: np.ndarray,
    obj: int,
    box: tuple[slice, slice],
    *,
    background_b: int,
    all_segments: bool,
    video: np.ndarray | None,
    size: tuple[int, int],
    best: Any = "find",
    inside: np.ndarray | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The crop ``box`` of the frame, painted at ``size`` (width, height) as uint8 RGB.

    ``best``: the best segment when the table already knows it (None: no segment);
    ``inside``: ``a == obj`` when the caller has it."""
    from PIL import Image

    if inside is None:
        inside = a == obj
    if isinstance(best, str):
        segments, best, best_iou = best_segment(inside, b, background_b=background_b)
        best = None if best is None else int(best)
    else:
        segments, best_iou = np.empty(0), float("nan")
    about: dict[str, Any] = {"best_segment": best, "iou": best_iou, "n_segments": segments.size}
    base = _base(video, box, size)
    alpha = ALPHA if video is None else _VIDEO_ALPHA
    if all_segments:
        picture, about["largest_segment"] = _paint_segments(
            inside, b, box, segments, base=base, alpha=alpha
        )
        return picture, about
    # One code per crop pixel (1: the object, 2: the best segment, 3: both), enlarged once by
    # nearest neighbour: the fills, what is painted and both outlines all come from it.
    obj_crop = inside[box]
    code = obj_crop.astype(np.uint8)
    if best is not None:
        code |= (b[box] == best).astype(np.uint8) << 1
    enlarged = _enlarged(code, size)
    fills = enlarged.copy()
    fills.putpalette(_CODE_PALETTE)  # the codes' colours, looked up by Pillow in C
    code = np.asarray(enlarged)
    # painted where a code is set: a 1-bit mask (Image.point would first round its table)
    picture = _laid_over(base, fills.convert("RGB"), Image.fromarray(code > 0), alpha)
    # outlines over the fills, one crop pixel wide
    outlines = [(_edge(code >= 2), _OUTLINE_RED)] if best is not None else []
    outlines.append((_edge((code & 1) > 0), _OUTLINE_GREEN))
    return _outlined(picture, outlines), about


def _laid_over(base: Any, fills: Any, cover: Any, alpha: float) -> Any:
    """The fills (an RGB image of the base's size) blended over the base where the ``cover``
    mask (an 8-bit image, 255 where painted) is set, as a Pillow image."""
    from PIL import Image

    # Pillow blends and composites in C
    return Image.composite(Image.blend(base, fills, alpha), base, cover)


def _outlined(picture: Any, outlines: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The Pillow image with each ``(mask, colour)`` painted in turn, as a uint8 array.

    Pillow paints a colour through a mask in C; numpy's assignment through a boolean mask
    cost more than the rest of a strip tile's painting."""
    from PIL import Image

    for mask, colour in outlines:
        picture.paste(_u8(colour), mask=Image.fromarray(mask))
    return np.array(picture)


def _paint_segments(
    inside: np.ndarray,
    b: np.ndarray,
    box: tuple[slice, slice],
    segments: np.ndarray,
    *,
    base: Any,
    alpha: float,
) -> tuple[np.ndarray, int | None]:
    """Every overlapping segment in a shade of purple (the background-like one ochre) and the
    object's outline; returns the picture and the background-like segment (or None)."""
    size = base.size
    obj_crop, seg_crop = inside[box], b[box]
    colour = np.zeros(obj_crop.shape + (3,))  # what each crop pixel is painted, at full alpha
    largest = None
    if segments.size:
        # the background-like segment: the largest, when it dwarfs the object
        sizes = [np.count_nonzero(b == s) for s in segments]
        if max(sizes) >= BACKGROUND_LIKE * np.count_nonzero(inside):
            largest = int(segments[int(np.argmax(sizes))])
    others = [s for s in segments if s != largest]
    blend(
        colour,
        obj_crop,
        seg_crop,
        others,
        None,
        all_segments=True,
        alpha=1.0,
        palette=OTHER_SEGMENTS,
    )
    painted = np.isin(seg_crop, segments)
    if largest is not None:
        colour[seg_crop == largest] = LARGEST
    # the fills at the crop's pixels, enlarged exactly (nearest), over the smooth background
    fills = _enlarged((np.clip(colour, 0, 1) * 255 + 0.5).astype(np.uint8), size)
    cover = _enlarged(painted.astype(np.uint8) * np.uint8(255), size)
    picture = _laid_over(base, fills, cover, alpha)
    obj_big = np.asarray(_enlarged(obj_crop.astype(np.uint8), size)) > 0
    return _outlined(picture, [(_edge(obj_big), _OUTLINE_GREEN)]), largest


def _legend_items(all_segments: bool, about: dict[str, Any]):
    if not all_segments:
        return [
            (_u8(GREEN), "object (A)"),
            (_u8(RED), "best segment (B)"),
            (_u8(BLUE), "both"),
        ]
    items = [(_u8(_OUTLINE_GREEN), "object outline")]
    if about.get("largest_segment") is not None:
        segment = about["largest_segment"]
        items.append((_u8(LARGEST), f"segment {segment}: large, background-like"))
    others = int(about["n_segments"]) - (about.get("largest_segment") is not None)
    if others:
        items.append((_u8(OTHER_SEGMENTS[0]), "other segments: a shade each"))
    return items


def overlay_crop(
    a: np.ndarray,
    b: np.ndarray,
    obj: int,
    *,
    background_b: int = 0,
    all_segments: bool = False,
    video: np.ndarray | None = None,
    margin: int = 16,
    width: int = 260,
    legend: bool = True,
) -> tuple[np.ndarray, dict[str, Any]]:
    """A crop around one object of A with B's segments, as an RGB image for the report.

    The picture of :func:`segconsist.plot.plot_overlay` (which see) drawn without matplotlib:
    on the video frame (``video``, RGB uint8 of the frames' size) or grey, A_i green, its best
    segment red and their intersection blue, with both outlines drawn over the fills; or, with
    ``all_segments``, every segment overlapping A_i in its own colour, the largest of them in
    ochre when it is at least ``BACKGROUND_LIKE`` times the object's area (in a motion
    segmentation, the stationary background), and A_i's outline green.
    Enlarged by a whole factor to about ``width`` pixels (the video smoothly, the labels by
    nearest neighbour), with a legend band below (``legend``).

    Parameters
    ----------
    a, b : ndarray of int, (H, W)
        One frame of A (objects) and of B (segments).
    obj : int
        The object of A to show.
    background_b : int, default 0
        B's label that is no segment.
    all_segments : bool, default False
        Every segment overlapping the object in its own colour, rather than the best one.
    video : ndarray of uint8, (H, W, 3), optional
        The video frame to draw on; grey without.
    margin : int, default 16
        Pixels around the object's bounding box.
    width : int, default 260
        About how wide the enlarged crop is.
    legend : bool, default True
        Draw the legend band below.

    Returns
    -------
    picture : ndarray of uint8, (H, W, 3)
    about : dict
        ``best_segment`` (or None), ``iou``, ``n_segments`` (overlapping segments) and, with
        ``all_segments``, ``largest_segment``: the table's rules (IoU over every pixel of the
        frames given, ties to the lowest id).
    """
    inside = a == obj
    rows, cols = np.flatnonzero(inside.any(axis=1)), np.flatnonzero(inside.any(axis=0))
    if rows.size == 0:
        raise ValueError(f"object {obj} is not in this frame")
    r0, r1 = max(0, rows[0] - margin), min(a.shape[0], rows[-1] + margin + 1)
    c0, c1 = max(0, cols[0] - margin), min(a.shape[1], cols[-1] + margin + 1)
    scale = int(min(8, max(1, round(width / max(c1 - c0, 1)))))
    size = ((c1 - c0) * scale, (r1 - r0) * scale)
    picture, about = _paint(
        a,
        b,
        obj,
        (slice(r0, r1), slice(c0, c1)),
        background_b=background_b,
        all_segments=all_segments,
        video=video,
        size=size,
    )
    about["n_segments"] = int(about["n_segments"])
    if legend:
        picture = _with_legend(picture, _legend_items(all_segments, about))
    return picture, about


def _tile_box(a_shape: tuple[int, int], inside: np.ndarray, margin: int):
    """The object's box with a margin, widened to the tile's shape and kept inside the frame."""
    height, width = a_shape
    rows, cols = np.flatnonzero(inside.any(axis=1)), np.flatnonzero(inside.any(axis=0))
    r0, r1 = rows[0] - margin, rows[-1] + margin + 1
    c0, c1 = cols[0] - margin, cols[-1] + margin + 1
    aspect = TILE[0] / TILE[1]
    h, w = r1 - r0, c1 - c0
    if w < h * aspect:
        w = int(round(h * aspect))
    else:
        h = int(round(w / aspect))
    h, w = min(h, height), min(w, width)
    centre_r, centre_c = int(r0 + r1) // 2, int(c0 + c1) // 2
    # in the frame (plain ints: np.clip on a number costs more than the rest of the box)
    top = min(max(centre_r - h // 2, 0), height - h)
    left = min(max(centre_c - w // 2, 0), width - w)
    return slice(top, top + h), slice(left, left + w)


def strip_tile(
    a: np.ndarray,
    b: np.ndarray,
    obj: int,
    *,
    video: np.ndarray | None,
    best: int | None,
    background_b: int,
    margin: int = 12,
) -> tuple[np.ndarray | None, dict[str, Any]]:
    """One frame's tile of a review strip and what it found: ``(tile or None, about)``, the
    tile None when the object is not in the frame (its tile stays grey).

    Drawing workers paint the tiles of parts of a stretch with this; :meth:`StripWriter.place`
    puts them into the stretch's strip, in the process that encodes it."""
    inside = a == obj
    if not inside.any():
        return None, {"best_segment": None}
    picture, about = _paint(
        a,
        b,
        obj,
        _tile_box(a.shape, inside, margin),
        background_b=background_b,
        all_segments=False,
        video=video,
        size=TILE,
        best=best,
        inside=inside,
    )
    return picture, {"best_segment": about["best_segment"]}


class StripWriter:
    """The tiles of one stretch, one per frame (:func:`strip_tile`), as one JPEG image (a grid
    of tiles).

    The report shows one tile at a time with CSS ``background-position``: tile ``k`` lies at
    column ``k % columns``, row ``k // columns``.
    """

    def __init__(self, frames: list[int]):
        self.frames = list(frames)
        self.columns = min(_TILE_COLUMNS, max(1, len(self.frames)))
        self.rows = -(-len(self.frames) // self.columns)
        self.image = np.full((self.rows * TILE[1], self.columns * TILE[0], 3), 128, np.uint8)
        self.position = {frame: k for k, frame in enumerate(self.frames)}
        self.about: dict[int, dict[str, Any]] = {}

    def place(self, number: int, tile: np.ndarray | None, about: dict[str, Any]) -> None:
        """Put the tile of frame ``number`` (from :func:`strip_tile`) into the strip."""
        if tile is not None:
            row, column = divmod(self.position[number], self.columns)
            self.image[
                row * TILE[1] : (row + 1) * TILE[1], column * TILE[0] : (column + 1) * TILE[0]
            ] = tile
        self.about[number] = about

    def encode(self, quality: int = 62) -> bytes:
        from PIL import Image

        buffer = io.BytesIO()
        Image.fromarray(self.image).save(buffer, format="JPEG", quality=quality, optimize=True)
        return buffer.getvalue()
