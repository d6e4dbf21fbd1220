"""One bench shot: render -> signal level -> sensor -> dark correction -> calibration -> operator.

One shot of the paper's camera: the DMD shows frame k of the animation (times the
coded aperture) during ``[k, k + 1)`` frame periods, the galvo sweeps continuously, the
relay optics (real doublets, dispersive glass, diffraction) image the DMD onto the
sensor, and the sensor model turns the radiant exposure into a raw frame. A lab
calibration, simulated through the same renderer, maps the frame back to the DMD grid
so that every reconstruction method sees ``(y, operator)`` as with the ideal model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from physics.sensor_grid import SensorGridOperator

from ..radiometry import signal_scale
from ..render.engine import RenderResult
from ..sensor import SensorFrame
from .calibration import Calibration, calibration_for
from .camera import BenchCamera
from .setup import BenchSetup, effective_setup


@dataclass(frozen=True)
class BenchShot:
    """A bench shot and what it was made of.

    Attributes
    ----------
    measurement : (rows, cols) float32 ndarray
        The raw frame in scene units: dark- and offset-corrected, divided by the
        calibrated throughput and the shot's LED scale (and white-balanced on a Bayer
        sensor, :meth:`Calibration.to_scene_units`).
    operator : SensorGridOperator
        The calibrated forward model that explains ``measurement``.
    frame : SensorFrame
        The raw camera frame (DN) and its intermediate images.
    render : RenderResult
        The per-time-step irradiance images.
    calibration : Calibration
    setup : BenchSetup
        The effective setup (every derived setting filled in).
    led_scale : float
        Factor on the LED's configured radiometry that gave ``camera.signal_e``.
    seconds : dict
        Wall time of each stage (``bench_load``, ``render``, ``sensor``, ``calibration``,
        ``operator``).
    """

    measurement: np.ndarray
    operator: SensorGridOperator
    frame: SensorFrame
    render: RenderResult
    calibration: Calibration
    setup: BenchSetup
    led_scale: float
    seconds: dict


def take_shot(setup: BenchSetup, video: np.ndarray, mask: np.ndarray, *, seed: int, log=print) -> BenchShot:
    """Take one bench shot of ``video`` (T, H, W) through ``mask`` (H, W) and calibrate.

    Parameters
    ----------
    setup : BenchSetup
        The settings (derived ones are filled in by
        :func:`~optics_sim.bench.setup.effective_setup`).
    video : (T, H, W) ndarray
        Scene in [0, 1].
    mask : (H, W) ndarray
        Coded aperture in [0, 1].
    seed : int
        Seed of the sensor's temporal noise.
    log : callable
        Progress messages.

    Returns
    -------
    BenchShot
    """
    from tqdm import tqdm

    setup = effective_setup(setup, video.shape[1:], video.shape[0])
    seconds = {}
    tic = time.perf_counter()
    camera = BenchCamera(setup)
    seconds["bench_load"] = time.perf_counter() - tic

    tic = time.perf_counter()
    with tqdm(total=len(camera.timeline), desc="render", unit="step", disable=None, leave=False) as bar:
        result, mean_e = camera.render_shot(video, mask, progress=lambda done, total: bar.update(1))
    seconds["render"] = time.perf_counter() - tic
    led_scale = signal_scale(mean_e, setup.camera.signal_e) if setup.camera.signal_e > 0 else 1.0
    mean_e = mean_e * led_scale

    tic = time.perf_counter()
    exposure_s = setup.exposure.exposure_s
    frame = camera.sensor.expose_electrons(mean_e, exposure_s=exposure_s, rng=np.random.default_rng(seed))
    cfg = setup.sensor
    dark = camera.sensor.dark_rate_e_per_s(mean_e.shape, frame.origin_px) * exposure_s
    linear_e = (frame.dn.astype(np.float64) - cfg.offset_dn) / cfg.system_gain_dn_per_e - dark
    seconds["sensor"] = time.perf_counter() - tic

    tic = time.perf_counter()
    calibration = calibration_for(camera, log=log)
    seconds["calibration"] = time.perf_counter() - tic
    log(
        f"calibration: {calibration.magnification_px:.4f} sensor px per DMD px, shear "
        f"{calibration.geometry.shear_per_frame[1]:.4f} px/frame, residual {calibration.residual_px:.3f} px"
    )

    tic = time.perf_counter()
    operator = calibration.operator(mask, **setup.camera.operator_options)
    seconds["operator"] = time.perf_counter() - tic
    measurement = calibration.to_scene_units(linear_e, scale=led_scale)
    return BenchShot(measurement, operator, frame, result, calibration, setup, led_scale, seconds)
