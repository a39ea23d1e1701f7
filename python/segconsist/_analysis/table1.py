"""Table 1 of the consistency test: a category for every potential tracking step.

Every (frame, object) row of a :class:`~segconsist.Consistency` table is a potential tracking
step; it is good (A), standing (B), stopping or starting (C), a segmentation problem (D) or
other (E), by the rules and defaults listed in ``docs/method.md`` and in
:meth:`Consistency.classify`. :meth:`Consistency.summary` counts them per object and in total.
The methods of :class:`~segconsist.Consistency` check their arguments and call these functions.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np

#: The categories of Table 1, in its order (A to E).
CATEGORIES = ("good", "standing", "stopping_starting", "segmentation_problem", "other")
#: How an object's track ended, in the summary's ``ended`` column.
END_REASONS = ("end of sequence", "left field of view", "lost")


def speed_per_row(table, speed):
    """The caller's speeds aligned with the table rows (NaN where unknown)."""
    import pandas as pd

    n = len(table)
    if speed is None:
        return np.full(n, np.nan)
    if isinstance(speed, pd.DataFrame):
        if {"frame", "object", "speed"} <= set(speed.columns):
            long = speed[["frame", "object", "speed"]]
        elif "speed" in speed.columns and speed.index.nlevels == 2:
            long = speed["speed"].rename_axis(["frame", "object"]).reset_index()
        else:
            raise ValueError(
                "a speed DataFrame needs columns frame, object, speed; "
                f"got columns {list(speed.columns)}"
            )
    elif isinstance(speed, pd.Series):
        if speed.index.nlevels != 2:
            raise ValueError("a speed Series needs a (frame, object) MultiIndex")
        long = speed.rename("speed").rename_axis(["frame", "object"]).reset_index()
    elif isinstance(speed, Mapping):
        long = _speed_from_mapping(table, speed)
    else:
        raise TypeError(
            "speed must be None, a DataFrame (frame, object, speed), a Series indexed by "
            f"(frame, object), or a mapping object -> speeds; got {type(speed).__name__}"
        )
    values = _numbers(long)
    negative = np.flatnonzero(values < 0)
    if negative.size:
        raise ValueError(
            f"speed of {_where(long, negative[0])}: {values[negative[0]].item()!r} pixels per "
            "frame; a speed is a magnitude, not negative (give the norm of a velocity)"
        )
    frame_numbers = _frame_numbers(long["frame"])
    if long.duplicated(["frame", "object"]).any():
        raise ValueError("speed gives more than one value for some (frame, object)")
    keys = pd.DataFrame(
        {
            "frame": table["frame"].to_numpy(),
            "object": table["object"].to_numpy().astype(np.int64),
        }
    )
    long = pd.DataFrame(
        {
            "frame": frame_numbers,
            "object": np.asarray(long["object"]).astype(np.int64),
            "speed": values,
        }
    )
    merged = keys.merge(long, how="left", on=["frame", "object"])
    if len(long) and not keys.merge(long, on=["frame", "object"]).shape[0]:
        frames = table["frame"].to_numpy()
        shown = ", ".join(str(obj) for obj in np.unique(table["object"].to_numpy())[:5])
        span = f"frames {frames.min()} to {frames.max()}" if frames.size else "no frames"
        warnings.warn(
            f"none of the {len(long)} speeds matches a (frame, object) of the table ({span}, "
            f"objects {shown}{', ...' if table['object'].nunique() > 5 else ''}): check the "
            "frame numbers and object ids of the speeds",
            UserWarning,
            stacklevel=4,
        )
    return merged["speed"].to_numpy(dtype=np.float64, na_value=np.nan)


def _where(long, k):
    return f"object {long['object'].iloc[k]} at frame {long['frame'].iloc[k]}"


def _numbers(long):
    """The speeds as float64, or a TypeError naming the first entry that is not a number."""
    column = long["speed"]
    try:
        return np.asarray(column, dtype=np.float64)
    except (TypeError, ValueError):
        pass
    for k, value in enumerate(column):
        try:
            float(value)
        except (TypeError, ValueError):
            raise TypeError(
                f"speed of {_where(long, k)}: speeds must be numbers, got {value!r}"
            ) from None
    raise TypeError(f"speeds must be numbers, got dtype {column.dtype}")  # pragma: no cover


