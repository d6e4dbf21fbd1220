"""Reconstruction of COSUP videos from one streak measurement.

Solvers take ``(y, operator)`` with the operator a :class:`physics.ForwardOperator`;
see :mod:`reconstruct.registry`. This package imports ``physics`` only: never the
simulator (``optics_sim``), the renderer (mitsuba, drjit) or the scenes.

Methods: ``nni``, ``linear``, ``cubic`` (per-frame interpolation of the expanded
samples), ``motion`` (motion-compensated interpolation), ``gaptv``, ``inr-paper``,
``inr`` (the fast space-time INR), ``inr-physics`` (fitted through the forward model);
see ``docs/reconstruction.md``. Each is imported on first use.
"""

from .registry import (
    METHODS,
    Reconstruction,
    check_options,
    get_method,
    method_names,
    method_options,
    reconstruct,
    register_method,
)

_METRICS = ("psnr_per_frame", "ssim_per_frame", "still_metrics", "video_metrics")


def __getattr__(name: str):
    # The metrics load scikit-image and scipy.stats (a second): only when one is used.
    if name in _METRICS:
        from . import metrics

        value = getattr(metrics, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "METHODS",
    "Reconstruction",
    "check_options",
    "get_method",
    "method_names",
    "method_options",
    "psnr_per_frame",
    "reconstruct",
    "register_method",
    "ssim_per_frame",
    "still_metrics",
    "video_metrics",
]
