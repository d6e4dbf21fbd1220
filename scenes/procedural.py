"""Procedural dynamic scenes, deterministic, at any size ``(H, W)`` and frame count T.

Every generator has the signature ``generator(size, frames, *, seed=0, **options)`` and
returns a float32 ``(T, H, W)`` video in [0, 1]. Geometry is defined in *scene units*:
the origin at the frame centre, +x along columns, +y along rows (downwards), and the
shorter side of the frame spanning [-1, 1]; so a scene looks the same at any size.
Edges are anti-aliased by rendering ``supersample x supersample`` samples per pixel
and averaging them (a box filter; ``bars`` computes each pixel's covered share exactly,
and ``bars`` and ``static_blocks`` are in pixels). Speeds are per frame, so frame k is
time k: rotations in radians per frame (the ``photo`` scene's in degrees), translations in
scene units per frame (``moving_disc``; 0.05 is 1.6 px at 64 px and 6.4 px at 256 px) or
pixels per frame where the name says ``_px``.
"""

from __future__ import annotations

import os
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.ndimage import gaussian_filter

from physics._validate import ParameterError, check_int, check_range, parse_size


def _warn_if_aliased(scene: str, option: str, step: float, period: float, frames: int) -> None:
    """Warn where a motion per frame exceeds half its pattern's period: frame to frame it looks
    like another, slower or reversed motion (a wagon wheel; at the period itself, none)."""
    if frames > 1 and abs(step) > period / 2:
        seen = (step + period / 2) % period - period / 2
        warnings.warn(f"{scene}: {option} = {step:g} is more than half the pattern's period ({period:.4g}) per "
                      f"frame: between frames it looks like {seen:.4g} (temporal aliasing)", stacklevel=3)


def _check_common(size, frames, supersample) -> tuple[tuple[int, int], int, int]:
    return (
        parse_size("size", size),
        check_int("frames", frames, low=1),
        check_int("supersample", supersample, low=1, high=MAX_SUPERSAMPLE),
    )


MAX_SUPERSAMPLE = 16
"""The most samples per pixel side (16 x 16 per pixel; 10**6 ran out of memory)."""


def _sample_grid(size: tuple[int, int], supersample: int) -> tuple[np.ndarray, np.ndarray]:
    """Scene-unit coordinates ``(y, x)`` of the sub-pixel samples, each float32 ``(H*s, W*s)``."""
    height, width = size
    scale = 2.0 / min(height, width)
    rows = ((np.arange(height * supersample) + 0.5) / supersample - height / 2) * scale
    cols = ((np.arange(width * supersample) + 0.5) / supersample - width / 2) * scale
    y, x = np.meshgrid(rows.astype(np.float32), cols.astype(np.float32), indexing="ij")
    return y, x


def _box_down(image: np.ndarray, supersample: int) -> np.ndarray:
    """Average ``supersample x supersample`` blocks: ``(H*s, W*s) -> (H, W)``."""
    rows, cols = image.shape[0] // supersample, image.shape[1] // supersample
    return image.reshape(rows, supersample, cols, supersample).mean(axis=(1, 3))


def _render(size, frames: int, supersample: int, shade) -> np.ndarray:
    """Box-average ``shade(k) -> (H*s, W*s)`` sample intensities for each frame k.

    Frames are independent, and numpy's array arithmetic releases the GIL, so they are
    shaded on a thread per core (the result does not depend on their number).
    """
    video = np.empty((frames, *size), np.float32)

    def one(k):
        video[k] = np.clip(_box_down(shade(k), supersample), 0.0, 1.0)

    with ThreadPoolExecutor(max_workers=min(frames, os.cpu_count() or 1)) as pool:
        list(pool.map(one, range(frames)))
    return video


def _smooth_noise(shape: tuple[int, int], rng: np.random.Generator, sigma_px: float) -> np.ndarray:
    """Gaussian-filtered white noise rescaled to [0, 1]: a soft, static texture."""
    noise = gaussian_filter(rng.standard_normal(shape), sigma_px, mode="wrap")
    span = np.ptp(noise)
    texture = (noise - noise.min()) / span if span > 0 else np.zeros(shape)
    return texture.astype(np.float32)


