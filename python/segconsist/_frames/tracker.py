"""Tracker output as label frames: MOT-challenge boxes and polygons, parsed and drawn.

Used by :func:`segconsist.io.open_frames` for ``format="mot"`` and ``format="polygons"`` (through
:func:`tracker_frames`); the rules (coordinates, overlaps, the JSON schema) are documented there.
This room knows nothing of frame sources, so that :mod:`segconsist.io` imports it without a
circle.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.errors import FrameReadError
from .source import FrameSource, frame_shape

#: Ways to decide which of two overlapping objects is drawn on top.
ORDERS = ("file", "smaller", "bottom")

# Pillow draws into 32-bit signed 'I' images.
_MAX_ID = 2**31 - 1

Box = tuple[int, float, float, float, float]  # id, left, top, width, height
Rings = list[np.ndarray]  # each (k, 2): x, y


def read_mot(path: Path, *, min_conf: float | None = None, origin: int = 0) -> dict[int, list[Box]]:
    """Boxes per frame number from a MOT-challenge text file, in file order.

    Parameters
    ----------
    path : Path
        ``frame, id, bb_left, bb_top, bb_width, bb_height[, conf, x, y, z, ...]`` per line,
        separated by commas or white space; empty lines and lines starting with ``#`` are
        skipped.
    min_conf : float, optional
        Skip rows whose 7th column (conf) is below this.
    origin : {0, 1}
        Pixel coordinate of the first column/row; boxes are returned 0-based.

    Returns
    -------
    dict
        frame number -> list of (id, left, top, width, height).

    Raises
    ------
    FrameReadError
        For an unreadable file or a malformed row (the line number is named), an id below 1, or
        one id twice in one frame.
    """
    if origin not in (0, 1):
        raise ValueError(f"origin={origin}: expected 0 or 1")
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise FrameReadError(f"{path}: cannot read the MOT file ({error})") from error
    boxes: dict[int, list[Box]] = {}
    seen: dict[tuple[int, int], int] = {}
    for line_number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{path}, line {line_number}"
        fields = [field for field in re.split(r"[,\s]+", line) if field]
        try:
            values = [float(field) for field in fields]
        except ValueError:
            raise FrameReadError(f"{where}: not a MOT row of numbers: {line[:60]!r}") from None
        if len(values) < 6:
            raise FrameReadError(
                f"{where}: has {len(values)} columns; MOT rows have at least 6 (frame, id, "
                "bb_left, bb_top, bb_width, bb_height)"
            )
        frame, object_id = values[0], values[1]
        if not (frame.is_integer() and object_id.is_integer()):
            raise FrameReadError(f"{where}: frame and id must be whole numbers")
        if not all(math.isfinite(value) for value in values[2:6]):
            raise FrameReadError(f"{where}: the box is not finite")
        frame, object_id = int(frame), int(object_id)
        if object_id < 1 or object_id > _MAX_ID:
            raise FrameReadError(
                f"{where}: id {object_id}; ids must be 1 to {_MAX_ID} (0 is background, and "
                "detections without a track id, -1, cannot be drawn as objects)"
            )
        if min_conf is not None and len(values) >= 7 and values[6] < min_conf:
            continue
        if (frame, object_id) in seen:
            raise FrameReadError(
                f"{where}: id {object_id} appears twice in frame {frame} (also on line "
                f"{seen[frame, object_id]})"
            )
        seen[frame, object_id] = line_number
        left, top, width, height = values[2:6]
        boxes.setdefault(frame, []).append((object_id, left - origin, top - origin, width, height))
    return boxes


def read_polygons(path: Path) -> dict[int, list[tuple[int, Rings]]]:
    """Objects per frame number from a polygon JSON file, in file order.

    The schema is ``{"frames": {"<frame>": {"<id>": ring or [ring, ...]}}}`` with a ring a list
    of at least 3 ``[x, y]`` points (see :func:`segconsist.io.open_frames`).

    Returns
    -------
    dict
        frame number -> list of (id, rings), each ring an (k, 2) float array of x, y.

    Raises
    ------
    FrameReadError
        For unreadable JSON, a key seen twice, or anything off the schema (the frame and id are
        named).
    """
    try:
        document = json.loads(Path(path).read_text(), object_pairs_hook=_refuse_duplicates)
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise FrameReadError(f"{path}: cannot read the polygon JSON ({error})") from error
    if not isinstance(document, dict) or not isinstance(document.get("frames"), dict):
        schema = '{"frames": {"<frame>": {"<id>": [[x, y], ...]}}}'
        raise FrameReadError(f"{path}: expected {schema}")
    objects: dict[int, list[tuple[int, Rings]]] = {}
    for frame_key, frame_objects in document["frames"].items():
        frame = _integer_key(frame_key, f"{path}: frame key")
        where = f"{path}, frame {frame}"
        if not isinstance(frame_objects, dict):
            raise FrameReadError(f'{where}: expected {{"<id>": [[x, y], ...], ...}}')
        items = []
        for id_key, shape in frame_objects.items():
            object_id = _integer_key(id_key, f"{where}: object id")
            if object_id < 1 or object_id > _MAX_ID:
                raise FrameReadError(f"{where}: object id {object_id}; ids must be 1 to {_MAX_ID}")
            items.append((object_id, _rings(shape, f"{where}, object {object_id}")))
        objects[frame] = items
    return objects


def _refuse_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    keys = [key for key, _ in pairs]
    if len(set(keys)) != len(keys):
        duplicate = next(key for key in keys if keys.count(key) > 1)
        raise ValueError(f"key {duplicate!r} appears twice in one object")
    return dict(pairs)


def _integer_key(key: str, what: str) -> int:
    try:
        return int(key)
    except ValueError:
        raise FrameReadError(f"{what} {key!r} is not an integer") from None


def _rings(shape: Any, where: str) -> Rings:
    if not isinstance(shape, list) or not shape:
        raise FrameReadError(f"{where}: expected a ring [[x, y], ...] or a list of rings")
    # One ring is a list of points; several rings nest one level deeper.
    many = isinstance(shape[0], list) and shape[0] and isinstance(shape[0][0], list)
    rings = []
    for ring in shape if many else [shape]:
        try:
            points = np.asarray(ring, dtype=np.float64)
        except (TypeError, ValueError):
            raise FrameReadError(f"{where}: a ring is not a list of [x, y] numbers") from None
        if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
            raise FrameReadError(f"{where}: a ring needs at least 3 [x, y] points")
        if not np.isfinite(points).all():
            raise FrameReadError(f"{where}: a ring has a coordinate that is not finite")
        rings.append(points)
    return rings


def _draw_order(items: Sequence[Any], keys: Sequence[float], order: str) -> list[Any]:
    """Items in drawing order: the last drawn ends up on top. Python's sort is stable."""
    if order == "file":
        return list(items)
    if order == "smaller":
        ranked = sorted(range(len(items)), key=lambda i: -keys[i])  # larger first, under
    elif order == "bottom":
        ranked = sorted(range(len(items)), key=lambda i: keys[i])  # lower bottom last, on top
    else:
        raise ValueError(f"order={order!r}: expected one of {', '.join(ORDERS)}")
    return [items[i] for i in ranked]


