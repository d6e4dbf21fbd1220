"""Motion-compensated interpolation: each frame from its samples and its neighbours' moved samples."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch.nn import functional as F

from physics._validate import check_int, check_positive

from ..holdout import held_out_pixels, without_pixels
from ..interpolation import scattered_interpolation
from .matching import MOTION, block_grid, block_index, check_velocity_grid, estimate_motion, frame_samples

MAX_PASSES = 10
"""The most rounds of motion estimation (each costs a whole estimate; 2 is the most any case here used)."""


def _gaussian_blur(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (F, H, W) images, zero outside."""
    full = max(1, int(3.0 * sigma + 0.5))
    # beyond the image the kernel only meets zeros (a sigma of 1e12 ran out of memory); cut
    # there, it keeps the whole kernel's normalisation (the Gaussian integral over it)
    radius = min(full, max(images.shape[-2:]))
    x = torch.arange(-radius, radius + 1, dtype=torch.float32)
    kernel = torch.exp(-(x**2) / (2.0 * sigma**2))
    if radius == full:
        kernel = kernel / kernel.sum()
    else:
        kernel = kernel / (math.sqrt(2.0 * math.pi) * sigma * math.erf((full + 0.5) / (math.sqrt(2.0) * sigma)))
    out = F.conv2d(images[:, None], kernel.view(1, 1, -1, 1), padding=(radius, 0))
    return F.conv2d(out, kernel.view(1, 1, 1, -1), padding=(0, radius))[:, 0]


def compensated_frames(
    samples,
    velocity: np.ndarray,
    fallback: np.ndarray,
    *,
    block: int = MOTION["block"],
    reach: int = MOTION["reach"],
    sigma: float | None = None,
    support: float = 0.02,
) -> np.ndarray:
    """Each frame from its samples and its neighbours' samples moved along ``velocity``.

    The moved samples are splatted bilinearly and normalised by their Gaussian-blurred
    weight (normalised convolution, Knutsson & Westin 1993); where that weight is low
    (no sample within a few ``sigma``) the result blends into ``fallback``.

    Parameters
    ----------
    samples : Samples
        ``values``, ``known`` (T, H, W).
    velocity : (T, n_rows, n_cols, 2) array
        Block velocities (px/frame) from :func:`estimate_motion`.
    fallback : (T, H, W) array
        Used where no sample lands nearby.
    block : int
        Block size of ``velocity`` in pixels (>= 1), as given to :func:`estimate_motion`.
    reach : int
        Neighbouring frames used on either side (>= 0).
    sigma : float or None
        Width of the normalising Gaussian, px (> 0); ``None``: the mean spacing of the
        moved samples, ``sqrt(H W / n)`` for ``n`` samples per frame.
    support : float
        Blurred weight at which the result is half samples, half ``fallback`` (> 0).

    Returns
    -------
    (T, H, W) ndarray of float32
    """
    block = check_int("block", block, low=1)
    reach = check_int("reach", reach, low=0)
    support = check_positive("support", support)
    T, H, W = samples.values.shape
    if sigma is None:
        per_frame = samples.known.sum() / T * min(2 * reach + 1, T)
        sigma = float(np.sqrt(H * W / max(per_frame, 1.0)))
    sigma = check_positive("sigma", sigma)
    velocity = np.asarray(velocity, dtype=np.float32)
    expected = (T, *block_grid((H, W), block), 2)
    if velocity.shape != expected:
        raise ValueError(f"velocity has shape {velocity.shape}; expected {expected} for blocks of {block} px")
    fallback = np.asarray(fallback, dtype=np.float32)
    if fallback.shape != (T, H, W):
        raise ValueError(f"fallback has shape {fallback.shape}; expected {(T, H, W)}")
    frames = frame_samples(samples)
    numerator, weight = torch.zeros(T * H * W), torch.zeros(T * H * W)
    for t in range(T):
        for s in range(max(0, t - reach), min(T, t + reach + 1)):
            points, values = frames[s]
            v = velocity[(t, *block_index(points, block))]
            moved = torch.from_numpy(points + v * (t - s))
            x = torch.from_numpy(values)
            r0, c0 = moved[:, 0].floor(), moved[:, 1].floor()
            fr, fc = moved[:, 0] - r0, moved[:, 1] - c0
            corners = ((0, 0, (1 - fr) * (1 - fc)), (0, 1, (1 - fr) * fc), (1, 0, fr * (1 - fc)), (1, 1, fr * fc))
            for dr, dc, w in corners:
                r, c = (r0 + dr).long(), (c0 + dc).long()
                inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
                flat = (t * H * W + r * W + c)[inside]
                numerator.index_add_(0, flat, w[inside] * x[inside])
                weight.index_add_(0, flat, w[inside])
    numerator = _gaussian_blur(numerator.view(T, H, W), sigma)
    weight = _gaussian_blur(weight.view(T, H, W), sigma)
    blend = weight / (weight + support)
    video = blend * numerator / weight.clamp_min(1e-12) + (1 - blend) * torch.from_numpy(fallback)
    return video.numpy().astype(np.float32)


