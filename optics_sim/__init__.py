"""COSUP bench simulation: coded apertures, relay optics, Mitsuba rendering, sensor.

Units used everywhere in this package: lengths in millimetres, wavelengths in
nanometres, times in seconds, angles in radians unless a name says ``_deg``.
Videos are ``(T, H, W)`` arrays (frame, row, column); the galvo shears along
columns (the last axis).
"""

from ._llvm import configure_libllvm as _configure_libllvm

_configure_libllvm()

__version__ = "0.1.0"
