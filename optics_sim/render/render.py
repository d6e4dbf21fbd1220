"""Per-time-step sensor images of the bench, rendered by Mitsuba through the relay tracer.

One :class:`BenchRenderer` loads the scene once; each time step then only changes
the DMD texture and the sensor's opaque time window through ``mi.traverse``, so the
render kernel compiles at the first step and is reused for every later one.

Each rendered pixel is the sensor-plane irradiance in W/mm^2 averaged over the step
window (the LED's band-integrated radiance, wavelengths sampled from the LED x QE
photoelectron spectrum, see :func:`optics_sim.radiometry.wavelength_sampler`); the
diffraction PSF is convolved afterwards.

Time base: step times are passed unchanged to the galvo drive
(``GalvoConfig.angle_at``), i.e. t = 0 is the start of the sweep.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .._validate import ParameterError, check_array, check_choice, check_int, check_positive, check_range
from ..config import config_hash
from ..optics.bench import BenchConfig
from ..radiometry import LEDConfig, wavelength_sampler

SAMPLERS = ("multijitter", "independent", "ldsampler", "stratified")
ENGINES = ("mitsuba", "light_trace")
VARIANTS = ("llvm_ad_mono",)


@dataclass(frozen=True)
class RenderConfig:
    """How the bench is rendered.

    Parameters
    ----------
    variant : {'llvm_ad_mono'}
        Mitsuba variant. Mono: the sensor draws one wavelength per ray itself and the
        tracer handles the dispersion (see docs/render.md for the choice).
    spp : int
        Samples per pixel per time step.
    sampler : {'multijitter', 'independent', 'ldsampler', 'stratified'}
        Mitsuba sampler; the stratified ones halve the noise of ``independent``.
    max_depth : int or None
        Path depth; None picks 1 (emissive DMD) or 2 (LED-lit: DMD then LED).
    emissive_dmd : bool
        The DMD emits the pattern itself (no LED, no mirror tilt): faster, for tests.
    sub_steps : int
        Each timeline step is rendered as this many equal sub-windows (the sweep
        within a window is rendered as motion blur either way).
    seed : int
        Base seed; step ``s`` renders with seed ``seed * 1_000_003 + s``.
    texels_per_pitch : int
        Resolution of the DMD textures, texels per mirror pitch.
    wavelength_table_size : int
        Entries of the inverse-CDF wavelength table handed to the sensor.
    diffraction : bool
        Convolve each step image with the diffraction PSF of the relay.
    mirror_reflectance : float
        Reflectance of the aluminium micromirrors (the window transmission of the
        DMD, passed twice, comes from ``DMDConfig``).
    led_distance_mm : float
        Distance of the LED rectangle from the DMD centre.
    led_cover_half_angle_deg : float
        Half-angle of the reflected cone the LED must cover (beyond the relay's
        acceptance, so no accepted ray misses it).
    led : LEDConfig
        Spectrum, radiance and incidence of the LED.
    engine : {'mitsuba', 'light_trace'}
        ``'mitsuba'``: backward rays from the film through the Mitsuba scene;
        ``'light_trace'``: forward rays from the lit mirrors splatted onto the film
        (:mod:`optics_sim.render.light_trace`; ``spp``, ``sampler``, ``max_depth``,
        ``emissive_dmd`` and ``texels_per_pitch`` are then unused).
    rays_per_mirror : int
        Light-tracing budget: rays per time step for each mirror of pattern value 1.
    """

    variant: Literal["llvm_ad_mono"] = "llvm_ad_mono"
    spp: int = 64
    sampler: Literal["multijitter", "independent", "ldsampler", "stratified"] = "multijitter"
    max_depth: int | None = None
    emissive_dmd: bool = False
    sub_steps: int = 1
    seed: int = 0
    texels_per_pitch: int = 8
    wavelength_table_size: int = 256
    diffraction: bool = True
    mirror_reflectance: float = 1.0
    led_distance_mm: float = 40.0
    led_cover_half_angle_deg: float = 10.0
    led: LEDConfig = field(default_factory=LEDConfig)
    engine: Literal["mitsuba", "light_trace"] = "mitsuba"
    rays_per_mirror: int = 1024

    def __post_init__(self):
        check_choice("render.variant", self.variant, VARIANTS)
        check_int("render.spp", self.spp, low=1, high=1 << 16)
        check_choice("render.sampler", self.sampler, SAMPLERS)
        if self.sampler == "ldsampler" and self.spp & (self.spp - 1):
            raise ParameterError("render.spp", self.spp, "a power of two for the 'ldsampler' sampler")
        if self.max_depth is not None:
            check_int("render.max_depth", self.max_depth, low=1, high=16)
        check_int("render.sub_steps", self.sub_steps, low=1, high=1024)
        check_int("render.seed", self.seed, low=0)
        check_int("render.texels_per_pitch", self.texels_per_pitch, low=2, high=64)
        check_int("render.wavelength_table_size", self.wavelength_table_size, low=2, high=1 << 16)
        check_range("render.mirror_reflectance", self.mirror_reflectance, 0.0, 1.0)
        check_positive("render.led_distance_mm", self.led_distance_mm)
        check_range("render.led_cover_half_angle_deg", self.led_cover_half_angle_deg, 0.1, 45.0)
        check_choice("render.engine", self.engine, ENGINES)
        check_int("render.rays_per_mirror", self.rays_per_mirror, low=1, high=1 << 24)


@dataclass(frozen=True)
class RenderRun:
    """What a render depends on, hashed into the outputs' ``config_hash``."""

    bench: BenchConfig
    render: RenderConfig


