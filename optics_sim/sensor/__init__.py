"""The camera sensor: photons or photoelectrons per pixel -> raw digital numbers, and its analysis.

- :mod:`~optics_sim.sensor.model`: :class:`SensorConfig` (CMV4000 defaults, units in the
  names) and :class:`Sensor` (QE, shot noise, dark current, read noise, PRNU/DSNU, full
  well, gain, ADC, Bayer option);
- :mod:`~optics_sim.sensor.photon_transfer`: the EMVA 1288 photon-transfer analysis;
- :mod:`~optics_sim.sensor.raw`: raw frames as 16-bit PNG/TIFF and EXR with metadata.
"""

from .model import SENSOR_PRESETS, Sensor, SensorConfig, SensorFrame, as_generator, sensor_preset
from .raw import frame_metadata, to_raw16, write_frame_exr, write_raw16

__all__ = [
    "SENSOR_PRESETS",
    "Sensor",
    "SensorConfig",
    "SensorFrame",
    "as_generator",
    "frame_metadata",
    "sensor_preset",
    "to_raw16",
    "write_frame_exr",
    "write_raw16",
]