def fan(
    size,
    frames: int,
    *,
    seed: int = 0,
    blades: int = 5,
    speed_rad_per_frame: float = 0.12,
    supersample: int = 4,
) -> np.ndarray:
    """A ceiling fan seen from below: textured blades rotating about a hub.

    Parameters
    ----------
    size : (H, W), int or str
        Frame size in pixels.
    frames : int
        Number of frames T.
    seed : int
        Seeds the start angle, the wood-grain phases and the ceiling texture.
    blades : int
        Number of blades (>= 1; beyond about 8 they start to touch near the hub).
    speed_rad_per_frame : float
        Rotation per frame in radians (clockwise on screen when positive).
    supersample : int
        Samples per pixel along each axis.

    Returns
    -------
    (T, H, W) ndarray of float32 in [0, 1]
    """
    size, frames, supersample = _check_common(size, frames, supersample)
    blades = check_int("blades", blades, low=1)
    speed = check_range("speed_rad_per_frame", speed_rad_per_frame)
    _warn_if_aliased("fan", "speed_rad_per_frame", speed, 2 * np.pi / blades, frames)
    rng = np.random.default_rng(check_int("seed", seed, low=0))
    angle0 = rng.uniform(0, 2 * np.pi)
    grain_phase = rng.uniform(0, 2 * np.pi, blades).astype(np.float32)
    ceiling = 0.18 + 0.12 * _smooth_noise(
        (size[0] * supersample, size[1] * supersample), rng, 4.0 * supersample
    )
    r_hub, r_in, r_out, w_in, w_out, tip_len = 0.16, 0.12, 0.86, 0.07, 0.17, 0.08
    y, x = _sample_grid(size, supersample)
    radius = np.hypot(x, y)
    period = 2 * np.pi / blades
    # Only the samples that a blade or the hub can reach change from frame to frame (the
    # blades lie within r_out + tip_len of the axis): the others stay the ceiling.
    hub, ring = radius < r_hub, (radius >= r_hub) & (radius < r_out + tip_len)
    r_hub_s, theta_hub = radius[hub], np.arctan2(y[hub], x[hub])
    r_ring, theta_ring = radius[ring], np.arctan2(y[ring], x[ring])
    hub_tone = 0.85 - 0.25 * (r_hub_s / r_hub) ** 2

    def local(r, theta, offset):
        """Index of the nearest blade (or screw) and the sample in its frame (u along, v across)."""
        turns = (theta - offset) / period + 0.5
        index = np.floor(turns)
        rel = (turns - index - 0.5) * period
        return index.astype(int) % blades, r * np.cos(rel), r * np.sin(rel)

    def shade(k):
        # Blades are far apart, so each sample sees only the blade of its angular sector.
        index, u, v = local(r_ring, theta_ring, angle0 + speed * k)
        half_width = w_in + (w_out - w_in) * np.clip((u - r_in) / (r_out - r_in), 0, 1)
        body = (u > r_in) & (u < r_out) & (np.abs(v) < half_width)
        tip = (u >= r_out) & (((u - r_out) / tip_len) ** 2 + (v / w_out) ** 2 < 1)
        grain = np.sin(2 * np.pi * (9.0 * v / w_out + 0.8 * np.sin(7.0 * u)) + grain_phase[index])
        bevel = np.clip((half_width - np.abs(v)) / 0.03, 0, 1)  # darker rims read as edges
        blade = (0.575 + 0.125 * grain) * (0.6 + 0.4 * bevel)
        image = ceiling.copy()
        image[ring] = np.where(body | tip, blade, ceiling[ring])
        # Screws on the hub turn with the blades and show the rotation near the axis.
        _, su, sv = local(r_hub_s, theta_hub, angle0 + speed * k + period / 2)
        image[hub] = np.where(np.hypot(su - 0.09, sv) < 0.022, 0.3, hub_tone)
        return image

    return _render(size, frames, supersample, shade)


