"""The bench forward model: scene -> Mitsuba render of the bench -> camera frame -> calibrated operator.

One shot of the paper's camera: the DMD shows frame k of the animation (times the
coded aperture) during ``[k, k + 1)`` frame periods, the galvo sweeps continuously, the
relay optics (real doublets, dispersive glass, diffraction) image the DMD onto the
sensor, and the sensor model turns the radiant exposure into a raw frame. A lab
calibration, simulated through the same renderer, maps the frame back to the DMD grid
so that every reconstruction method sees ``(y, operator)`` as with the ideal model.

Derived settings (so that they cannot disagree with the scene): the DMD pattern region
is the scene size, the exposure spans the T frames of the mask, the galvo sweeps
``camera.shear_dmd_px_per_frame`` DMD pixels per frame during the exposure, and the
sensor ROI holds the whole streak plus a margin. The effective bench configuration is
saved with the outputs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from . import calibration as calibration_module
from ._validate import ParameterError, check_choice, check_int, check_positive
from .cache import artifact_cache
from .calibration import Calibration, calibrate, load_calibration, save_calibration
from .config import to_dict
from .exposure import ExposureConfig, build_timeline
from .optics.bench import BenchConfig, build_layout
from .optics.dmd import footprint_samples
from .render.render import RenderConfig
from .sensor import SensorConfig
from .sensor_grid import Geometry

QUALITIES = {
    # spp per time step (Mitsuba engine) or light-tracing rays per lit mirror; footprint
    # sub-samples per DMD pixel side and per frame in the operator (square spp counts:
    # the multijitter sampler rounds others up)
    "draft": {"spp": 9, "rays_per_mirror": 256, "supersample": 3, "time_samples": 3},
    "default": {"spp": 36, "rays_per_mirror": 1024, "supersample": 4, "time_samples": 4},
    "high": {"spp": 144, "rays_per_mirror": 4096, "supersample": 5, "time_samples": 6},
}


@dataclass(frozen=True)
class CameraConfig:
    """How a bench shot is taken and calibrated.

    Attributes
    ----------
    quality : {'draft', 'default', 'high'}
        Render samples per pixel (or light-tracing rays per mirror) and operator
        integration density (see ``QUALITIES``); ``'custom'`` keeps ``render.spp`` and
        ``render.rays_per_mirror``.
    shear_dmd_px_per_frame : float
        Galvo sweep per DMD frame, in DMD pixel images (1: the non-multiplexed design).
    signal_e : float
        Mean photoelectrons of the brightest 1 % of pixels; the LED power is scaled to
        give it. 0 uses the LED's configured radiometry as is.
    margin_px : int
        Sensor pixels kept around the streak in the ROI.
    calibration_file : str
        Reuse this calibration when its configuration hash matches; otherwise
        calibrate and write it there. Empty: calibrate every run.
    dot_spacing : int
        DMD pixels between calibration dots.
    """

    quality: Literal["draft", "default", "high", "custom"] = "default"
    shear_dmd_px_per_frame: float = 1.0
    signal_e: float = 6000.0
    margin_px: int = 6
    calibration_file: str = ""
    dot_spacing: int = 16

    def __post_init__(self):
        check_choice("camera.quality", self.quality, (*QUALITIES, "custom"))
        check_positive("camera.shear_dmd_px_per_frame", self.shear_dmd_px_per_frame)
        check_positive("camera.signal_e", self.signal_e, allow_zero=True)
        check_int("camera.margin_px", self.margin_px, low=0)
        check_int("camera.dot_spacing", self.dot_spacing, low=4)


@dataclass(frozen=True)
class BenchSetup:
    """Everything the bench model depends on (a ``RunConfig``'s bench-side fields)."""

    bench: BenchConfig = field(default_factory=BenchConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    exposure: ExposureConfig = field(default_factory=ExposureConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


def effective_setup(setup: BenchSetup, shape: tuple[int, int], T: int) -> BenchSetup:
    """Fill in the settings derived from the scene size and T (see the module docstring)."""
    H, W = shape
    bench, camera = setup.bench, setup.camera
    exposure = dataclasses.replace(setup.exposure, n_frames=T, substeps=1)
    render = setup.render
    if camera.quality != "custom":
        q = QUALITIES[camera.quality]
        render = dataclasses.replace(render, spp=q["spp"], rays_per_mirror=q["rays_per_mirror"])
    bench = dataclasses.replace(bench, dmd=dataclasses.replace(bench.dmd, rows=H, cols=W))
    layout = build_layout(dataclasses.replace(bench, roi_rows=bench.sensor_rows, roi_cols=bench.sensor_cols))
    scale = abs(layout.magnification) * bench.dmd.pitch_um / bench.sensor_pitch_um
    shear_mm = camera.shear_dmd_px_per_frame * abs(layout.magnification) * bench.dmd.pitch_mm
    speed = shear_mm / (2.0 * layout.f4_mm) / exposure.frame_period_s
    galvo = dataclasses.replace(bench.galvo, duration_s=exposure.exposure_s, span_rad=speed * exposure.exposure_s)
    diamond = 0.5 if bench.dmd.layout == "diamond" else 0.0
    rows = math.ceil(H * scale) + 2 * camera.margin_px
    streak = (W + diamond) * scale + (
        exposure.exposure_s / exposure.frame_period_s
    ) * camera.shear_dmd_px_per_frame * scale
    cols = math.ceil(streak) + 2 * camera.margin_px
    if rows > bench.sensor_rows or cols > bench.sensor_cols:
        raise ParameterError(
            "scene size",
            shape,
            f"its streak needs {rows} x {cols} sensor pixels, more than the "
            f"{bench.sensor_rows} x {bench.sensor_cols} chip",
        )
    bench = dataclasses.replace(bench, galvo=galvo, roi_rows=rows, roi_cols=cols)
    return dataclasses.replace(setup, bench=bench, exposure=exposure, render=render)


def nominal_geometry(setup: BenchSetup) -> Geometry:
    """Design (paraxial) geometry of an effective setup, in sensor pixels; the calibration refines it."""
    bench, exposure = setup.bench, setup.exposure
    layout = build_layout(bench)
    H, W = bench.dmd.rows, bench.dmd.cols
    s = layout.magnification * bench.dmd.pitch_um / bench.sensor_pitch_um
    p = bench.pitch_mm
    du, dv = bench.roi_offset_mm
    span_px = 2.0 * layout.f4_mm * bench.galvo.span_rad / p
    shear = 2.0 * layout.f4_mm * bench.galvo.speed_rad_per_s * exposure.frame_period_s / p
    t0_frames = exposure.exposure_start_s / exposure.frame_period_s
    offset_i = (bench.roi_rows - 1) / 2 - s * (H - 1) / 2 + dv / p
    offset_j = (bench.roi_cols - 1) / 2 - s * (W - 1) / 2 - span_px / 2 - shear * t0_frames - du / p
    return Geometry(
        matrix=((s, 0.0), (0.0, s)),
        offset=(offset_i, offset_j),
        shear_per_frame=(0.0, shear),
        footprint=(math.sqrt(bench.dmd.fill_factor),) * 2,
        diamond=bench.dmd.layout == "diamond",
    )


class BenchCamera:
    """The loaded bench: renders shots and calibration captures, exposes the sensor.

    Parameters
    ----------
    setup : BenchSetup
        An effective setup (:func:`effective_setup`).
    """

    def __init__(self, setup: BenchSetup):
        from .radiometry import wavelength_sampler
        from .render.render import BenchRenderer, diffraction_psf
        from .sensor import Sensor

        self.setup = setup
        self.sensor = Sensor(setup.sensor)
        sensor_cfg = setup.sensor
        if sensor_cfg.qe_curve:

            def qe(wl):
                return self.sensor.quantum_efficiency(wl)[0]

            flat_qe = 1.0
        else:
            qe, flat_qe = None, float(self.sensor.quantum_efficiency()[0, 0])
        self.renderer = BenchRenderer(setup.bench, setup.render, qe=qe)
        sampler = wavelength_sampler(setup.render.led, qe)
        # Radiant exposure (J/mm^2) -> expected photoelectrons per pixel.
        self.electrons_per_j_mm2 = setup.bench.pitch_mm**2 * sampler.electrons_per_joule * flat_qe
        self.psf = diffraction_psf(setup.bench, self.renderer.wavelength_mean_nm) if setup.render.diffraction else None
        self.scale = 1.0
        self.timeline = build_timeline(setup.exposure)

    def exposure_image(self, pattern: np.ndarray, t_start_s: float, t_end_s: float, *, seed: int = 0) -> np.ndarray:
        """Expected photoelectrons (rows, cols) while ``pattern`` is shown during ``[t_start_s, t_end_s]``."""
        from .render.render import apply_psf

        image = self.renderer.render(pattern, t_start_s, t_end_s, seed=seed)
        if self.psf is not None:
            image = apply_psf(image[None], self.psf)[0]
        return image * (t_end_s - t_start_s) * self.electrons_per_j_mm2 * self.scale

    def render_shot(self, video: np.ndarray, mask: np.ndarray, *, progress=None):
        """Render the per-step images of one shot; returns the RenderResult and the mean photoelectrons."""
        from .render.render import render_steps

        result = render_steps(self.renderer, video * mask[None], self.timeline, psf=self.psf, progress=progress)
        # Monte Carlo and PSF ringing can leave tiny negative values; light is never negative.
        return result, np.clip(result.exposure_j_per_mm2, 0.0, None) * self.electrons_per_j_mm2


def calibration_key(setup: BenchSetup) -> str:
    """Hash of what a calibration depends on: the optics, rendering and timing, not noise seeds or the scene.

    The sensor enters only through its QE (the wavelength sampling); its noise and its
    fixed-pattern seed do not change the noise-free calibration captures. The version of
    the calibration method enters too (:data:`optics_sim.calibration.METHOD_VERSION`).
    """
    sensor = setup.sensor
    key = {
        "method_version": calibration_module.METHOD_VERSION,
        "bench": to_dict(setup.bench),
        "render": to_dict(dataclasses.replace(setup.render, seed=0)),
        "exposure": to_dict(setup.exposure),
        "qe": [sensor.qe, list(sensor.qe_curve_nm), [list(r) for r in sensor.qe_curve], sensor.cfa],
        "camera": [setup.camera.shear_dmd_px_per_frame, setup.camera.dot_spacing],
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]


def calibrate_camera(camera: BenchCamera, T: int, setup_hash: str) -> Calibration:
    """Simulated lab calibration through the same renderer (noise-free captures)."""
    ex = camera.setup.exposure
    step = [0]

    def capture(pattern, t0, t1):
        step[0] += 1
        # In the LED's configured radiometry, not a shot's signal-level scale: one
        # calibration then serves every shot of this configuration, whatever its scene.
        return camera.exposure_image(pattern, t0, t1, seed=7_000_001 + step[0]) / camera.scale

    return calibrate(
        capture,
        dmd_shape=(camera.setup.bench.dmd.rows, camera.setup.bench.dmd.cols),
        T=T,
        sensor_shape=(camera.setup.bench.roi_rows, camera.setup.bench.roi_cols),
        frame_period_s=ex.frame_period_s,
        t0_s=0.0,
        nominal=nominal_geometry(camera.setup),
        fill_factor=math.sqrt(camera.setup.bench.dmd.fill_factor),
        config_hash=setup_hash,
        # Small DMD regions still get a 4 x 4 grid of dots.
        dot_spacing=min(
            camera.setup.camera.dot_spacing, max(4, min(camera.setup.bench.dmd.rows, camera.setup.bench.dmd.cols) // 4)
        ),
        footprint_samples=footprint_samples(camera.setup.bench.dmd),
    )


def simulate_bench(setup: BenchSetup, video: np.ndarray, mask: np.ndarray, *, seed: int, log=print) -> dict:
    """Take one bench shot of ``video`` (T, H, W) through ``mask`` (H, W) and calibrate.

    Returns
    -------
    dict
        ``measurement`` (rows, cols) float32 in scene units (dark- and offset-corrected,
        divided by the calibrated throughput); ``operator`` (the calibrated
        :class:`~optics_sim.sensor_grid.SensorGridOperator`); ``frame`` (the raw
        :class:`~optics_sim.sensor.SensorFrame`); ``render`` (the RenderResult);
        ``calibration``; ``setup`` (the effective setup); ``seconds`` per stage.
    """
    T = video.shape[0]
    setup = effective_setup(setup, video.shape[1:], T)
    seconds = {}
    tic = time.perf_counter()
    camera = BenchCamera(setup)
    seconds["bench_load"] = time.perf_counter() - tic

    from tqdm import tqdm

    tic = time.perf_counter()
    with tqdm(total=len(camera.timeline), desc="render", unit="step", disable=None, leave=False) as bar:
        result, mean_e = camera.render_shot(video, mask, progress=lambda done, total: bar.update(1))
    seconds["render"] = time.perf_counter() - tic
    if setup.camera.signal_e > 0:
        from .radiometry import signal_scale

        camera.scale = signal_scale(mean_e, setup.camera.signal_e)
    mean_e = mean_e * camera.scale

    tic = time.perf_counter()
    exposure_s = setup.exposure.exposure_s
    frame = camera.sensor.expose_electrons(mean_e, exposure_s=exposure_s, rng=np.random.default_rng(seed))
    cfg = setup.sensor
    dark = camera.sensor.dark_rate_e_per_s(mean_e.shape, frame.origin_px) * exposure_s
    linear_e = (frame.dn.astype(np.float64) - cfg.offset_dn) / cfg.system_gain_dn_per_e - dark
    seconds["sensor"] = time.perf_counter() - tic

    tic = time.perf_counter()
    key = calibration_key(setup)
    path = Path(setup.camera.calibration_file) if setup.camera.calibration_file else None
    calibration = None
    if path is not None and path.is_file():
        try:
            calibration = load_calibration(path, expected_hash=key)
            log(f"calibration reused from {path}")
        except ParameterError as err:
            log(f"calibration file not reused: {err}")
    if calibration is None:
        calibration = artifact_cache(key, lambda: calibrate_camera(camera, T, key), name="calibration")
        if path is not None:
            save_calibration(path, calibration)
    seconds["calibration"] = time.perf_counter() - tic
    log(
        f"calibration: {calibration.magnification_px:.4f} sensor px per DMD px, shear "
        f"{calibration.geometry.shear_per_frame[1]:.4f} px/frame, residual {calibration.residual_px:.3f} px"
    )

    tic = time.perf_counter()
    q = QUALITIES.get(setup.camera.quality, QUALITIES["default"])
    operator = calibration.operator(mask, supersample=q["supersample"], time_samples=q["time_samples"])
    seconds["operator"] = time.perf_counter() - tic
    measurement = (linear_e / (calibration.throughput * camera.scale)).astype(np.float32)
    return {
        "measurement": measurement,
        "operator": operator,
        "frame": frame,
        "render": result,
        "calibration": calibration,
        "setup": setup,
        "seconds": seconds,
    }
