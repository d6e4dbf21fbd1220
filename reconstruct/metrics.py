"""Image-quality metrics over videos, from scikit-image, with the data range stated."""

from __future__ import annotations

import numpy as np
from skimage.metrics import structural_similarity

from physics._validate import ParameterError, check_positive

SSIM_SIGMA = 1.5
SSIM_MIN_SIDE = 2 * int(3.5 * SSIM_SIGMA + 0.5) + 1
"""Frames need at least this many pixels per side: the Gaussian window of SSIM (11 for sigma 1.5)."""


def _pair(truth, estimate):
    truth = np.asarray(truth, dtype=np.float64)
    estimate = np.asarray(estimate, dtype=np.float64)
    if truth.shape != estimate.shape or truth.ndim != 3:
        raise ParameterError("estimate", estimate, f"a (T, H, W) video of the truth's shape {truth.shape}")
    for name, video in (("truth", truth), ("estimate", estimate)):
        if not np.isfinite(video).all():
            raise ParameterError(name, video, "finite values (it holds NaN or Inf)")
    return truth, estimate


def psnr_per_frame(truth, estimate, *, data_range: float = 1.0) -> np.ndarray:
    """PSNR in dB (at most :data:`PSNR_CAP_DB`) of each frame of ``(T, H, W)`` videos spanning ``data_range``."""
    return _psnr(*_pair(truth, estimate), data_range)


def ssim_per_frame(truth, estimate, *, data_range: float = 1.0) -> np.ndarray:
    """SSIM (Gaussian-weighted, sigma 1.5, as Wang et al.) of each frame (frames of at least 11 x 11 pixels)."""
    return _ssim(*_pair(truth, estimate), data_range)


PSNR_CAP_DB = 100.0
"""A frame's PSNR where it is exact (or within 1e-10 of the range squared): finite, so that
the mean over frames stays a number and ``metrics.json`` strict JSON (one exact frame made
the mean ``inf``)."""


def _psnr(truth: np.ndarray, estimate: np.ndarray, data_range: float) -> np.ndarray:
    mse = np.mean((truth - estimate) ** 2, axis=(1, 2))
    floor = data_range**2 * 10 ** (-PSNR_CAP_DB / 10)
    return 10 * np.log10(data_range**2 / np.maximum(mse, floor))


def _ssim(truth: np.ndarray, estimate: np.ndarray, data_range: float) -> np.ndarray:
    if min(truth.shape[1:]) < SSIM_MIN_SIDE:
        raise ParameterError("truth", truth, f"frames of at least {SSIM_MIN_SIDE} x {SSIM_MIN_SIDE} pixels "
                             "(the Gaussian window of SSIM)")
    return np.array(
        [
            structural_similarity(
                t, e, data_range=data_range, gaussian_weights=True, sigma=SSIM_SIGMA, use_sample_covariance=False
            )
            for t, e in zip(truth, estimate, strict=True)
        ]
    )


def video_metrics(truth, estimate, *, data_range: float = 1.0) -> dict:
    """Mean and per-frame PSNR (dB, at most :data:`PSNR_CAP_DB`) and SSIM of ``(T, H, W)`` videos.

    The truth must lie in [0, ``data_range``] (a 0-255 truth needs ``data_range=255``); the
    estimate is clipped to that range first. ``psnr_db`` is the mean of the frames' PSNR (the
    CACTI benchmarks' and the paper's figure); ``psnr_video_db`` is the PSNR of the whole
    video's mean squared error, which a few frames reproduced almost exactly (blank ones)
    cannot dominate: with 5 blank frames of 16, cubic interpolation read 49.41 dB per frame
    and 27.88 over the video, GAP-TV 33.84 and 27.20.
    """
    data_range = check_positive("data_range", data_range)
    truth, estimate = _pair(truth, estimate)
    low, high = float(truth.min()), float(truth.max())
    slack = 1e-6 * data_range
    if low < -slack or high > data_range + slack:
        raise ParameterError("truth", f"values in [{low:.4g}, {high:.4g}]",
                             f"values in [0, data_range = {data_range:g}]: pass the truth's own data_range")
    estimate = np.clip(estimate, 0.0, data_range)
    psnr, ssim = _psnr(truth, estimate, data_range), _ssim(truth, estimate, data_range)
    video = _psnr(truth.reshape(1, -1, truth.shape[-1]), estimate.reshape(1, -1, truth.shape[-1]), data_range)[0]
    return {
        "psnr_db": float(psnr.mean()),
        "psnr_video_db": float(video),
        "ssim": float(ssim.mean()),
        "psnr_per_frame": [float(v) for v in psnr],
        "ssim_per_frame": [float(v) for v in ssim],
        "data_range": float(data_range),
    }


def still_metrics(truth, *, data_range: float = 1.0) -> dict:
    """PSNR (dB) and SSIM of a still photograph of the scene: its time mean in every frame.

    What an ordinary camera's single exposure gives, and what a reconstruction must beat to
    have resolved any motion at all: where it scores below, the shot's setting (a sweep too
    short to part the frames, a scene too small for the blur) leaves nothing to reconstruct.
    """
    truth = np.asarray(truth, dtype=np.float64)
    m = video_metrics(truth, np.broadcast_to(truth.mean(axis=0), truth.shape), data_range=data_range)
    return {"psnr_db": m["psnr_db"], "ssim": m["ssim"]}