def _smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two signed distances (blend radius ``k``)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def spinner(
    size,
    frames: int,
    *,
    seed: int = 0,
    lobes: int = 3,
    speed_rad_per_frame: float = 0.35,
    spin_down_per_frame: float = 0.01,
    supersample: int = 4,
) -> np.ndarray:
    """A fidget-spinner toy spinning down: a smooth lobed body with bearing rings.

    Parameters
    ----------
    size : (H, W), int or str
        Frame size in pixels.
    frames : int
        Number of frames T.
    seed : int
        Seeds the start angle and the background texture.
    lobes : int
        Number of outer lobes, 2 to 5 (more would overlap).
    speed_rad_per_frame : float
        Initial rotation per frame in radians.
    spin_down_per_frame : float
        Relative speed loss per frame, in [0, 1): the angular speed at frame k is
        ``speed * (1 - spin_down) ** k``.
    supersample : int
        Samples per pixel along each axis.

    Returns
    -------
    (T, H, W) ndarray of float32 in [0, 1]
    """
    size, frames, supersample = _check_common(size, frames, supersample)
    lobes = check_int("lobes", lobes, low=2, high=5)
    speed = check_range("speed_rad_per_frame", speed_rad_per_frame)
    _warn_if_aliased("spinner", "speed_rad_per_frame", speed, 2 * np.pi / lobes, frames)
    decay = check_range("spin_down_per_frame", spin_down_per_frame, 0.0, 0.999)
    rng = np.random.default_rng(check_int("seed", seed, low=0))
    angle0 = rng.uniform(0, 2 * np.pi)
    background = 0.08 + 0.1 * _smooth_noise(
        (size[0] * supersample, size[1] * supersample), rng, 6.0 * supersample
    )
    # Angle of frame k: the sum of the decaying per-frame speeds before it.
    steps = speed * (1.0 - decay) ** np.arange(frames)
    angles = angle0 + np.concatenate([[0.0], np.cumsum(steps)[:-1]])
    arm, r_lobe, r_centre, r_hole = 0.55, 0.3, 0.33, 0.2

    y, x = _sample_grid(size, supersample)
    radius, theta = np.hypot(x, y), np.arctan2(y, x)
    hub = radius - r_centre
    period = 2 * np.pi / lobes

    def shade(k):
        # Distance to the centre of the nearest lobe, and its index. The lobes are far
        # apart, so blending the hub with the nearest lobe alone gives the whole body.
        turns = (theta - float(angles[k])) / period + 0.5
        index = np.floor(turns)
        rel = (turns - index - 0.5) * period
        lobe_dist = np.hypot(radius * np.cos(rel) - arm, radius * np.sin(rel))
        body = _smooth_min(hub, lobe_dist - r_lobe, 0.12)
        image = np.where(body < 0, 0.55 + 0.25 * np.clip(-body / 0.08, 0, 1), background)
        # One bearing is brighter, so that the rotation shows even across steps of 2π/lobes.
        cap = np.where(index.astype(int) % lobes == 0, np.float32(0.95), np.float32(0.75))
        for dist, tone in ((radius, 0.75), (lobe_dist, cap)):
            ring = (dist < r_hole) & (dist > 0.7 * r_hole)
            image = np.where(dist < 0.7 * r_hole, tone, np.where(ring, 0.25, image))
        return image

    return _render(size, frames, supersample, shade)


