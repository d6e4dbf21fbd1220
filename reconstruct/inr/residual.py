"""The network's residual at the samples, interpolated and added back.

A SIREN fitted to the expanded samples (eq. 6) leaves a residual at them: detail finer
than its smoothness lets it follow. Where a method interpolates each frame from its own
samples, piecewise-linear interpolation keeps that detail exactly at the samples and
between them; the sum ``network + w * linear(samples - network)`` is the network with
the interpolation's detail restored (kriging with the network as the trend).

The weight ``w`` depends on what the network's input was:

- the voxel grid (the motion check found no motion that helps the samples predict each
  other, :func:`reconstruct.inr.coordinates.motion_coordinates`): each frame's gaps are
  filled from that frame's samples alone, by the network as by an interpolation, and
  ``w = 1`` restores the interpolation's exactness at the samples;
- motion-compensated coordinates: other frames' samples, carried along the motion, fill
  this frame's gaps, and a per-frame interpolation of the residual would override them.
  ``w`` is then the least-squares weight with which the residuals of the other samples
  predict those of a seeded tenth of the scene's sampled pixels (every frame of them)
  held out, clipped to [0, 1]: near 0 where the residual is texture or noise that its
  neighbours do not predict.

Measured on the scene suite and on scenes outside it (``docs/reconstruction.md``).
"""

from __future__ import annotations

import numpy as np

from physics import Samples

from ..holdout import held_out_pixels, without_pixels
from ..interpolation import scattered_interpolation

HELD_OUT = 0.1
"""Share of the sampled scene pixels whose residual the others predict, to weigh the correction."""


def residual_weight(residual: Samples, *, seed: int = 0) -> float:
    """Least-squares weight, in [0, 1], of the linear interpolation of ``residual`` at held-out samples.

    Parameters
    ----------
    residual : Samples
        The network's residual at the samples (``values`` where ``known``).
    seed : int
        Seed of the held-out pixels.

    Returns
    -------
    float
        ``<p, r> / <p, p>`` over the held-out samples, ``r`` their residuals and ``p`` the
        interpolation of the others' at them, clipped to [0, 1]; 0 when there is nothing
        to hold out.
    """
    pixels = held_out_pixels(residual.known.shape[1:], HELD_OUT, seed, 15_485_863)
    training = without_pixels(residual, pixels)
    scored = residual.known & pixels
    if not scored.any() or not training.known.any():
        return 0.0
    predicted = scattered_interpolation(training, "linear")[scored]
    power = float(np.dot(predicted, predicted))
    if power == 0.0:
        return 0.0
    return float(np.clip(np.dot(predicted, residual.values[scored]) / power, 0.0, 1.0))


def add_residual(video: np.ndarray, samples: Samples, *, motion_input: bool, seed: int = 0) -> tuple[np.ndarray, float]:
    """The network's video plus its weighted, interpolated residual at the samples (module docstring).

    Parameters
    ----------
    video : (T, H, W) ndarray
        The network's prediction at every voxel.
    samples : Samples
        The expanded samples it was fitted to.
    motion_input : bool
        Whether the network's input was motion-compensated coordinates (else the voxel grid).
    seed : int
        Seed of the held-out pixels that weigh the correction with a motion input.

    Returns
    -------
    video : (T, H, W) ndarray of float32
    weight : float
        The weight ``w`` given to the interpolated residual.
    """
    residual = Samples(np.where(samples.known, samples.values - video, 0).astype(np.float32), samples.known)
    weight = residual_weight(residual, seed=seed) if motion_input else 1.0
    if weight == 0.0:
        return video.astype(np.float32, copy=False), weight
    corrected = video + np.float32(weight) * scattered_interpolation(residual, "linear")
    return corrected.astype(np.float32, copy=False), weight