def draw_boxes(shape: tuple[int, int], boxes: Sequence[Box], *, order: str = "file") -> np.ndarray:
    """Draw boxes into a uint32 label frame (0 background), clipped to the frame.

    A box covers columns ``floor(left + 0.5) <= c < floor(left + width + 0.5)`` (whole-pixel
    boxes exactly, others rounded to the nearest pixel edge) and likewise rows.
    """
    height, width = shape
    frame = np.zeros(shape, dtype=np.uint32)
    if order == "smaller":
        keys = [box[3] * box[4] for box in boxes]
    elif order == "bottom":
        keys = [box[2] + box[4] for box in boxes]
    else:
        keys = [0.0] * len(boxes)
    for object_id, left, top, box_width, box_height in _draw_order(boxes, keys, order):
        column_start = min(max(math.floor(left + 0.5), 0), width)
        column_stop = min(max(math.floor(left + box_width + 0.5), 0), width)
        row_start = min(max(math.floor(top + 0.5), 0), height)
        row_stop = min(max(math.floor(top + box_height + 0.5), 0), height)
        frame[row_start:row_stop, column_start:column_stop] = object_id
    return frame


def _ring_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def draw_polygons(
    shape: tuple[int, int], objects: Sequence[tuple[int, Rings]], *, order: str = "file"
) -> np.ndarray:
    """Draw polygons into a uint32 label frame (0 background) with Pillow's ImageDraw.

    Vertices are pixel centres (x column, y row); pixels on the outline are filled.
    """
    from PIL import Image, ImageDraw

    height, width = shape
    if order == "smaller":
        keys = [sum(_ring_area(ring) for ring in rings) for _, rings in objects]
    elif order == "bottom":
        keys = [max(float(ring[:, 1].max()) for ring in rings) for _, rings in objects]
    else:
        keys = [0.0] * len(objects)
    # Mode 'I' holds 32-bit labels, so ids are drawn as they are, with no palette limit.
    canvas = Image.new("I", (width, height), 0)
    draw = ImageDraw.Draw(canvas)
    for object_id, rings in _draw_order(objects, keys, order):
        for ring in rings:
            draw.polygon([(float(x), float(y)) for x, y in ring], fill=int(object_id))
    return np.asarray(canvas).astype(np.uint32)