def _lightning_tree(rng: np.random.Generator, extent: tuple[float, float], branch_prob: float):
    """Segments of a branching bolt, in scene units.

    The main channel starts at the top edge and random-walks downwards until it leaves
    the frame; after each step a side branch is spawned with ``branch_prob``; branches
    walk for a limited length and may branch again (up to depth 3).

    Returns
    -------
    starts, ends : (N, 2) ndarray
        Segment end points as ``(y, x)``; every segment is ``_BOLT_STEP`` long.
    start_length : (N,) ndarray
        Distance along the channel from the origin to each segment start (sets when the
        segment lights up).
    weight : (N,) ndarray
        Core brightness of each segment (1 for the main channel, less on branches).
    """
    half_h, half_w = extent
    starts, lengths, weights = [], [], []
    headings = []
    origin = np.array([-half_h, rng.uniform(-0.4, 0.4) * half_w])
    stack = [(origin, np.pi / 2, 0.0, 0, np.inf, 1.0)]
    while stack and len(starts) < _BOLT_MAX_SEGMENTS:
        pos, heading, length, depth, budget, weight = stack.pop()
        main_heading, travelled = heading, 0.0
        while travelled < budget and abs(pos[0]) <= half_h and abs(pos[1]) <= half_w:
            if rng.uniform() < 0.25:  # a kink every few steps gives the jagged look
                heading += rng.normal(0, 0.6)
            heading += 0.25 * (main_heading - heading)
            starts.append(pos)
            headings.append(heading)
            lengths.append(length)
            weights.append(weight)
            pos = pos + _BOLT_STEP * np.array([np.sin(heading), np.cos(heading)])
            length += _BOLT_STEP
            travelled += _BOLT_STEP
            if depth < 3 and rng.uniform() < branch_prob:
                side = rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 0.9)
                reach = (budget - travelled if np.isfinite(budget) else 1.2) * rng.uniform(0.3, 0.7)
                stack.append((pos, heading + side, length, depth + 1, reach, 0.55 * weight))
    starts, headings = np.array(starts), np.array(headings)
    ends = starts + _BOLT_STEP * np.stack([np.sin(headings), np.cos(headings)], axis=1)
    return starts, ends, np.array(lengths), np.array(weights)


_BOLT_STEP = 0.02  # scene units per channel segment
_BOLT_MAX_SEGMENTS = 20000


def lightning(
    size,
    frames: int,
    *,
    seed: int = 0,
    branch_prob: float = 0.08,
    growth_fraction: float = 0.75,
    fade_frames: float | None = None,
    supersample: int = 3,
) -> np.ndarray:
    """Branching lightning rays growing from the top edge over a dark, flash-lit sky.

    The leader moves at a constant speed along the channels, so the tree grows and
    branches frame by frame; its longest path is reached at frame
    ``growth_fraction * (T - 1)``. The channels are sampled densely, splatted
    bilinearly onto a grid ``supersample`` times finer than the output and blurred
    with a Gaussian core (0.7 output px), then box-averaged; a wider glow (4 px) is
    added at output resolution, and the cloudy sky brightens with the lit length.

    Parameters
    ----------
    size : (H, W), int or str
        Frame size in pixels.
    frames : int
        Number of frames T (with T = 1 the frame shows the full tree).
    seed : int
        Seeds the channel shape, the branching and the cloud texture.
    branch_prob : float
        Probability of a side branch per channel step of 0.02 scene units, in [0, 0.5].
    growth_fraction : float
        Fraction of the video, in (0, 1], over which the tree grows to its full extent.
    fade_frames : float, optional
        If given, lit channels decay as ``exp(-age / fade_frames)``; else they stay lit.
    supersample : int
        Fine-grid samples per output pixel along each axis.

    Returns
    -------
    (T, H, W) ndarray of float32 in [0, 1]
    """
    size, frames, supersample = _check_common(size, frames, supersample)
    branch_prob = check_range("branch_prob", branch_prob, 0.0, 0.5)
    growth = check_range("growth_fraction", growth_fraction, 1e-6, 1.0)
    if fade_frames is not None:
        fade_frames = check_range("fade_frames", fade_frames, 1e-6)
    rng = np.random.default_rng(check_int("seed", seed, low=0))
    height, width = size
    scale = 2.0 / min(height, width)  # scene units per output pixel
    starts, ends, start_length, weight = _lightning_tree(
        rng, (height * scale / 2, width * scale / 2), branch_prob
    )
    fine = (height * supersample, width * supersample)
    clouds = _box_down(_smooth_noise(fine, rng, 10.0 * supersample), supersample)
    sigma_core = 0.7 * supersample  # fine pixels
    step_fine = _BOLT_STEP / scale * supersample
    # Sub-points no further apart than half the core width, so that the lines are smooth.
    n_sub = max(1, int(np.ceil(step_fine / (0.5 * sigma_core))))
    frac = (np.arange(n_sub) + 0.5) / n_sub
    points = starts[:, None, :] + frac[None, :, None] * (ends - starts)[:, None, :]
    rows = ((points[..., 0] / scale + height / 2) * supersample - 0.5).ravel()
    cols = ((points[..., 1] / scale + width / 2) * supersample - 0.5).ravel()
    length = (start_length[:, None] + frac[None, :] * _BOLT_STEP).ravel()
    weight = np.repeat(weight, n_sub)
    # A line of splats of this weight has a peak of ``weight`` after the Gaussian core blur.
    splat = weight * (step_fine / n_sub) * np.sqrt(2 * np.pi) * sigma_core
    arrival = length / length.max() * growth * (frames - 1) if frames > 1 else np.zeros_like(length)

    accumulated = np.zeros(fine)
    lit_before = np.zeros(length.shape, bool)
    total_weight = float(weight.sum())
    video = np.empty((frames, height, width), np.float32)
    for k in range(frames):
        if fade_frames is not None and k:
            accumulated *= np.exp(-1.0 / fade_frames)
        lit = arrival <= k + 1e-9
        new = lit & ~lit_before
        lit_before = lit
        _splat_bilinear(accumulated, rows[new], cols[new], splat[new])
        core = _box_down(gaussian_filter(accumulated, sigma_core, mode="constant"), supersample)
        # The glow is smooth, so output resolution suffices; scaled to the core's peak.
        glow = gaussian_filter(_box_down(accumulated, supersample), 4.0, mode="constant")
        glow *= 4.0 * supersample / sigma_core
        flash = float(weight[lit].sum()) / total_weight
        sky = 0.04 + (0.05 + 0.25 * flash) * clouds
        video[k] = np.clip(sky + core + 0.25 * glow, 0.0, 1.0)
    return video