@dataclass(frozen=True)
class RenderResult:
    """Per-time-step sensor images of one exposure.

    Attributes
    ----------
    images : (S, rows, cols) float32 ndarray
        Sensor-plane irradiance averaged over each step, W/mm^2.
    t_start_s, t_end_s : (S,) float64 ndarray
        Step windows in seconds.
    frame : (S,) int64 ndarray
        DMD frame shown during the step (-1: dark DMD).
    galvo_angle_rad : (S, 2) float64 ndarray
        Galvo drive angle at the start and the end of each step.
    spp : int
        Samples per pixel per step.
    pixel_pitch_um : float
        Sensor pixel pitch.
    wavelength_band_nm : (float, float)
        1 % and 99 % quantiles of the sampled wavelengths.
    wavelength_mean_nm : float
        Mean sampled wavelength.
    config_hash : str
        Hash of the bench and render configuration.
    seconds_per_step : (S,) float64 ndarray
        Wall-clock render time of each step (0 for dark steps, which are not rendered).
    """

    images: np.ndarray
    t_start_s: np.ndarray
    t_end_s: np.ndarray
    frame: np.ndarray
    galvo_angle_rad: np.ndarray
    spp: int
    pixel_pitch_um: float
    wavelength_band_nm: tuple[float, float]
    wavelength_mean_nm: float
    config_hash: str
    seconds_per_step: np.ndarray

    @property
    def exposure_j_per_mm2(self) -> np.ndarray:
        """Radiant exposure over all steps, ``sum_s images[s] * (t_end - t_start)``, (rows, cols)."""
        dt = (self.t_end_s - self.t_start_s).astype(np.float64)
        return np.tensordot(dt, self.images.astype(np.float64), axes=1).astype(np.float32)