def tracker_frames(
    path: Path,
    format: str,
    *,
    order: str,
    min_conf: float | None,
    origin: int,
    span: tuple[int, int] | None,
) -> tuple[dict[int, list], list[int], Callable]:
    """Parse a MOT or polygon file: its objects per frame, the frame numbers it covers, and
    the function that draws one frame's objects into a label image of a given shape."""
    if order not in ORDERS:
        raise ValueError(f"order={order!r}: expected one of {', '.join(ORDERS)}")
    if format == "mot":
        objects = read_mot(path, min_conf=min_conf, origin=origin)
        draw = functools.partial(draw_boxes, order=order)
        numbers = list(range(min(objects), max(objects) + 1)) if objects else []
    else:
        objects = read_polygons(path)
        draw = functools.partial(draw_polygons, order=order)
        numbers = sorted(objects)
    if span is not None:
        first, last = (int(bound) for bound in span)
        numbers = list(range(first, last + 1))
        objects = {number: items for number, items in objects.items() if first <= number <= last}
    if not numbers:
        raise FrameReadError(f"{path}: holds no frames")
    return objects, numbers, draw


class TrackerSource(FrameSource):
    """Tracker output drawn into label frames on demand."""

    def __init__(
        self,
        path: Path,
        objects: dict,
        numbers: Sequence[int],
        *,
        shape: tuple[int, int],
        draw: Callable,
        format: str,
        offset: int,
    ):
        self._file = path
        self._objects = {number + offset: items for number, items in objects.items()}
        self._draw = draw
        self.format = format
        super().__init__(numbers, name=str(path), offset=offset)
        # Kept apart from the probe, which select() clears: the frames are drawn at this shape.
        self._shape = tuple(shape)

    def path(self, number: int) -> Path | None:
        return self._file

    def describe(self, number: int) -> str:
        return f"{self._file}, frame {int(number) - self._offset}"

    def _read(self, number: int) -> np.ndarray:
        return self._draw(self._shape, self._objects.get(number, ()))

    def _probe_first(self):
        return self._shape, np.dtype(np.uint32)


def open_tracker(
    path: Path,
    format: str,
    *,
    shape: tuple[int, int] | None,
    offset: int,
    order: str,
    min_conf: float | None,
    origin: int,
    span: tuple[int, int] | None,
) -> FrameSource:
    if shape is None:
        raise TypeError(
            f"open_frames({str(path)!r}, format={format!r}) needs shape=(height, width) to "
            "rasterise into"
        )
    shape = frame_shape(shape)
    objects, numbers, draw = tracker_frames(
        path, format, order=order, min_conf=min_conf, origin=origin, span=span
    )
    return TrackerSource(
        path, objects, numbers, shape=shape, draw=draw, format=format, offset=offset
    )
