"""Plain numpy references that the Rust kernel and the analysis are checked against.

Deliberately naive: ``np.unique`` over stacked label pairs, no cleverness, so that a
disagreement points at the fast code.
"""

import numpy as np


def reference_overlap(a, b, ignore_a=(), ignore_b=(), mask=None):
    """Return dict of sorted pair/label arrays computed with ``np.unique``.

    ``a`` and ``b`` may have different dtypes (any integer or bool, including uint64
    against a signed type): pairs are counted on each side's unique-label codes, so no
    value is ever converted to another type. Ignore values are compared as Python ints;
    those outside a side's dtype range cannot occur there and are dropped.
    """
    a = np.asarray(a).ravel()
    b = np.asarray(b).ravel()
    keep = np.ones(a.shape, dtype=bool)
    if mask is not None:
        keep &= np.asarray(mask, dtype=bool).ravel()
    keep &= ~_is_ignored(a, ignore_a)
    keep &= ~_is_ignored(b, ignore_b)
    a = a[keep]
    b = b[keep]
    labels_a, codes_a, areas_a = np.unique(a, return_inverse=True, return_counts=True)
    labels_b, codes_b, areas_b = np.unique(b, return_inverse=True, return_counts=True)
    if a.size:
        # Codes are positions in the sorted labels, so the key code_a * len(labels_b) + code_b
        # (exact in int64) sorts like the pair (label_a, label_b).
        keys = codes_a.ravel().astype(np.int64) * len(labels_b) + codes_b.ravel()
        pairs, counts = np.unique(keys, return_counts=True)
        pairs_a = labels_a[pairs // len(labels_b)]
        pairs_b = labels_b[pairs % len(labels_b)]
    else:
        pairs_a = np.zeros(0, a.dtype)
        pairs_b = np.zeros(0, b.dtype)
        counts = np.zeros(0, np.int64)
    return {
        "labels_a": labels_a,
        "areas_a": areas_a.astype(np.int64),
        "labels_b": labels_b,
        "areas_b": areas_b.astype(np.int64),
        "pairs_a": pairs_a,
        "pairs_b": pairs_b,
        "intersections": counts.astype(np.int64),
    }


def _is_ignored(x, ignore):
    """Bool array: which elements of the 1-D label array ``x`` are in ``ignore`` (exactly)."""
    if isinstance(ignore, (int, np.integer)):
        ignore = [ignore]
    if x.dtype == np.bool_:
        lo, hi = 0, 1
    else:
        info = np.iinfo(x.dtype)
        lo, hi = int(info.min), int(info.max)
    values = [int(v) for v in ignore if lo <= int(v) <= hi]
    if not values:
        return np.zeros(x.shape, dtype=bool)
    return np.isin(x, np.array(values, dtype=x.dtype))


def reference_iou(ref):
    """IoU per pair of a :func:`reference_overlap` result, by explicit loops."""
    area_a = dict(zip(ref["labels_a"].tolist(), ref["areas_a"].tolist()))
    area_b = dict(zip(ref["labels_b"].tolist(), ref["areas_b"].tolist()))
    out = []
    for la, lb, n in zip(
        ref["pairs_a"].tolist(), ref["pairs_b"].tolist(), ref["intersections"].tolist()
    ):
        out.append(n / (area_a[la] + area_b[lb] - n))
    return np.array(out, dtype=np.float64)


def reference_frame_overlaps(a, b, ignore_a=(), ignore_b=(), mask=None):
    """A stand-in for ``FrameOverlaps`` built frame by frame from :func:`reference_overlap`.

    Has the concatenated columns of the core API contract, so the analysis can be checked without
    the compiled kernel. ``mask`` is one frame-shaped mask or a stack.
    """
    from types import SimpleNamespace

    frames = []
    for t, (fa, fb) in enumerate(zip(a, b)):
        m = None
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            m = mask[t] if mask.ndim == np.ndim(fa) + 1 else mask
        # one common dtype: reference_overlap's np.unique(axis=0) cannot stack mixed dtypes
        frames.append(
            reference_overlap(
                np.asarray(fa).astype(np.int64),
                np.asarray(fb).astype(np.int64),
                ignore_a,
                ignore_b,
                m,
            )
        )
    dtype_a = np.asarray(a[0]).dtype if len(frames) else np.dtype(np.int64)
    dtype_b = np.asarray(b[0]).dtype if len(frames) else np.dtype(np.int64)

    def cat(key, dtype):
        parts = [f[key] for f in frames]
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

    def offsets(key):
        return np.concatenate([[0], np.cumsum([len(f[key]) for f in frames])]).astype(np.int64)

    out = SimpleNamespace(
        labels_a=cat("labels_a", dtype_a),
        areas_a=cat("areas_a", np.int64),
        labels_b=cat("labels_b", dtype_b),
        areas_b=cat("areas_b", np.int64),
        pairs_a=cat("pairs_a", dtype_a),
        pairs_b=cat("pairs_b", dtype_b),
        intersections=cat("intersections", np.int64),
        label_offsets_a=offsets("labels_a"),
        label_offsets_b=offsets("labels_b"),
        pair_offsets=offsets("pairs_a"),
    )
    out.frames = np.repeat(np.arange(len(frames)), np.diff(out.pair_offsets)).astype(np.int64)
    out.label_frames_a = np.repeat(np.arange(len(frames)), np.diff(out.label_offsets_a)).astype(
        np.int64
    )
    out.label_frames_b = np.repeat(np.arange(len(frames)), np.diff(out.label_offsets_b)).astype(
        np.int64
    )
    index_a, index_b = [], []
    for t, f in enumerate(frames):
        index_a.append(out.label_offsets_a[t] + np.searchsorted(f["labels_a"], f["pairs_a"]))
        index_b.append(out.label_offsets_b[t] + np.searchsorted(f["labels_b"], f["pairs_b"]))
    out.index_a = np.concatenate(index_a).astype(np.intp) if frames else np.zeros(0, np.intp)
    out.index_b = np.concatenate(index_b).astype(np.intp) if frames else np.zeros(0, np.intp)
    return out


def _union_ratio(area_a, chosen):
    """Exact IoU of an object of ``area_a`` pixels with the union of disjoint segments.

    ``chosen`` holds (intersection, segment area) pairs.
    """
    from fractions import Fraction

    inside = sum(n for n, _ in chosen)
    return Fraction(inside, area_a + sum(size - n for n, size in chosen))


def reference_best_union_bruteforce(area_a, segments):
    """Best IoU over all non-empty subsets of ``segments`` [(intersection, segment area), ...].

    Returns (best Fraction, smallest size of a subset reaching it); (0, 0) without segments.
    """
    from fractions import Fraction
    from itertools import combinations

    best, size = Fraction(0), 0
    for k in range(1, len(segments) + 1):
        for subset in combinations(segments, k):
            value = _union_ratio(area_a, subset)
            if value > best:
                best, size = value, k
    return best, size


def reference_consistency(
    a, b, background_a=0, background_b=0, ignore_a=(), ignore_b=(), mask=None, brute_force=False
):
    """The per-(frame, object) table by explicit loops over pixels and exact fractions.

    Returns a list of dicts keyed like ``Consistency.table`` (values as Python numbers, fractions
    converted to float, ``best_segment`` None when missing). With ``brute_force`` the best union
    is found over all subsets (keep the number of overlapping segments small).
    """
    from fractions import Fraction

    rows = []
    for t, (fa, fb) in enumerate(zip(a, b)):
        fa = np.asarray(fa).ravel().tolist()
        fb = np.asarray(fb).ravel().tolist()
        if mask is None:
            keep = [True] * len(fa)
        else:
            m = np.asarray(mask, dtype=bool)
            m = m[t] if m.ndim == np.ndim(a[t]) + 1 else m
            keep = m.ravel().tolist()
        area, size, inter = {}, {}, {}
        for la, lb, k in zip(fa, fb, keep):
            if not k or la in ignore_a or lb in ignore_b:
                continue
            area[la] = area.get(la, 0) + 1
            size[lb] = size.get(lb, 0) + 1
            if la != background_a and lb != background_b:
                inter[(la, lb)] = inter.get((la, lb), 0) + 1
        for obj in sorted(area):
            if obj == background_a:
                continue
            segs = sorted((lb, n) for (la, lb), n in inter.items() if la == obj)
            ranked = sorted(
                segs, key=lambda s: (-Fraction(s[1], area[obj] + size[s[0]] - s[1]), s[0])
            )
            row = {"frame": t, "object": obj, "area": area[obj], "n_overlapping": len(segs)}
            if not ranked:
                row.update(
                    best_segment=None,
                    max_consistency=0.0,
                    consistency_k2=0.0,
                    best_prefix_k=0,
                    consistency_best_prefix=0.0,
                    best_union_size=0,
                    consistency_best_union=0.0,
                )
                rows.append(row)
                continue
            chosen = [(n, size[lb]) for lb, n in ranked]
            prefixes = [_union_ratio(area[obj], chosen[:k]) for k in range(1, len(chosen) + 1)]
            best_prefix = max(prefixes)
            row.update(
                best_segment=ranked[0][0],
                max_consistency=float(prefixes[0]),
                consistency_k2=float(prefixes[min(2, len(prefixes)) - 1]),
                best_prefix_k=prefixes.index(best_prefix) + 1,
                consistency_best_prefix=float(best_prefix),
            )
            if brute_force:
                best, k = reference_best_union_bruteforce(area[obj], chosen)
            else:
                # the threshold rule, applied with exact fractions
                by_fraction = sorted(chosen, key=lambda s: -Fraction(s[0], s[1]))
                values = [
                    _union_ratio(area[obj], by_fraction[:k]) for k in range(1, len(chosen) + 1)
                ]
                best = max(values)
                k = values.index(best) + 1
            row.update(best_union_size=k, consistency_best_union=float(best))
            rows.append(row)
    return rows
