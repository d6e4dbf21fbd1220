"""Rendering of the COSUP bench: the LED-lit DMD through the relay, per-time-step sensor images.

- :mod:`~optics_sim.render.config`: :class:`RenderConfig` and the engine names;
- :mod:`~optics_sim.render.engine`: the engine protocol, :func:`make_engine`,
  :func:`render_steps`, :class:`RenderResult`, the PSF convolution;
- :mod:`~optics_sim.render.mitsuba_engine`, :mod:`~optics_sim.render.light_trace`: the engines
  (the Mitsuba scene forwards or backwards; the light tracer without it);
- :mod:`~optics_sim.render.mirror_sampling`: rays on the lit mirrors, shared by the forward engines;
- :mod:`~optics_sim.render.scene`, :mod:`~optics_sim.render.plugins`: the Mitsuba scene
  dictionary and its plugins (registered in one place);
- :mod:`~optics_sim.render.outputs`: EXR files of the steps.

Import order matters: ``optics_sim`` configures libLLVM before drjit / mitsuba load.
"""

from .config import RenderConfig
from .engine import RenderResult, make_engine, render_steps
from .outputs import read_steps, write_steps

__all__ = [
    "RenderConfig",
    "RenderResult",
    "make_engine",
    "read_steps",
    "render_steps",
    "write_steps",
]