def iterated_motion(
    samples,
    *,
    passes: int = 1,
    block: int = MOTION["block"],
    max_speed: float = MOTION["max_speed"],
    step: float = MOTION["step"],
    reach: int = MOTION["reach"],
    window: int = MOTION["window"],
    refine_reach: int | None = None,
    subpixel: bool = False,
    sigma: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Block velocities after ``passes`` rounds of matching, each against a sharper video.

    The first round matches against the cubic interpolation, each later one against the
    previous round's :func:`compensated_frames`; the last round's video is not built.

    Parameters
    ----------
    samples : Samples
        ``values``, ``known`` (T, H, W).
    passes : int
        Rounds of :func:`estimate_motion` (>= 1).
    block : int
        See :func:`estimate_motion` (as the five below).
    max_speed : float
    step : float
    reach : int
    window : int
    refine_reach : int or None
    subpixel : bool
    sigma : float
        See :func:`compensated_frames`.

    Returns
    -------
    velocity : (T, n_rows, n_cols, 2) ndarray of float32
        The last round's block velocities, px/frame.
    cubic : (T, H, W) ndarray of float32
        The cubic interpolation of the samples (the first round's reference).
    """
    passes = check_int("passes", passes, low=1, high=MAX_PASSES)
    cubic = scattered_interpolation(samples, "cubic")
    options = {
        "block": block,
        "max_speed": max_speed,
        "step": step,
        "reach": reach,
        "window": window,
        "refine_reach": refine_reach,
        "subpixel": subpixel,
    }
    velocity = estimate_motion(samples, cubic, **options)
    for _ in range(passes - 1):
        video = compensated_frames(samples, velocity, cubic, block=block, reach=reach, sigma=sigma)
        velocity = estimate_motion(samples, video, **options)
    return velocity, cubic


def check_motion_options(*, passes: int, block: int, max_speed: float, step: float, reach: int, window: int,
                         sigma: float | None) -> dict:
    """The options of :func:`motion_compensated_interpolation`, checked before any samples are needed."""
    max_speed, step = check_velocity_grid(max_speed, step)  # a grid too fine or too wide refused here
    return {
        "passes": check_int("passes", passes, low=1, high=MAX_PASSES),
        "block": check_int("block", block, low=1),
        "max_speed": max_speed,
        "step": step,
        "reach": check_int("reach", reach, low=1),
        "window": check_int("window", window, low=0),
        "sigma": None if sigma is None else check_positive("sigma", sigma),
    }


def motion_compensated_interpolation(
    samples,
    *,
    passes: int = 1,
    block: int = MOTION["block"],
    max_speed: float = MOTION["max_speed"],
    step: float = MOTION["step"],
    reach: int = MOTION["reach"],
    window: int = MOTION["window"],
    sigma: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Alternate motion estimation and compensated interpolation, from the cubic interpolation.

    Parameters
    ----------
    samples : Samples
        ``values``, ``known`` (T, H, W).
    passes : int
        Rounds of :func:`estimate_motion` then :func:`compensated_frames` (>= 1), see
        :func:`iterated_motion`; the cubic interpolation also fills where no sample lands.
    block : int
        See :func:`estimate_motion` (as the four below).
    max_speed : float
    step : float
    reach : int
    window : int
    sigma : float
        See :func:`compensated_frames`.

    Returns
    -------
    video : (T, H, W) ndarray of float32
    velocity : (T, n_rows, n_cols, 2) ndarray of float32
        The last round's block velocities, px/frame.
    """
    options = {"block": block, "reach": reach, "sigma": sigma}
    velocity, cubic = iterated_motion(samples, passes=passes, max_speed=max_speed, step=step, window=window, **options)
    return compensated_frames(samples, velocity, cubic, **options), velocity


def held_out_errors(samples, velocity: np.ndarray, *, block: int = MOTION["block"], reach: int = MOTION["reach"],
                    fraction: float = 0.1, seed: int = 0) -> dict:
    """How well the samples predict a seeded share of themselves, with and without ``velocity``.

    A ``fraction`` of the scene's pixels is held out, every frame of them (so the others'
    samples of other frames do not give them away, and a static pattern stays static,
    with one triangulation); the cubic interpolation of
    the others and their :func:`compensated_frames` along ``velocity`` (estimated from
    all the samples: the test is of the motion model, not of its estimate) predict them.

    Returns
    -------
    dict
        ``cubic`` and ``motion``: RMS errors at the held-out samples; ``held_out``: how many.
    """
    pixels = held_out_pixels(samples.known.shape[1:], fraction, seed, 104_729)
    held = samples.known & pixels
    training = without_pixels(samples, pixels)
    cubic = scattered_interpolation(training, "cubic")
    moved = compensated_frames(training, velocity, cubic, block=block, reach=reach)
    truth = samples.values[held]
    return {"cubic": float(np.sqrt(np.mean((cubic[held] - truth) ** 2))),
            "motion": float(np.sqrt(np.mean((moved[held] - truth) ** 2))), "held_out": int(held.sum())}