def _splat_bilinear(
    grid: np.ndarray, rows: np.ndarray, cols: np.ndarray, weights: np.ndarray
) -> None:
    """Add point ``weights`` at continuous ``(rows, cols)`` to ``grid`` with bilinear weights."""
    r0, c0 = np.floor(rows).astype(int), np.floor(cols).astype(int)
    fr, fc = rows - r0, cols - c0
    for dr, dc, w in (
        (0, 0, (1 - fr) * (1 - fc)),
        (0, 1, (1 - fr) * fc),
        (1, 0, fr * (1 - fc)),
        (1, 1, fr * fc),
    ):
        r, c = r0 + dr, c0 + dc
        ok = (r >= 0) & (r < grid.shape[0]) & (c >= 0) & (c < grid.shape[1])
        np.add.at(grid, (r[ok], c[ok]), (weights * w)[ok])


def bars(
    size,
    frames: int,
    *,
    seed: int = 0,
    period_px: float = 16.0,
    speed_px_per_frame: float = 1.0,
    duty: float = 0.5,
) -> np.ndarray:
    """Vertical bright bars on a dark background, moving along columns (+x).

    Each pixel holds the exact share of it the bars cover (the box filter of the ideal
    pattern), so a sub-pixel speed moves them smoothly: sampled 4 x 4 per pixel they moved
    in steps of a quarter pixel, two frames of 0.1 px/frame alike.

    Parameters
    ----------
    size : (H, W), int or str
        Frame size in pixels.
    frames : int
        Number of frames T.
    seed : int
        Seeds the phase of the bars (in [0, period)).
    period_px : float
        Bar period in output pixels (> 0).
    speed_px_per_frame : float
        Shift per frame in output pixels.
    duty : float
        Fraction of each period that is bright, in [0, 1].

    Returns
    -------
    (T, H, W) ndarray of float32 with values 0.1 (dark) to 0.9 (bright), blended at edges
    """
    (height, width), frames = parse_size("size", size), check_int("frames", frames, low=1)
    period = check_range("period_px", period_px, 1e-6)
    speed = check_range("speed_px_per_frame", speed_px_per_frame)
    duty = check_range("duty", duty, 0.0, 1.0)
    _warn_if_aliased("bars", "speed_px_per_frame", speed, period, frames)
    phase = np.random.default_rng(check_int("seed", seed, low=0)).uniform(0, period)
    edges = np.arange(width + 1, dtype=np.float64) - width / 2  # pixel boundaries, output px

    def bright(u):
        """Bright length of the pattern over [0, u) (u may be negative)."""
        return np.floor(u / period) * duty * period + np.minimum(np.mod(u, period), duty * period)

    video = np.empty((frames, height, width), np.float32)
    for k in range(frames):
        cover = np.diff(bright(edges - speed * k - phase))
        video[k] = 0.1 + 0.8 * np.clip(cover, 0.0, 1.0)
    return video


