"""Deterministic traffic-like label stacks for benchmarks and demos (numpy only).

Segmentation A: about a dozen convex (elliptical) vehicles on background 0 whose ids persist and
who move smoothly (some stand, some stop and start again, some leave the view). Segmentation B
imitates an optical-flow motion segmentation: one stationary-background segment over ~70 % of the
frame, ~30 irregular segments (over-segmented motion segments around the moving vehicles, with a
margin past their outline, plus spurious blobs), unlabeled (0) untextured patches and a 16-pixel
unlabeled border. Segment labels are shuffled every frame: they do not persist.

    from synthetic import traffic_frames
    a, b = traffic_frames()          # two (200, 576, 768) uint16 stacks, about a second
"""

import numpy as np

__all__ = ["traffic_frames", "traffic_tracks"]

N_OBJECTS = 12
N_SPURIOUS = 12
BORDER = 16
BACKGROUND_SEGMENT = 1
_CELL = 8  # unlabeled patches are drawn on a grid of 8x8-pixel cells


def traffic_tracks(n_frames=200, height=576, width=768, seed=0):
    """The vehicles' tracks behind :func:`traffic_frames`.

    Returns
    -------
    dict
        ``ids`` (N,) object ids; ``centres`` (T, N, 2) float (row, column); ``speeds`` (T, N) in
        pixels per frame; ``axes`` (N, 2) semi-axes; ``headings`` (N,) radians.
    """
    rng = np.random.default_rng(seed)
    ids = np.arange(1, N_OBJECTS + 1)
    axes = np.stack([rng.uniform(22, 42, N_OBJECTS), rng.uniform(11, 20, N_OBJECTS)], axis=1)
    start = np.stack(
        [rng.uniform(0.2, 0.8, N_OBJECTS) * height, rng.uniform(0.15, 0.85, N_OBJECTS) * width],
        axis=1,
    )
    # head roughly across the view, towards the far side
    towards = np.stack([height - start[:, 0], width - start[:, 1]], axis=1) - start
    heading = np.arctan2(towards[:, 0], towards[:, 1]) + rng.uniform(-0.4, 0.4, N_OBJECTS)
    cruise = rng.uniform(0.8, 2.2, N_OBJECTS)
    t = np.arange(n_frames, dtype=np.float64)[:, None]
    # a gentle wobble of the speed, so that no two frames are alike
    speeds = cruise * (1.0 + 0.15 * np.sin(t / 17.0 + rng.uniform(0, 2 * np.pi, N_OBJECTS)))
    speeds[:, :3] = 0.0  # parked
    # two vehicles stop and start again: speed ramps down to 0, waits, ramps back up
    for k, begin in ((3, 0.25), (4, 0.45)):
        t0 = begin * n_frames
        down = np.clip((t[:, 0] - t0) / 20.0, 0, 1)
        up = np.clip((t[:, 0] - t0 - 20.0 - 0.15 * n_frames) / 20.0, 0, 1)
        profile = 1.0 - down + up
        speeds[:, k] = cruise[k] * (3 * profile**2 - 2 * profile**3)  # smoothstep
    travelled = np.cumsum(speeds, axis=0) - speeds[:1]
    direction = np.stack([np.sin(heading), np.cos(heading)], axis=1)
    centres = start[None] + travelled[:, :, None] * direction[None]
    return {"ids": ids, "centres": centres, "speeds": speeds, "axes": axes, "headings": heading}


def _ellipse(height, width, centre, axes, heading, grow=0.0, angle=False):
    """Bounding-box slices, inside mask (and angle around the centre) of a rotated ellipse."""
    ra, rb = axes[0] + grow, axes[1] + grow
    reach = ra + 1
    y0, y1 = (
        int(max(0, np.floor(centre[0] - reach))),
        int(min(height, np.ceil(centre[0] + reach) + 1)),
    )
    x0, x1 = (
        int(max(0, np.floor(centre[1] - reach))),
        int(min(width, np.ceil(centre[1] + reach) + 1)),
    )
    if y0 >= y1 or x0 >= x1:
        return None
    # float32 is plenty for pixel geometry and twice as fast
    dy = (np.arange(y0, y1, dtype=np.float32) - np.float32(centre[0]))[:, None]
    dx = (np.arange(x0, x1, dtype=np.float32) - np.float32(centre[1]))[None, :]
    c, s = np.float32(np.cos(heading)), np.float32(np.sin(heading))
    u = dx * c + dy * s
    v = dy * c - dx * s
    inside = (u * np.float32(1 / ra)) ** 2 + (v * np.float32(1 / rb)) ** 2 <= 1.0
    return (slice(y0, y1), slice(x0, x1)), inside, (np.arctan2(v, u) if angle else None)


def _star(height, width, centre, radius, lobes, phase):
    """A star-shaped irregular blob: radius varying with angle."""
    reach = radius * 1.3 + 1
    y0, y1 = int(max(0, centre[0] - reach)), int(min(height, centre[0] + reach + 1))
    x0, x1 = int(max(0, centre[1] - reach)), int(min(width, centre[1] + reach + 1))
    if y0 >= y1 or x0 >= x1:
        return None
    dy = (np.arange(y0, y1, dtype=np.float32) - np.float32(centre[0]))[:, None]
    dx = (np.arange(x0, x1, dtype=np.float32) - np.float32(centre[1]))[None, :]
    angle = np.arctan2(dy, dx)
    limit = radius * (1.0 + 0.28 * np.sin(lobes * angle + phase))
    return (slice(y0, y1), slice(x0, x1)), dx * dx + dy * dy <= limit * limit


