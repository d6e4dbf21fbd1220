"""From a lab's files to a video: the lab folder, calibration from its captures, raw shots as measurements.

- :mod:`~optics_sim.lab.manifest`: ``lab.toml``, the description of a lab folder;
- :mod:`~optics_sim.lab.files`: raw frames as DN (16-bit PNG/TIFF, stacks, 12-bit data in
  16-bit containers), DMD patterns, a mask's identity;
- :mod:`~optics_sim.lab.calibrate`: :func:`calibrate_lab` and :func:`lab_measurement`;
- :mod:`~optics_sim.lab.report`: the calibration's summary and report figure arrays;
- :mod:`~optics_sim.lab.export`: a simulated shot written as a lab folder.
"""

from .calibrate import calibrate_lab, lab_measurement
from .manifest import LabManifest, read_manifest

__all__ = ["LabManifest", "calibrate_lab", "lab_measurement", "read_manifest"]
