"""Reconstruction of COSUP videos from one streak measurement.

Solvers take ``(y, operator)``; see :mod:`reconstruct.registry`. This package never
imports the renderer (mitsuba, drjit): it needs a measurement, a mask and a calibration.

Methods: ``nni``, ``linear``, ``cubic`` (per-frame interpolation of the expanded
samples), ``motion`` (motion-compensated interpolation), ``gaptv``, ``inr-paper``,
``inr`` (the fast space-time INR), ``inr-physics`` (fitted through the forward model);
see ``docs/reconstruction.md``.
"""

from . import gaptv, inr_fast, inr_paper, inr_physics, interpolation, motion  # noqa: F401  (register methods)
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