def traffic_frames(n_frames=200, height=576, width=768, seed=0):
    """Two deterministic traffic-like label stacks (A: vehicles, B: motion segments).

    Parameters
    ----------
    n_frames, height, width : int
        Stack shape (T, H, W).
    seed : int
        Same seed, same stacks.

    Returns
    -------
    a, b : numpy.ndarray
        uint16 stacks shaped (T, H, W). In A, 0 is background and 1..12 are vehicles. In B, 0 is
        unlabeled, 1 the stationary background segment, higher labels motion segments (shuffled
        per frame).
    """
    tracks = traffic_tracks(n_frames, height, width, seed)
    rng = np.random.default_rng(seed + 1)
    centres, speeds = tracks["centres"], tracks["speeds"]
    axes, headings = tracks["axes"], tracks["headings"]

    # all random draws up front, so the result does not depend on what got clipped
    pieces = rng.choice([1, 2, 2, 3], size=(n_frames, N_OBJECTS))
    piece_phase = rng.uniform(0, 2 * np.pi, (n_frames, N_OBJECTS))
    jitter = rng.normal(0, 1.5, (n_frames, N_OBJECTS, 2))
    margin = rng.uniform(3, 9, (n_frames, N_OBJECTS))
    spurious_centre = np.stack(
        [rng.uniform(0.1, 0.9, N_SPURIOUS) * height, rng.uniform(0.1, 0.9, N_SPURIOUS) * width],
        axis=1,
    )
    spurious_radius = rng.uniform(14, 34, N_SPURIOUS)
    spurious_lobes = rng.integers(2, 6, N_SPURIOUS)
    spurious_phase = (
        rng.uniform(0, 2 * np.pi, (n_frames, N_SPURIOUS)) * 0.2
        + np.linspace(0, 6, n_frames)[:, None]
    )
    spurious_drift = rng.normal(0, 2.0, (n_frames, N_SPURIOUS, 2))
    permutations = np.argsort(rng.random((n_frames, 64)), axis=1) + 2
    # untextured patches: two coarse random fields, blended over time
    cells = (-(-height // _CELL), -(-width // _CELL))
    field_a, field_b = rng.normal(size=(2, *cells))
    kernel = np.ones(3) / 3
    for field in (field_a, field_b):  # smooth a little so patches are blobs, not salt
        field[:] = np.apply_along_axis(np.convolve, 0, field, kernel, mode="same")
        field[:] = np.apply_along_axis(np.convolve, 1, field, kernel, mode="same")

    a = np.zeros((n_frames, height, width), dtype=np.uint16)
    b = np.empty((n_frames, height, width), dtype=np.uint16)
    depth = np.argsort(centres[:, :, 0], axis=1)  # nearer (lower in the image) paints last
    for t in range(n_frames):
        frame_a, frame_b = a[t], b[t]
        frame_b.fill(BACKGROUND_SEGMENT)
        phase = 2 * np.pi * t / max(n_frames, 1)
        field = np.cos(phase) * field_a + np.sin(phase) * field_b
        patches = field > np.quantile(field, 0.9)
        frame_b[np.repeat(np.repeat(patches, _CELL, 0), _CELL, 1)[:height, :width]] = 0

        labels = iter(permutations[t])
        for k in range(N_SPURIOUS):
            star = _star(
                height,
                width,
                spurious_centre[k] + spurious_drift[t, k],
                spurious_radius[k],
                spurious_lobes[k],
                spurious_phase[t, k],
            )
            if star is not None:
                window, inside = star
                frame_b[window][inside] = next(labels)
        for k in depth[t]:
            shape = _ellipse(height, width, centres[t, k], axes[k], headings[k])
            if shape is None:
                continue
            window, inside, _ = shape
            frame_a[window][inside] = tracks["ids"][k]
            if speeds[t, k] < 0.3:
                continue  # no flow, no motion segment: the vehicle melts into the background
            grown = _ellipse(
                height,
                width,
                centres[t, k] + jitter[t, k],
                axes[k],
                headings[k],
                grow=margin[t, k],
                angle=True,
            )
            window, inside, angle = grown
            # over-segmentation: the segment splits into sectors around the vehicle's centre
            sector = ((angle + piece_phase[t, k]) % (2 * np.pi)) * (pieces[t, k] / (2 * np.pi))
            sector = np.minimum(sector.astype(np.intp), pieces[t, k] - 1)
            ids = np.array([next(labels) for _ in range(pieces[t, k])], dtype=np.uint16)
            frame_b[window][inside] = ids[sector[inside]]
        frame_b[:BORDER] = 0
        frame_b[-BORDER:] = 0
        frame_b[:, :BORDER] = 0
        frame_b[:, -BORDER:] = 0
    return a, b
