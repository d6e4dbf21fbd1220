"""Mitsuba rendering of the COSUP bench: LED-lit DMD through the relay, per-time-step sensor images.

Import order matters: ``optics_sim`` configures libLLVM before drjit / mitsuba load.
"""

from .outputs import read_steps, write_steps
from .render import BenchRenderer, RenderConfig, RenderResult, apply_psf, render_measurement, render_steps

__all__ = [
    "BenchRenderer",
    "RenderConfig",
    "RenderResult",
    "apply_psf",
    "read_steps",
    "render_measurement",
    "render_steps",
    "write_steps",
]