class BenchRenderer:
    """The bench's Mitsuba scene, loaded once and re-rendered per time step.

    Parameters
    ----------
    bench : BenchConfig
        Optics, DMD (``bench.dmd``), galvo (``bench.galvo``) and sensor region.
    cfg : RenderConfig
        Rendering options.
    tracer : object, optional
        Relay tracer with the contract's ``trace_from_sensor``; default the shared
        ``RelayTracer(bench, ideal=bench.ideal)`` (``optics.tracer.cached_tracer``).
    angle_at : callable, optional
        Galvo drive time (s) -> angle (rad) on Dr.Jit arrays; default
        ``bench.galvo.angle_at``.
    qe : callable or array_like, optional
        Effective sensor QE for the wavelength sampling
        (:func:`optics_sim.radiometry.wavelength_sampler`); None: photon number only.
    """

    def __init__(self, bench: BenchConfig, cfg: RenderConfig, *, tracer=None,
                 angle_at: Callable | None = None, qe=None):
        import drjit as dr
        import mitsuba as mi

        from .plugins import hold_relay, register_plugins
        from .scene import DMD_ID, SENSOR_ID, build_scene, mirror_raster

        mi.set_variant(cfg.variant)
        register_plugins()
        if tracer is None:
            from ..optics.tracer import cached_tracer

            tracer = cached_tracer(bench, ideal=bench.ideal)
        self.bench, self.cfg = bench, cfg
        self.angle_at = angle_at if angle_at is not None else bench.galvo.angle_at
        self._dr, self._mi = dr, mi
        sampler = wavelength_sampler(cfg.led, qe)
        quantiles = sampler.sample(np.linspace(0.0, 1.0, cfg.wavelength_table_size))
        lo, hi = sampler.sample([0.01, 0.99])
        self.wavelength_band_nm = (float(lo), float(hi))
        self.wavelength_mean_nm = float(np.mean(sampler.sample((np.arange(4096) + 0.5) / 4096)))
        self.light_tracer = None
        if cfg.engine == "light_trace":
            from .light_trace import LightTracer

            self.light_tracer = LightTracer(bench, cfg, tracer=tracer, angle_at=self.angle_at,
                                            wavelength_quantiles_nm=quantiles)
            return
        self.raster = mirror_raster(bench.dmd, cfg.texels_per_pitch)
        self._relay_key = hold_relay(tracer, self.angle_at)
        self.scene = mi.load_dict(build_scene(cfg, bench, self.raster, self._relay_key,
                                              wavelength_nm=float(quantiles[quantiles.size // 2])))
        self.params = mi.traverse(self.scene)
        self._pattern_key = (f"{DMD_ID}.emitter.radiance.data" if cfg.emissive_dmd
                             else f"{DMD_ID}.bsdf.bsdf_1.weight.data")
        self._t_start_key = f"{SENSOR_ID}.t_start_s"
        self._t_span_key = f"{SENSOR_ID}.t_span_s"
        missing = [k for k in (self._pattern_key, self._t_start_key, self._t_span_key) if k not in self.params]
        if missing:
            raise RuntimeError(f"scene parameters {missing} not found; Mitsuba named them differently")
        self.params[f"{SENSOR_ID}.wavelength_quantiles_nm"] = mi.Float(quantiles.astype(np.float32))
        self.params.update()
        if cfg.emissive_dmd:
            from ..radiometry import led_radiance_w_per_mm2_sr
            from .scene import dmd_reflectance

            self._texture_scale = self.raster.coverage * np.float32(
                led_radiance_w_per_mm2_sr(cfg.led) * dmd_reflectance(cfg, bench.dmd))
        else:
            self._texture_scale = None

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the rendered images."""
        return self.bench.roi_rows, self.bench.roi_cols

    def set_pattern(self, pattern: np.ndarray) -> None:
        """Show an ``(M, N)`` pattern in [0, 1] on the DMD."""
        pattern = self.bench.dmd.check_pattern(pattern)
        texture = self.raster.pattern_texture(pattern)
        if self._texture_scale is not None:
            texture = texture * self._texture_scale
        self.params[self._pattern_key] = self._mi.TensorXf(texture[..., None])

    def render(self, pattern: np.ndarray, t_start_s: float, t_end_s: float, *, seed: int = 0,
               spp: int | None = None) -> np.ndarray:
        """Render one time step.

        Parameters
        ----------
        pattern : (M, N) ndarray
            DMD pattern in [0, 1] (scene frame x coded aperture).
        t_start_s, t_end_s : float
            Step window in seconds (galvo time base).
        seed : int
            Sampler seed of this step.
        spp : int, optional
            Override ``cfg.spp`` (unused by the light tracer, which takes
            ``cfg.rays_per_mirror``).

        Returns
        -------
        (rows, cols) float32 ndarray
            Irradiance in W/mm^2 averaged over the window (before diffraction).
        """
        dr, mi = self._dr, self._mi
        if self.light_tracer is not None:
            return self.light_tracer.render(pattern, t_start_s, t_end_s, seed=seed)
        if not t_end_s >= t_start_s:
            raise ParameterError("t_end_s", t_end_s, f"a step end >= t_start_s={t_start_s}")
        self.set_pattern(pattern)
        self.params[self._t_start_key] = dr.opaque(mi.Float, float(t_start_s))
        self.params[self._t_span_key] = dr.opaque(mi.Float, float(t_end_s - t_start_s))
        self.params.update()
        image = mi.render(self.scene, seed=int(seed), spp=int(spp or self.cfg.spp))
        return np.array(image, dtype=np.float32)[..., 0]


def apply_psf(images: np.ndarray, psf: np.ndarray) -> np.ndarray:
    """Convolve each ``(rows, cols)`` image with a PSF sampled on the sensor grid.

    Parameters
    ----------
    images : (S, rows, cols) or (rows, cols) ndarray
    psf : (k, k) ndarray
        Kernel at the sensor pitch, odd size, centred; normalised here to unit sum.

    Returns
    -------
    ndarray
        Same shape as ``images``, float32 (edges zero-padded, so energy that leaves
        the region of interest is lost, as on the real sensor).
    """
    from scipy.signal import fftconvolve

    psf = check_array("psf", psf, ndim=2).astype(np.float64)
    if psf.shape[0] % 2 == 0 or psf.shape[1] % 2 == 0 or psf.sum() <= 0:
        raise ParameterError("psf", psf, "an odd-sized kernel with a positive sum")
    psf = psf / psf.sum()
    images = np.asarray(images, dtype=np.float64)
    kernel = psf if images.ndim == 2 else psf[None]
    return fftconvolve(images, kernel, mode="same", axes=(-2, -1)).astype(np.float32)


def _steps(timeline: Iterable[Sequence], sub_steps: int) -> list[tuple[float, float, int]]:
    steps = []
    for k, step in enumerate(timeline):
        if len(step) < 3:
            raise ParameterError(f"timeline[{k}]", step, "(t_start_s, t_end_s, frame_index)")
        t0, t1, frame = float(step[0]), float(step[1]), int(step[2])
        if not t1 > t0:
            raise ParameterError(f"timeline[{k}]", step, "t_end_s > t_start_s")
        edges = np.linspace(t0, t1, sub_steps + 1)
        steps += [(float(a), float(b), frame) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    if not steps:
        raise ParameterError("timeline", timeline, "at least one step")
    return steps


def render_steps(renderer: BenchRenderer, patterns: np.ndarray, timeline: Iterable[Sequence], *,
                 psf: np.ndarray | None = None, progress: Callable[[int, int], None] | None = None
                 ) -> RenderResult:
    """Render the per-time-step images of one exposure.

    Parameters
    ----------
    renderer : BenchRenderer
        The loaded scene.
    patterns : (F, M, N) ndarray
        DMD pattern of each frame, in [0, 1].
    timeline : iterable of (t_start_s, t_end_s, frame_index, ...)
        Steps in the galvo time base; ``frame_index`` -1 is a dark DMD (not rendered).
        ``optics_sim.exposure.Timeline`` iterates as such tuples.
    psf : (k, k) ndarray, optional
        Diffraction PSF on the sensor grid, convolved with every step.
    progress : callable, optional
        Called as ``progress(done, total)`` after each step.

    Returns
    -------
    RenderResult
    """
    cfg = renderer.cfg
    patterns = check_array("patterns", patterns, ndim=3).astype(np.float32)
    steps = _steps(timeline, cfg.sub_steps)
    rows, cols = renderer.shape
    images = np.zeros((len(steps), rows, cols), np.float32)
    seconds = np.zeros(len(steps))
    for s, (t0, t1, frame) in enumerate(steps):
        if frame >= patterns.shape[0] or frame < -1:
            raise ParameterError("timeline", frame, f"frame indices in [-1, {patterns.shape[0] - 1}]")
        if frame >= 0:
            start = time.perf_counter()
            images[s] = renderer.render(patterns[frame], t0, t1, seed=cfg.seed * 1_000_003 + s)
            seconds[s] = time.perf_counter() - start
        if progress is not None:
            progress(s + 1, len(steps))
    if psf is not None:
        images = apply_psf(images, psf)
    t_start = np.array([s[0] for s in steps])
    t_end = np.array([s[1] for s in steps])
    angles = np.stack([np.asarray(renderer.angle_at(t_start), float), np.asarray(renderer.angle_at(t_end), float)],
                      axis=1)
    return RenderResult(
        images=images, t_start_s=t_start, t_end_s=t_end, frame=np.array([s[2] for s in steps], np.int64),
        galvo_angle_rad=angles, spp=cfg.spp, pixel_pitch_um=renderer.bench.sensor_pitch_um,
        wavelength_band_nm=renderer.wavelength_band_nm, wavelength_mean_nm=renderer.wavelength_mean_nm,
        config_hash=config_hash(RenderRun(renderer.bench, cfg)), seconds_per_step=seconds,
    )


def diffraction_psf(bench: BenchConfig, wavelength_nm: float) -> np.ndarray:
    """The relay's diffraction PSF on the sensor grid (from ``optics.diffraction``)."""
    from ..optics import diffraction

    # Point samples of the PSF at pixel offsets: the rendered image is already averaged
    # over each pixel, so a pixel-integrated kernel would apply the pixel box twice.
    return diffraction.psf_kernel(bench, wavelength_nm, oversample=1)


def render_measurement(video: np.ndarray, mask: np.ndarray, bench: BenchConfig, render_cfg: RenderConfig,
                       timeline: Iterable[Sequence], *, tracer=None, qe=None,
                       progress: Callable[[int, int], None] | None = None) -> dict:
    """Render a COSUP measurement's per-step sensor images (no sensor noise).

    Parameters
    ----------
    video : (T, H, W) ndarray
        Scene frames in [0, 1]; ``(H, W)`` must equal ``(bench.dmd.rows, bench.dmd.cols)``.
    mask : (H, W) ndarray
        Coded aperture in [0, 1]; the DMD shows ``video[k] * mask``.
    bench : BenchConfig
    render_cfg : RenderConfig
    timeline : iterable of (t_start_s, t_end_s, frame_index, ...)
        Steps in seconds (galvo time base), frame -1 for a dark DMD.
    tracer : object, optional
        Replaces ``RelayTracer(bench, ideal=bench.ideal)``.
    qe : callable or array_like, optional
        Effective sensor QE for the wavelength sampling.
    progress : callable, optional
        ``progress(done, total)`` after each step.

    Returns
    -------
    dict
        ``steps`` (S, rows, cols) float32 irradiance W/mm^2; ``exposure`` (rows, cols)
        float32 radiant exposure J/mm^2 (sum of steps x duration); ``t_start_s``,
        ``t_end_s``, ``frame``, ``galvo_angle_rad`` (S, 2); ``result`` (the
        :class:`RenderResult`, for :func:`optics_sim.render.outputs.write_steps`).
    """
    video = check_array("video", video, ndim=3).astype(np.float32)
    mask = check_array("mask", mask, ndim=2).astype(np.float32)
    if video.shape[1:] != mask.shape:
        raise ParameterError("mask", mask, f"shape {video.shape[1:]} (the video's frame size)")
    if mask.shape != (bench.dmd.rows, bench.dmd.cols):
        raise ParameterError("video", video, f"frames of {(bench.dmd.rows, bench.dmd.cols)} (bench.dmd rows, cols)")
    for name, arr in (("video", video), ("mask", mask)):
        if arr.size and (arr.min() < 0 or arr.max() > 1):
            raise ParameterError(name, arr, "values in [0, 1]")
    renderer = BenchRenderer(bench, render_cfg, tracer=tracer, qe=qe)
    psf = diffraction_psf(bench, renderer.wavelength_mean_nm) if render_cfg.diffraction else None
    result = render_steps(renderer, video * mask[None], timeline, psf=psf, progress=progress)
    return {
        "steps": result.images,
        "exposure": result.exposure_j_per_mm2,
        "t_start_s": result.t_start_s,
        "t_end_s": result.t_end_s,
        "frame": result.frame,
        "galvo_angle_rad": result.galvo_angle_rad,
        "result": result,
    }
