"""The COSUP relay as real optics: glasses, lens prescriptions, DMD, galvo, bench, tracer.

The configuration classes import only numpy; the Dr.Jit tracer (and what depends
on it) is loaded on first use, so building a configuration never starts Dr.Jit.
"""

from .bench import BenchConfig, build_layout
from .dmd import DMDConfig
from .galvo import GalvoConfig
from .glass import GLASSES, Glass, get_glass
from .lenses import CATALOGUE, IdealLens, Lens, Surface, get_lens

__all__ = ["CATALOGUE", "GLASSES", "BenchConfig", "DMDConfig", "GalvoConfig", "Glass",
           "IdealLens", "Lens", "RelayTracer", "Surface", "build_layout", "get_glass",
           "get_lens", "write_optics_report"]


def __getattr__(name):
    if name == "RelayTracer":
        from .tracer import RelayTracer

        return RelayTracer
    if name == "write_optics_report":
        from .report import write_optics_report

        return write_optics_report
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