def _frame_numbers(frames):
    """The speeds' frame numbers as int64: whole numbers only (3.0 is frame 3, 0.9 is no frame)."""
    frames = np.asarray(frames)
    if frames.dtype.kind in "iub":
        return frames.astype(np.int64)
    try:
        as_float = frames.astype(np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"speed frame numbers must be integers, got dtype {frames.dtype}") from None
    bad = np.flatnonzero(~np.isfinite(as_float) | (as_float != np.round(as_float)))
    if bad.size:
        raise ValueError(
            f"speed frame numbers must be whole frame numbers, got {frames[bad[0]].item()!r}"
        )
    return as_float.astype(np.int64)


def _one(obj, value) -> float:
    """One speed for a whole track."""
    try:
        if not isinstance(value, (str, bytes)):
            return float(value)
    except (TypeError, ValueError):
        pass
    raise TypeError(
        f"speed for object {obj!r}: expected a number (one speed for the whole track), a "
        f"Series or dict keyed by frame, or one value per frame; got {value!r}"
    )


def _speed_from_mapping(table, speed):
    import pandas as pd

    objects = table["object"].to_numpy()
    frames = table["frame"].to_numpy()
    parts = []
    for obj, values in speed.items():
        if isinstance(values, pd.Series):
            part = pd.DataFrame({"frame": values.index.to_numpy(), "speed": values.to_numpy()})
        elif isinstance(values, Mapping):
            part = pd.DataFrame({"frame": list(values.keys()), "speed": list(values.values())})
        elif np.ndim(values) == 0:
            # one speed for the whole track (e.g. a parked car)
            own = frames[objects == obj]
            part = pd.DataFrame({"frame": own, "speed": np.full(own.size, _one(obj, values))})
        else:
            own = frames[objects == obj]
            try:
                values = np.asarray(values, dtype=np.float64)
            except (TypeError, ValueError):
                raise TypeError(
                    f"speed for object {obj!r}: expected numbers, one per frame of the object, "
                    f"got {list(values)[:5]!r}"
                ) from None
            if values.shape != own.shape:
                raise ValueError(
                    f"speed for object {obj!r} has {values.size} values, the object is "
                    f"present in {own.size} frames (pass a Series or dict keyed by frame to "
                    "give speeds for some frames only)"
                )
            part = pd.DataFrame({"frame": own, "speed": values})
        part["object"] = obj
        parts.append(part)
    if not parts:
        return pd.DataFrame({"frame": [], "object": [], "speed": np.zeros(0)})
    return pd.concat(parts, ignore_index=True)


def _window_rows(objects, frame_index, before, after):
    """Per row, the rows [start, stop) of the same object whose frames lie within ``before``
    frames before it and ``after`` frames after it (rows sorted by object, then frame)."""
    n = objects.size
    group = np.zeros(n, dtype=np.int64)
    if n:
        group[1:] = np.cumsum(objects[1:] != objects[:-1])
    span = np.int64(frame_index.max() + 1) if n else np.int64(1)
    # one sorted key per row; a window never reaches past its object's frames [0, span)
    key = group * span + frame_index
    first = group * span + np.maximum(frame_index - min(before, int(span)), 0)
    last = group * span + np.minimum(frame_index + min(after, int(span)), span - 1)
    return np.searchsorted(key, first, "left"), np.searchsorted(key, last, "right")


def _window_reduce(values, starts, stops, ufunc, empty):
    """``ufunc.reduce(values[start:stop])`` for every window (``empty`` where it is empty).

    A sparse table of reductions over runs of 2**k rows answers every window with two of them,
    so the cost is O(n log n) whatever the windows' length (``ufunc`` must be idempotent:
    max, min, fmax, fmin).
    """
    out = np.full(values.size, empty, dtype=np.float64)
    lengths = stops - starts
    rows = np.flatnonzero(lengths > 0)
    if rows.size == 0:
        return out
    level = np.floor(np.log2(lengths[rows])).astype(np.int64)
    runs = values.astype(np.float64)
    for k in range(int(level.max()) + 1):
        if k:
            step = 1 << (k - 1)
            runs = ufunc(runs[:-step], runs[step:])  # runs[i]: rows i .. i + 2**k - 1
        at = rows[level == k]
        out[at] = ufunc(runs[starts[at]], runs[stops[at] - (1 << k)])
    return out


