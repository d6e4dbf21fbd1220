"""Tiny videos and operators shared by the reconstruction tests."""

import numpy as np

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator


def moving_blob(T: int, H: int, W: int) -> np.ndarray:
    """A smooth bright blob moving right over a gradient background, values in [0, 1]; (T, H, W)."""
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    frames = []
    for k in range(T):
        centre = (H / 2, W / 4 + k * W / (2 * T))
        blob = np.exp(-((r - centre[0]) ** 2 + (c - centre[1]) ** 2) / (2 * (H / 6) ** 2))
        frames.append(0.2 + 0.3 * c / W + 0.5 * blob)
    return np.stack(frames).astype(np.float32)


def setup(kind: str = "spca", T: int = 4, size: int = 16, seed: int = 0):
    """Video, operator and noise-free measurement."""
    video = moving_blob(T, size, size)
    operator = StreakOperator(make_mask(MaskConfig(kind, T, seed=seed), (size, size)).mask, T)
    return video, operator, operator.forward(video)
