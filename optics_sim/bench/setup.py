"""What a bench shot depends on, and the settings it derives from the scene and the camera.

A :class:`BenchSetup` holds the user's settings: the optics (``bench``), rendering,
exposure timing, the camera sensor and how the shot is taken (:class:`CameraConfig`).
Some settings follow from others, and :func:`effective_setup` computes them, so that
they cannot disagree:

- ``bench.dmd.rows``, ``bench.dmd.cols`` from the scene size (``scene.rows``, ``scene.cols``);
- ``exposure.n_frames`` from T (``mask.T``);
- ``bench.galvo.start_s`` and ``bench.galvo.duration_s`` from the exposure's start and
  duration (the sweep spans the exposure), ``bench.galvo.span_rad`` from
  ``camera.shear_dmd_px_per_frame`` over the exposure, with the traced magnification and
  image motion per radian (not the paraxial ones);
- ``bench.sensor_pitch_um``, ``bench.sensor_rows``, ``bench.sensor_cols`` from
  ``sensor.pitch_um``, ``sensor.array_rows_px``, ``sensor.array_cols_px``;
- ``bench.roi_rows``, ``bench.roi_cols`` from the streak on the sensor plus ``camera.margin_px``;
- ``exposure.substeps = "auto"`` from the shear per frame in sensor pixels
  (:func:`optics_sim.exposure.substeps_for_shear`);
- ``render.spp``, ``render.rays_per_mirror``, ``camera.max_render_passes`` from
  ``camera.quality`` (unless set).

A derived setting left unset (None) is filled in; one that is set must agree with what
it derives from (a :class:`~physics.ParameterError` names both), except the render
budgets, which override the quality. The effective setup is saved with every bench
run (``bench_effective.toml``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from dataclasses import dataclass, field
from typing import Literal

from physics._validate import ParameterError, check_choice, check_int, check_positive, check_range
from physics.sensor_grid import Geometry

from ..exposure import ExposureConfig, substeps_for_shear
from ..optics.bench import BenchConfig, build_layout
from ..optics.galvo import GalvoConfig
from ..render.config import RenderConfig, texel_rows_per_period
from ..sensor import SensorConfig
from ..sensor.model import CFA_QE_NM, CFA_QE_TOLERANCE_NM

QUALITIES = {
    # spp per time step (Mitsuba engine) or light-tracing rays per lit mirror; footprint
    # sub-samples per DMD pixel side and per frame in the operator (square spp counts:
    # the multijitter sampler rounds others up); the most render passes a shot may take to
    # bring the render's Monte-Carlo noise under the shot noise (camera.render_noise)
    "draft": {"spp": 9, "rays_per_mirror": 256, "supersample": 3, "time_samples": 3, "max_render_passes": 1},
    "default": {"spp": 36, "rays_per_mirror": 1024, "supersample": 4, "time_samples": 4, "max_render_passes": 32},
    "high": {"spp": 144, "rays_per_mirror": 4096, "supersample": 5, "time_samples": 6, "max_render_passes": 128},
}


@dataclass(frozen=True)
class CameraConfig:
    """How a bench shot is taken and calibrated.

    Attributes
    ----------
    quality : {'draft', 'default', 'high'}
        Render samples per pixel (or light-tracing rays per mirror), unless
        ``render.spp`` (``render.rays_per_mirror``) is set, the most render passes
        (``max_render_passes``) and the operator's integration density (see ``QUALITIES``).
    shear_dmd_px_per_frame : float
        Galvo sweep per DMD frame, in DMD pixel images (1: the non-multiplexed design).
    signal_e : float
        Mean photoelectrons of the brightest 1 % of pixels (chosen on the image smoothed
        over 2 px, :func:`optics_sim.radiometry.signal_scale`); the LED power is scaled to
        give it (at most 1e9; the full well saturates far below). 0 uses the LED's
        configured radiometry as is.
    margin_px : int
        Sensor pixels kept around the streak in the ROI.
    calibration_file : str
        Reuse this calibration when its configuration hash matches; otherwise
        calibrate and write it there. Empty: calibrate every run.
    dot_spacing : int
        DMD pixels between calibration dots (doubled while the spots do not fit their
        windows, :class:`~optics_sim.bench.calibration.DotsTooClose`).
    render_noise : {'match', 'add'}
        How the render's Monte-Carlo noise and the sensor's shot noise combine. A forward
        render of ``n`` rays per mirror is itself noisy, with a variance per pixel of
        about ``E / n_e`` electrons^2 for ``E`` expected electrons and ``n_e`` rays per
        electron (the rays' sum of squares, which the forward engines report).
        ``'match'``: the shot takes more render passes (up to ``max_render_passes``)
        until that variance is at most half the shot noise's
        (:data:`~optics_sim.bench.shot.RENDER_VARIANCE_TARGET`), and the sensor then
        draws only the shot noise the render has not already put in, so the frame's
        noise is the physical one (to its variance); where the passes do not reach it,
        the render's noise stands alone (above the physical). The operator's own error
        is then no longer small beside the noise: the shot measures it on a mask frame
        (:func:`~optics_sim.bench.shot.mask_frame_error`, a quarter of the passes) and
        the operator's expansion damps for it. ``'add'`` (the default,
        one pass): the full shot noise on top, which at the default signal level
        (6000 e-) and budget makes the photon noise several times the physical (the
        README's main job gives its measured factors); every shot
        reports its factor (``BenchShot.render_noise``, docs/sensor.md). The backward
        render reports no variance and always adds.
    max_render_passes : int or None
        Most render passes of ``'match'`` (None: set by ``quality``).
    field_psf : bool or None
        The operator blurs with the calibrated blur across the field: the kernels the
        calibration measured from its dots (``Geometry.psf_kernels``), or where no kernel
        predicted its held-out dots better, the Gaussian sigma per region
        (``psf_sigma_field_px``); instead of the median Gaussian (``psf_sigma_px``). None
        (the default): as the run's method asks (:func:`field_psf_for`): the kernels for
        :data:`FIELD_PSF_METHODS`, the median Gaussian for the others (and where no method
        is known). GAP-TV gains with them on every bench shot measured (714 x 574 +1.2 dB;
        256 x 256 +0.5 to +1.1 dB on the fan and three CACTI videos, SSIM -0.013 to +0.020;
        +0.2 to +2.6 dB on eight scenes nothing was tuned on);
        NNI and cubic gain PSNR too (+0.1 to +1.4 dB) but lose SSIM (0.02-0.05), as does
        the README's main job, and ``inr-physics`` gains 0.39 dB and loses 0.088 in SSIM on
        the fan (docs/benchmarks.md, "GAP-TV through the measured kernels").
    """

    quality: Literal["draft", "default", "high"] = "default"
    shear_dmd_px_per_frame: float = 1.0
    signal_e: float = 6000.0
    margin_px: int = 6
    calibration_file: str = ""
    dot_spacing: int = 16
    render_noise: Literal["match", "add"] = "add"
    max_render_passes: int | None = None
    field_psf: bool | None = None

    def __post_init__(self):
        check_choice("camera.quality", self.quality, tuple(QUALITIES))
        check_positive("camera.shear_dmd_px_per_frame", self.shear_dmd_px_per_frame)
        check_range("camera.signal_e", self.signal_e, 0.0, 1e9)
        check_int("camera.margin_px", self.margin_px, low=0)
        check_choice("camera.render_noise", self.render_noise, ("match", "add"))
        if self.max_render_passes is not None:
            check_int("camera.max_render_passes", self.max_render_passes, low=1, high=4096)
        check_int("camera.dot_spacing", self.dot_spacing, low=4)

    @property
    def operator_density(self) -> dict:
        """The sensor-grid operator's integration density at this quality: ``supersample`` and
        ``time_samples`` of :class:`~physics.SensorGridOperator`."""
        q = QUALITIES[self.quality]
        return {"supersample": q["supersample"], "time_samples": q["time_samples"]}

    @property
    def operator_options(self) -> dict:
        """Options of :meth:`~optics_sim.bench.calibration.Calibration.operator`: the
        :attr:`operator_density` and ``field_psf`` (None: the median Gaussian)."""
        return {**self.operator_density, "field_psf": bool(self.field_psf)}


FIELD_PSF_METHODS = frozenset({"gaptv"})
"""The methods whose operator blurs with the measured kernels unless ``camera.field_psf``
says otherwise (``CameraConfig.field_psf``)."""


def field_psf_for(field_psf: bool | None, method: str) -> bool:
    """``camera.field_psf`` for a run of ``method``: as set, or None: ``method`` in :data:`FIELD_PSF_METHODS`."""
    return method in FIELD_PSF_METHODS if field_psf is None else bool(field_psf)


@dataclass(frozen=True)
class BenchSetup:
    """Everything the bench model depends on (a ``RunConfig``'s bench-side fields)."""

    bench: BenchConfig = field(default_factory=BenchConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    exposure: ExposureConfig = field(default_factory=ExposureConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


def _derived(name: str, value, derived, source: str, *, rel: float = 0.0):
    """``derived`` if ``value`` is unset, else ``value`` when it agrees with it (to ``rel``)."""
    if value is None:
        return derived
    if value != derived and not (rel and math.isclose(value, derived, rel_tol=rel)):
        raise ParameterError(name, value, f"it follows from {source} ({derived!r}): leave it unset or make them agree")
    return value


def effective_setup(setup: BenchSetup, shape: tuple[int, int], T: int, *, validate_only: bool = False) -> BenchSetup:
    """Fill in the settings derived from the scene size, T and the camera (module docstring).

    Parameters
    ----------
    setup : BenchSetup
        The settings.
    shape : (H, W)
        Scene (DMD pattern region) size in DMD pixels.
    T : int
        Number of frames.
    validate_only : bool
        Check the settings without tracing: the galvo span then comes from the paraxial
        sweep (0.35 % off), unless ``bench.galvo.span_rad`` is set and must be checked.
        Each new optical configuration costs the tracer's compilation (0.4-1.6 s), which
        a study's validation of its points should not pay; never render such a setup.

    Returns
    -------
    BenchSetup
        With every derived setting set.

    Raises
    ------
    ParameterError
        A set derived value that disagrees with its source, naming both; a streak that
        does not fit on the sensor chip.
    """
    H, W = shape
    bench, camera, sensor = setup.bench, setup.camera, setup.sensor
    if setup.render.diffraction and setup.render.diffraction_psf == "wavefront" and any(bench.sensor_tilt_deg):
        # refused by the PSF grid inside the render's plugin, 16 s in and once as an internal error
        raise ParameterError("bench.sensor_tilt_deg", bench.sensor_tilt_deg, "(0, 0) with render.diffraction_psf = "
                             "'wavefront' (its PSFs assume a coaxial relay), or the 'airy' PSF")
    if setup.render.engine == "mitsuba":
        texel_rows_per_period(bench.dmd.native(), setup.render.texels_per_pitch)
    peak = setup.render.led.peak_nm
    if sensor.cfa != "none" and not sensor.qe_curve and abs(peak - CFA_QE_NM) > CFA_QE_TOLERANCE_NM:
        raise ParameterError("sensor.cfa_qe", sensor.cfa_qe, f"the channels' QE at the {CFA_QE_NM:g} nm LED it "
                             f"holds for; with render.led.peak_nm = {peak:g} give sensor.qe_curve (per channel)")
    exposure = dataclasses.replace(
        setup.exposure, n_frames=_derived("exposure.n_frames", setup.exposure.n_frames, T, "mask.T")
    )
    start, duration = exposure.exposure_start_s, exposure.exposure_s
    if start - duration > 0 or start + 2 * duration < exposure.animation_s:
        # the calibration captures the animation's first and last frames, on the sweep extended by
        # its duration either side (engine steps beyond it are refused): every point of a study failed
        name = "exposure.exposure_start_s" if start - duration > 0 else "exposure.exposure_end_s"
        raise ParameterError(name, (start, exposure.end_s),
                             f"an exposure the calibration can follow: a sweep that, extended by its duration "
                             f"either side, spans the animation [0, {exposure.animation_s:g}] s (start at most "
                             f"half the end, end at least half of the animation's end plus the start)")
    q = QUALITIES[camera.quality]
    render = dataclasses.replace(
        setup.render,
        spp=q["spp"] if setup.render.spp is None else setup.render.spp,
        rays_per_mirror=q["rays_per_mirror"] if setup.render.rays_per_mirror is None else setup.render.rays_per_mirror,
    )
    dmd = dataclasses.replace(
        bench.dmd,
        rows=_derived("bench.dmd.rows", bench.dmd.rows, H, "scene.rows"),
        cols=_derived("bench.dmd.cols", bench.dmd.cols, W, "scene.cols"),
    )
    bench = dataclasses.replace(
        bench,
        dmd=dmd,
        sensor_pitch_um=_derived("bench.sensor_pitch_um", bench.sensor_pitch_um, sensor.pitch_um, "sensor.pitch_um"),
        sensor_rows=_derived("bench.sensor_rows", bench.sensor_rows, sensor.array_rows_px, "sensor.array_rows_px"),
        sensor_cols=_derived("bench.sensor_cols", bench.sensor_cols, sensor.array_cols_px, "sensor.array_cols_px"),
    )
    layout = build_layout(bench)
    scale = abs(layout.magnification_px)
    if exposure.substeps == "auto":  # resolved here, so the saved effective setup holds the count used
        exposure = dataclasses.replace(exposure, substeps=substeps_for_shear(
            camera.shear_dmd_px_per_frame * scale, exposure.max_step_px))
    if validate_only and bench.galvo.span_rad is None:
        magnification, shift_mm_per_rad = abs(layout.magnification), layout.image_shift_mm_per_rad
    else:
        magnification, shift_mm_per_rad = _traced_sweep(bench)
    shear_mm = camera.shear_dmd_px_per_frame * magnification * bench.dmd.pitch_mm
    speed = shear_mm / shift_mm_per_rad / exposure.frame_period_s
    sweep = "camera.shear_dmd_px_per_frame and the exposure"
    galvo = dataclasses.replace(
        bench.galvo,
        duration_s=_derived("bench.galvo.duration_s", bench.galvo.duration_s, exposure.exposure_s,
                            "the exposure (exposure.exposure_start_s, exposure_end_s, mask.T)", rel=1e-9),
        start_s=_derived("bench.galvo.start_s", bench.galvo.start_s,
                         float(exposure.exposure_start_s) + bench.galvo.delay_s,
                         "exposure.exposure_start_s and bench.galvo.delay_s"),
        span_rad=_derived("bench.galvo.span_rad", bench.galvo.span_rad, speed * exposure.exposure_s, sweep, rel=1e-9),
    )
    delay, shift_px = bench.galvo.delay_s, bench.galvo.delay_s / exposure.frame_period_s * shear_mm / bench.pitch_mm
    if abs(delay) > 0.25 * exposure.exposure_s or abs(shift_px) > camera.margin_px:
        raise ParameterError("bench.galvo.delay_s", delay, f"at most a quarter of the exposure "
                             f"({0.25 * exposure.exposure_s:.4g} s) and a shift of the streak within camera.margin_px "
                             f"= {camera.margin_px} px (this one moves it {shift_px:.2f} px)")
    diamond = 0.5 if bench.dmd.native().layout == "diamond" else 0.0
    rows = math.ceil(H * scale * bench.dmd.row_spacing) + 2 * camera.margin_px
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
    streak_source = "the streak of the scene and camera.margin_px"
    bench = dataclasses.replace(
        bench,
        galvo=galvo,
        roi_rows=_derived("bench.roi_rows", bench.roi_rows, rows, streak_source),
        roi_cols=_derived("bench.roi_cols", bench.roi_cols, cols, streak_source),
    )
    build_layout(bench)  # the ROI checks of the complete bench
    if render.engine != "light_trace" and not render.emissive_dmd:
        from ..render.scene import led_placement

        led_placement(bench, render)  # the LED's clearance, before anything is rendered
    camera = dataclasses.replace(camera, max_render_passes=q["max_render_passes"] if camera.max_render_passes is None
                                 else camera.max_render_passes)
    return dataclasses.replace(setup, bench=bench, exposure=exposure, render=render, camera=camera)


def _traced_sweep(bench: BenchConfig) -> tuple[float, float]:
    """|Magnification| and image motion per radian of galvo drive (mm/rad), from spot centroids.

    Both from the centroids of traced spots (over the band; the magnification between the
    axis and a quarter of the half-width, where distortion adds under 0.02 %), as a
    calibration sees them. The paraxial values (2 f4 and the thin-lens magnification) are
    0.35 % and 0.16 % off, which made the sweep 0.994 DMD pixels per frame instead of 1
    (0.2 px of drift over 31 frames). Neither depends on the sensor grid, the region of
    interest or the galvo's drive, which are left out of the cache key: a new optical
    configuration costs 0.4-1.6 s (the tracer's kernels compile), a known one nothing.
    """
    optics = dataclasses.replace(
        bench, sensor_pitch_um=None, sensor_rows=None, sensor_cols=None, roi_rows=None, roi_cols=None,
        roi_offset_mm=(0.0, 0.0),
        galvo=GalvoConfig(mirror_diameter_mm=bench.galvo.mirror_diameter_mm, fold_deg=bench.galvo.fold_deg),
        dmd=dataclasses.replace(bench.dmd, bit_depth=0))
    magnification, shift = _traced_sweep_of(optics)
    if not (math.isfinite(magnification) and math.isfinite(shift) and magnification > 0 and shift > 0):
        # every traced ray was clipped: name what the user set, not the sweep derived from it
        raise ParameterError("bench", "a relay whose traced spots are empty", "lenses, stops and a galvo mirror "
                             f"(bench.galvo.mirror_diameter_mm = {bench.galvo.mirror_diameter_mm}) that pass the "
                             "DMD's light to the sensor")
    return magnification, shift


@functools.lru_cache(maxsize=64)
def _traced_sweep_of(optics: BenchConfig) -> tuple[float, float]:
    import numpy as np

    from ..optics import analysis
    from ..optics.tracer import RelayTracer

    band = list(np.linspace(*optics.band_nm, 5))
    x = 0.25 * optics.dmd.half_extent_mm[0]
    with warnings.catch_warnings():  # spots that hold no ray are NaN, which _traced_sweep names
        warnings.simplefilter("ignore", RuntimeWarning)
        tracer = RelayTracer(optics)
        u = [analysis.spot(tracer, (f, 0.0), wavelengths_nm=band).centroid_mm[0] for f in (0.0, x)]
        return abs(u[1] - u[0]) / x, abs(analysis.galvo_shear_mm_per_rad(tracer))


def nominal_geometry(setup: BenchSetup) -> Geometry:
    """Design (paraxial) geometry of an effective setup, in sensor pixels; the calibration refines it."""
    bench, exposure = setup.bench, setup.exposure
    layout = build_layout(bench)
    H, W = bench.dmd.shape
    s = layout.magnification_px
    s_row = s * bench.dmd.row_spacing
    p = bench.pitch_mm
    du, dv = bench.roi_offset_mm
    span_px = layout.image_shift_mm_per_rad * bench.galvo.span_rad / p
    shear = layout.image_shift_mm_per_rad * bench.galvo.speed_rad_per_s * exposure.frame_period_s / p
    t0_frames = exposure.exposure_start_s / exposure.frame_period_s
    offset_i = (bench.roi_rows - 1) / 2 - s_row * (H - 1) / 2 + dv / p
    offset_j = (bench.roi_cols - 1) / 2 - s * (W - 1) / 2 - span_px / 2 - shear * t0_frames - du / p
    return Geometry(
        matrix=((s_row, 0.0), (0.0, s)),
        offset=(offset_i, offset_j),
        shear_per_frame=(0.0, shear),
        footprint=(math.sqrt(bench.dmd.fill_factor),) * 2,
        diamond=bench.dmd.layout == "diamond",
    )
