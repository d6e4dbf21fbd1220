"""The bench model: settings and what they derive, the loaded camera, its calibration, one shot.

- :mod:`~optics_sim.bench.setup`: :class:`BenchSetup`, :class:`CameraConfig`, the
  derived settings (:func:`effective_setup`) and the design geometry;
- :mod:`~optics_sim.bench.camera`: :class:`BenchCamera` (render engine, PSF, sensor, timeline);
- :mod:`~optics_sim.bench.calibration`: the lab calibration (dot grids, flat field) and
  its files;
- :mod:`~optics_sim.bench.psf_fit`: the optics' point spread across the field, measured
  from the calibration's dots;
- :mod:`~optics_sim.bench.shot`: :func:`take_shot` -> :class:`BenchShot`.
"""

from .calibration import Calibration, calibrate, calibration_for, load_calibration, save_calibration
from .camera import BenchCamera
from .setup import QUALITIES, BenchSetup, CameraConfig, effective_setup, nominal_geometry
from .shot import BenchShot, take_shot

__all__ = [
    "QUALITIES",
    "BenchCamera",
    "BenchSetup",
    "BenchShot",
    "Calibration",
    "CameraConfig",
    "calibrate",
    "calibration_for",
    "effective_setup",
    "load_calibration",
    "nominal_geometry",
    "save_calibration",
    "take_shot",
]
