"""Reconstruction of COSUP videos from one streak measurement.

Solvers take ``(y, operator)``; see :mod:`reconstruct.registry`. This package never
imports the renderer (mitsuba, drjit): it needs a measurement, a mask and a calibration.
"""

from . import interpolation  # noqa: F401  (registers its methods)
from .metrics import psnr_per_frame, ssim_per_frame, video_metrics
from .registry import METHODS, Reconstruction, get_method, reconstruct, register_method

__all__ = [
    "METHODS",
    "Reconstruction",
    "get_method",
    "psnr_per_frame",
    "reconstruct",
    "register_method",
    "ssim_per_frame",
    "video_metrics",
]
