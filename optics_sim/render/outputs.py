"""EXR files of a render: one per time step, their radiant exposure, and an index.

Every EXR holds one float32 channel ``Y`` and header attributes that make it
self-describing: quantity and unit, wavelength band, pixel pitch, time window,
galvo angles, the engine's samples per step and the configuration hash.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import read_exr, write_exr, write_json
from .engine import RenderResult

STEP_NAME = "step_{:04d}.exr"
EXPOSURE_NAME = "exposure.exr"
INDEX_NAME = "steps.json"


def _common_header(result: RenderResult) -> dict:
    lo, hi = result.wavelength_band_nm
    return {
        "wavelength_min_nm": float(lo),
        "wavelength_max_nm": float(hi),
        "wavelength_mean_nm": float(result.wavelength_mean_nm),
        "pixel_pitch_um": float(result.pixel_pitch_um),
        **{key: int(value) for key, value in result.sampling.items()},
        "config_hash": result.config_hash,
    }


def step_header(result: RenderResult, step: int) -> dict:
    """Header attributes of time step ``step``."""
    return {
        **_common_header(result),
        "quantity": "sensor-plane irradiance averaged over the step",
        "unit": "W/mm^2",
        "step": int(step),
        "frame": int(result.frame[step]),
        "t_start_s": float(result.t_start_s[step]),
        "t_end_s": float(result.t_end_s[step]),
        "galvo_angle_start_rad": float(result.galvo_angle_rad[step, 0]),
        "galvo_angle_end_rad": float(result.galvo_angle_rad[step, 1]),
    }


def write_steps(out_dir: str | Path, result: RenderResult, *, extra_header: dict | None = None) -> list[Path]:
    """Write the per-step images, their radiant exposure and a JSON index.

    Parameters
    ----------
    out_dir : path
        Output folder (created if needed).
    result : RenderResult
        From :func:`optics_sim.render.engine.render_steps`.
    extra_header : dict, optional
        More attributes for every file (e.g. the scene name).

    Returns
    -------
    list of Path
        ``step_0000.exr`` ... (one per step), ``exposure.exr`` (sum of steps x
        duration, J/mm^2) and ``steps.json`` (the step headers).
    """
    out = Path(out_dir)
    extra = dict(extra_header or {})
    paths, index = [], []
    for s in range(result.images.shape[0]):
        header = {**step_header(result, s), **extra}
        paths.append(write_exr(out / STEP_NAME.format(s), {"Y": result.images[s]}, header))
        index.append({**header, "file": paths[-1].name})
    header = {
        **_common_header(result), **extra,
        "quantity": "radiant exposure, sum over steps of irradiance x step duration",
        "unit": "J/mm^2",
        "steps": int(result.images.shape[0]),
        "t_start_s": float(result.t_start_s.min()),
        "t_end_s": float(result.t_end_s.max()),
    }
    paths.append(write_exr(out / EXPOSURE_NAME, {"Y": result.exposure_j_per_mm2}, header))
    paths.append(write_json(out / INDEX_NAME, {"exposure": {**header, "file": EXPOSURE_NAME}, "steps": index}))
    return paths


def read_steps(out_dir: str | Path) -> tuple[np.ndarray, list[dict]]:
    """Read back the per-step images written by :func:`write_steps`.

    Returns
    -------
    images : (S, rows, cols) float32 ndarray
    headers : list of dict
        The EXR header of each step.
    """
    import json

    out = Path(out_dir)
    index_path = out / INDEX_NAME
    if not index_path.is_file():
        raise FileNotFoundError(f"{str(index_path)!r} does not exist: not a folder written by write_steps")
    index = json.loads(index_path.read_text())
    images, headers = [], []
    for entry in index["steps"]:
        channels, header = read_exr(out / entry["file"])
        images.append(channels["Y"])
        headers.append(header)
    return np.stack(images), headers
