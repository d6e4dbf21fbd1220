"""Raw files of a simulated frame: 16-bit PNG/TIFF of the DN, an EXR of the intermediate images, metadata."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from physics._validate import ParameterError, check_choice, check_int

from .. import io
from ..config import config_hash, to_dict
from .model import SensorConfig, SensorFrame

UNITS = {
    "signal_e": "expected photoelectrons per pixel per exposure (after QE and PRNU)",
    "electrons": "electrons per pixel (photo + dark, with shot noise, clipped at full well)",
    "dn": "digital numbers at adc_bits, right-aligned, offset included",
    "exposure_s": "seconds",
}


def to_raw16(dn, adc_bits: int, *, left_aligned: bool = False) -> np.ndarray:
    """Return DN as a uint16 RAW16 image.

    Parameters
    ----------
    dn : (H, W) integer array_like
        DN at ``adc_bits``.
    adc_bits : int
        Bit depth of ``dn``.
    left_aligned : bool
        False (default) stores the DN values unchanged (right-aligned, so the file
        values are the DN of the model and of the EMVA analysis); True shifts them
        into the most significant bits (``DN << (16 - adc_bits)``), as cameras that
        left-align their 16-bit output do.
    """
    adc_bits = check_int("adc_bits", adc_bits, low=8, high=16)
    dn = np.asarray(dn)
    if dn.size and (dn.min() < 0 or dn.max() > 2**adc_bits - 1):
        raise ParameterError("dn", dn, f"DN must lie in [0, {2**adc_bits - 1}] for adc_bits={adc_bits}")
    shift = 16 - adc_bits if left_aligned else 0
    return (dn.astype(np.uint16) << shift).astype(np.uint16)


def write_raw16(path: str | Path, frame: SensorFrame, config: SensorConfig, *, left_aligned: bool = False) -> Path:
    """Write the raw frame as 16-bit PNG or TIFF (by suffix); see :func:`to_raw16`."""
    import imageio.v3 as iio

    path = Path(path)
    suffix = check_choice("path suffix", path.suffix.lower(), (".png", ".tif", ".tiff"))
    raw = to_raw16(frame.dn, config.adc_bits, left_aligned=left_aligned)
    if suffix == ".png":
        return io.write_png(path, raw)
    with io.atomic_path(path) as tmp:
        iio.imwrite(tmp, raw, extension=".tiff")
    return path


def frame_metadata(frame: SensorFrame, config: SensorConfig) -> dict:
    """Return the metadata stored with a frame: all parameters, seeds, units, derived gains."""
    return {
        "sensor_config": to_dict(config),
        "sensor_config_hash": config_hash(config),
        "exposure_s": frame.exposure_s,
        "origin_px": list(frame.origin_px),
        "noise_seed": frame.noise_seed if frame.noise_seed is not None else "generator supplied by caller",
        "fixed_pattern_seed": config.seed,
        "system_gain_dn_per_e": config.system_gain_dn_per_e,
        "dn_max": config.dn_max,
        "units": UNITS,
    }


def write_frame_exr(
    path: str | Path, frame: SensorFrame, config: SensorConfig, extra: dict | None = None
) -> tuple[Path, Path]:
    """Write a frame to EXR (channels ``electrons``, ``dn``, ``signal_e``) and a JSON beside it.

    The EXR header and the JSON (same name, ``.json``) hold :func:`frame_metadata`
    plus ``extra``. Returns the two paths.
    """
    path = Path(path)
    meta = frame_metadata(frame, config) | dict(extra or {})
    channels = {
        "electrons": frame.electrons,
        "dn": frame.dn.astype(np.float32),
        "signal_e": frame.signal_e,
    }
    io.write_exr(path, channels, meta)
    return path, io.write_json(path.with_suffix(".json"), meta)