def moving_disc(
    size,
    frames: int,
    *,
    seed: int = 0,
    radius: float = 0.25,
    velocity_per_frame: tuple[float, float] | None = None,
    supersample: int = 4,
) -> np.ndarray:
    """A bright disc moving in a straight line, bouncing off the frame edges.

    Parameters
    ----------
    size : (H, W), int or str
        Frame size in pixels.
    frames : int
        Number of frames T.
    seed : int
        Seeds the start position and, when ``velocity_per_frame`` is None, the velocity.
    radius : float
        Disc radius in scene units (the shorter side spans 2 units), in (0, 1].
    velocity_per_frame : (vy, vx), optional
        Displacement per frame in scene units; default a seeded direction at 0.05 / frame.
    supersample : int
        Samples per pixel along each axis.

    Returns
    -------
    (T, H, W) ndarray of float32: the disc at 0.9 on a 0.1 background, edges blended
    """
    size, frames, supersample = _check_common(size, frames, supersample)
    radius = check_range("radius", radius, 1e-6, 1.0)
    rng = np.random.default_rng(check_int("seed", seed, low=0))
    half = np.array(size, float) / min(size)  # half extents (y, x) in scene units
    room = np.maximum(half - radius, 0.0)
    start = rng.uniform(-room, room)
    if velocity_per_frame is None:
        direction = rng.uniform(0, 2 * np.pi)
        velocity = 0.05 * np.array([np.sin(direction), np.cos(direction)])
    else:
        if not isinstance(velocity_per_frame, (tuple, list)) or len(velocity_per_frame) != 2:
            raise ParameterError("velocity_per_frame", velocity_per_frame, "expected a pair (vy, vx)")
        velocity = np.array([check_range("velocity_per_frame", v) for v in velocity_per_frame])

    y, x = _sample_grid(size, supersample)

    def shade(k):
        # Reflect the free path into the box [-room, room] (a triangle wave per axis).
        free = start + velocity * k + room
        span = np.where(room > 0, 2 * room, 1.0)
        centre = np.where(room > 0, np.abs((free + span) % (2 * span) - span) - room, 0.0)
        return np.where(np.hypot(y - centre[0], x - centre[1]) < radius, 0.9, 0.1)

    return _render(size, frames, supersample, shade)


def static_blocks(
    size,
    frames: int,
    *,
    seed: int = 0,
    block_px: int = 8,
    levels: int = 8,
) -> np.ndarray:
    """A static piecewise-constant scene: random grey blocks, identical in every frame.

    Blocks are aligned to the pixel grid (no anti-aliasing), so each block is exactly
    constant; useful for checks that must be exact, such as interpolation tests.

    Parameters
    ----------
    size : (H, W), int or str
        Frame size in pixels; blocks at the bottom/right edges are cut.
    frames : int
        Number of (identical) frames T.
    seed : int
        Seeds the block values.
    block_px : int
        Block side in pixels (>= 1).
    levels : int
        Number of grey levels, evenly spaced in [0.1, 0.9] (>= 2).

    Returns
    -------
    (T, H, W) ndarray of float32
    """
    (height, width), frames = parse_size("size", size), check_int("frames", frames, low=1)
    block = check_int("block_px", block_px, low=1)
    levels = check_int("levels", levels, low=2)
    rng = np.random.default_rng(check_int("seed", seed, low=0))
    grid = rng.integers(0, levels, (-(-height // block), -(-width // block)))
    values = 0.1 + 0.8 * grid / (levels - 1)
    # each pixel its block's value (a block larger than the frame: one value, no huge array)
    image = values[np.arange(height)[:, None] // block, np.arange(width)[None, :] // block].astype(np.float32)
    return np.broadcast_to(image, (frames, height, width)).copy()