def categories(
    table, good, speeds, order, frame_index, *, column, standing_speed, change, window, area_drop
):
    """The category of every row of a consistency table (see :meth:`Consistency.classify`).

    ``good`` and ``speeds`` are per row of ``table``; ``order`` sorts the rows by (object,
    frame) and ``frame_index`` gives each row's frame position; the caller checked the options.
    """
    import pandas as pd

    objects = table["object"].to_numpy()[order]
    frame_index = frame_index[order]
    n = order.size
    speed_s = speeds[order]
    area_s = table["area"].to_numpy()[order].astype(np.float64)

    # Windows over the rows of one object (sorted by object, then frame): the centred window
    # of the speed change, and the preceding `window` frames of the area drop.
    half = window // 2
    starts, stops = _window_rows(objects, frame_index, half, half)
    high = _window_reduce(speed_s, starts, stops, np.fmax, np.nan)
    low = _window_reduce(speed_s, starts, stops, np.fmin, np.nan)
    speed_change = np.where(np.isnan(speed_s), np.nan, high - low)

    starts, _ = _window_rows(objects, frame_index, window, 0)
    reference = _window_reduce(area_s, starts, np.arange(n), np.maximum, -np.inf)
    dropped_s = area_s < (1.0 - area_drop) * reference

    slow_s = speed_s < standing_speed
    changing_s = speed_change >= change
    category_s = np.full(n, CATEGORIES.index("segmentation_problem"), dtype=np.int8)
    touches = table["touches_border"].to_numpy()[order]
    category_s[touches | dropped_s] = CATEGORIES.index("other")
    category_s[slow_s & changing_s] = CATEGORIES.index("stopping_starting")
    category_s[slow_s & ~changing_s] = CATEGORIES.index("standing")
    category_s[good[order]] = CATEGORIES.index("good")

    category = np.empty(n, dtype=np.int8)
    category[order] = category_s
    dropped = np.empty(n, dtype=bool)
    dropped[order] = dropped_s
    change_rows = np.empty(n)
    change_rows[order] = speed_change
    return pd.DataFrame(
        {
            "frame": table["frame"].to_numpy(),
            "object": table["object"].to_numpy(),
            column: table[column].to_numpy(),
            "speed": speeds,
            "speed_change": change_rows,
            "touches_border": table["touches_border"].to_numpy(),
            "area_dropped": dropped,
            "category": pd.Categorical.from_codes(category, categories=list(CATEGORIES)),
        }
    )


def table1(classes, order, frame_index, starts, *, n_frames, frame_numbers):
    """Table 1 from the categories of :func:`categories` (see :meth:`Consistency.summary`).

    ``order`` sorts the rows by (object, frame), ``frame_index`` gives each row's frame position
    and ``starts`` the first sorted row of each object; ``n_frames`` and ``frame_numbers`` are
    the sequence's.
    """
    import pandas as pd

    objects = classes["object"].to_numpy()[order]
    frame_index = frame_index[order]
    codes = classes["category"].cat.codes.to_numpy()[order]
    touches = classes["touches_border"].to_numpy()[order]
    ends = np.append(starts[1:], objects.size)[: starts.size] - 1
    object_id = np.repeat(np.arange(starts.size), np.diff(np.append(starts, objects.size)))
    counts = np.zeros((starts.size, len(CATEGORIES)), dtype=np.int64)
    np.add.at(counts, (object_id, codes), 1)

    last = frame_index[ends]
    ended = np.where(
        last == n_frames - 1,
        END_REASONS[0],
        np.where(touches[ends], END_REASONS[1], END_REASONS[2]),
    )
    rows = {
        "first_frame": frame_numbers[frame_index[starts]].tolist(),
        "last_frame": frame_numbers[last].tolist(),
        "ended": ended.tolist(),
        "n_frames": (ends - starts + 1).tolist(),
    }
    for k, name in enumerate(CATEGORIES):
        rows[name] = counts[:, k].tolist()
    index = objects[starts].tolist()

    total = counts.sum(axis=0)
    n_steps = int(total.sum())
    standing = int(total[CATEGORIES.index("standing")])
    base = n_steps - standing

    def percent(count, of):
        return round(100.0 * count / of, 1) if of else float("nan")

    extra = {
        "total": [None, None, None, n_steps] + total.tolist(),
        "percent": [None, None, None, percent(n_steps, n_steps)]
        + [percent(c, n_steps) for c in total],
        "percent without standing": [None, None, None, percent(base, base)]
        + [
            float("nan") if name == "standing" else percent(c, base)
            for name, c in zip(CATEGORIES, total)
        ],
    }
    columns = list(rows)
    body = {name: rows[name] + [extra[key][k] for key in extra] for k, name in enumerate(columns)}
    result = pd.DataFrame({name: pd.Series(values, dtype=object) for name, values in body.items()})
    result.index = pd.Index(index + list(extra), dtype=object, name="object")
    result.attrs["n_steps"] = n_steps
    result.attrs["n_steps_without_standing"] = base
    return result
