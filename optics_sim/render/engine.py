"""The render engine protocol and the per-time-step rendering of one exposure.

An engine renders what the sensor sees during one time step: given the DMD pattern and
the step window, the sensor-plane irradiance in W/mm^2 averaged over each pixel and the
window (the galvo sweeps during it, so the sweep is motion blur), before diffraction.
Three engines implement it (:data:`optics_sim.render.config.ENGINES`):

- ``'mitsuba_forward'`` (the default, :class:`~optics_sim.render.mitsuba_engine.MitsubaEngine`):
  the ``cosup_forward`` integrator, paths from the lit mirrors of the LED-lit Mitsuba
  scene through the relay tracer, splatted onto the film;
- ``'mitsuba'`` (the same class): backward paths from the film through that scene;
- ``'light_trace'`` (:class:`~optics_sim.render.light_trace.LightTraceEngine`): forward
  rays from a DMD that emits the pattern itself, without the Mitsuba scene.

:func:`make_engine` builds the one a :class:`RenderConfig` names; :func:`render_steps`
renders an exposure's timeline with any engine. Wavelengths are drawn from the LED x QE
photoelectron spectrum (:func:`optics_sim.radiometry.wavelength_sampler`); the
diffraction PSF is convolved afterwards.

Time base: step times are the exposure's (0 at the animation start) and go unchanged to
the galvo drive (``GalvoConfig.angle_at``), which starts its sweep at ``galvo.start_s``.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from physics._validate import ParameterError, check_array, check_int

from ..config import config_hash
from ..optics.bench import BenchConfig
from ..radiometry import wavelength_sampler
from .config import ENGINES, RenderConfig
from .throughput import throughput


class RenderEngine(Protocol):
    """What :func:`render_steps` needs of an engine.

    Attributes
    ----------
    bench : BenchConfig
        The (effective) bench: optics, DMD, galvo, sensor region of interest.
    cfg : RenderConfig
    angle_at : callable
        Galvo drive, time (s) -> angle (rad), on numpy and Dr.Jit arrays.
    wavelength_band_nm : (float, float)
        1 % and 99 % quantiles of the sampled wavelengths.
    wavelength_mean_nm : float
        Mean sampled wavelength.
    sampling : dict
        The engine's sample budget per step, for file headers (``{"spp": 36}``, ...).
    """

    bench: BenchConfig
    cfg: RenderConfig
    angle_at: Callable
    wavelength_band_nm: tuple[float, float]
    wavelength_mean_nm: float

    @property
    def shape(self) -> tuple[int, int]: ...

    @property
    def sampling(self) -> dict: ...

    def render(self, pattern: np.ndarray, t_start_s: float, t_end_s: float, *, seed: int = 0,
               budget: float | None = None, variance: bool = False):
        """One step's sensor irradiance (rows, cols) in W/mm^2; ``budget`` overrides the
        sample budget of :attr:`sampling` (in its unit) for this step. With ``variance``,
        a pair ``(image, variance)``: the image's Monte-Carlo variance per pixel in
        (W/mm^2)^2, or None where the engine cannot estimate it."""


def _check_band(bench: BenchConfig, cfg: RenderConfig, band_nm: tuple[float, float]) -> None:
    """The LED's band against the glass data and the band the relay is focused for."""
    lo, hi = bench.band_nm
    if not lo <= cfg.led.peak_nm <= hi:
        raise ParameterError("render.led.peak_nm", cfg.led.peak_nm, f"inside bench.band_nm = ({lo:g}, {hi:g}), the "
                             "band the relay is focused and calibrated for (set it around the LED)")
    if not bench.ideal:
        from ..optics.bench import ROLES
        from ..optics.lenses import CATALOGUE

        for role in ROLES:  # the dispersion formulas would be extrapolated
            CATALOGUE[getattr(bench, role)].check_wavelength(list(band_nm), "the LED's 1-99 % band (render.led)")


class EngineBase:
    """What every engine shares: the Mitsuba variant, the relay tracer, the galvo drive, the wavelengths.

    Parameters
    ----------
    bench : BenchConfig
        Optics, DMD (``bench.dmd``), galvo (``bench.galvo``) and sensor region.
    cfg : RenderConfig
        Rendering options.
    tracer : object, optional
        Relay tracer with the tracer contract (docs/architecture.md); default the shared
        ``RelayTracer(bench, ideal=bench.ideal)`` (``optics.tracer.cached_tracer``).
    angle_at : callable, optional
        Galvo drive time (s) -> angle (rad) on Dr.Jit arrays; default ``bench.galvo.angle_at``.
    qe : callable or array_like, optional
        Effective sensor QE for the wavelength sampling
        (:func:`optics_sim.radiometry.wavelength_sampler`); None: photon number only.
    """

    def __init__(self, bench: BenchConfig, cfg: RenderConfig, *, tracer=None, angle_at: Callable | None = None,
                 qe=None):
        import mitsuba as mi

        if not isinstance(bench, BenchConfig):
            raise ParameterError("bench", bench, "a BenchConfig")
        mi.set_variant(cfg.variant)
        if tracer is None:
            from ..optics.tracer import cached_tracer

            tracer = cached_tracer(bench, ideal=bench.ideal)
        self.bench, self.cfg, self.tracer = bench, cfg, tracer
        sampler = wavelength_sampler(cfg.led, qe)
        self.wavelength_quantiles_nm = sampler.sample(np.linspace(0.0, 1.0, cfg.wavelength_table_size))
        lo, hi = sampler.sample([0.01, 0.99])
        self.wavelength_band_nm = (float(lo), float(hi))
        _check_band(bench, cfg, self.wavelength_band_nm)
        self.throughput = throughput(bench, cfg, tracer, sampler=sampler)
        if not self.throughput.grating > 0:
            led, tilt = cfg.led, bench.dmd.tilt_deg
            if abs(led.incidence_deg - 2 * abs(tilt)) > led.cone_half_angle_deg:
                raise ParameterError("render.led.incidence_deg", led.incidence_deg,
                                     f"about twice the mirrors' tilt ({2 * abs(tilt):g} deg, within the "
                                     f"{led.cone_half_angle_deg:g} deg cone), so that the on-state light leaves "
                                     "along the DMD normal: none reaches the relay")
            raise ParameterError("bench.dmd.pitch_um", bench.dmd.pitch_um,
                                 f"a pitch whose diffraction orders reach the relay's pupil: in the LED's band and "
                                 f"with a {tilt:g} deg tilt none of them does (no light enters the relay)")
        self.angle_at = angle_at if angle_at is not None else bench.galvo.angle_at
        self.wavelength_mean_nm = float(np.mean(sampler.sample((np.arange(4096) + 0.5) / 4096)))

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the rendered images."""
        return self.bench.roi_rows, self.bench.roi_cols

    def _prepare(self, t_start_s: float, t_end_s: float) -> None:
        """Before a render: the engine's Mitsuba variant (a caller may have set another since;
        the kernels failed with unrelated type errors) and the step's window."""
        import mitsuba as mi

        if mi.variant() != self.cfg.variant:
            mi.set_variant(self.cfg.variant)
        self._check_window(t_start_s, t_end_s)

    def _check_window(self, t_start_s: float, t_end_s: float) -> None:
        """A finite step near the galvo's sweep: within one sweep's duration of it, where the
        drive's ramp is extended (a calibration's frames outside an exposure that starts late);
        a second away, the image had left the sensor and the render was silently black."""
        for name, value in (("t_start_s", t_start_s), ("t_end_s", t_end_s)):
            if not math.isfinite(value):
                raise ParameterError(name, value, "a finite time in seconds")
        if not t_end_s >= t_start_s:
            raise ParameterError("t_end_s", t_end_s, f"a step end >= t_start_s={t_start_s}")
        galvo = self.bench.galvo
        if galvo.start_s is not None and galvo.duration_s is not None:
            start, duration = galvo.start_s, galvo.duration_s
            if t_start_s < start - duration * (1 + 1e-9) or t_end_s > start + 2 * duration * (1 + 1e-9):
                raise ParameterError("t_start_s, t_end_s", (t_start_s, t_end_s),
                                     f"a step within one sweep's duration of the galvo's sweep [{start:g}, "
                                     f"{start + duration:g}] s")


def make_engine(bench: BenchConfig, cfg: RenderConfig, *, tracer=None, angle_at: Callable | None = None,
                qe=None) -> RenderEngine:
    """The engine ``cfg.engine`` names, loaded for ``bench`` (arguments as :class:`EngineBase`).

    A DMD of paired pixels (the DLP4500's square-pixel mode) is rendered as its native
    mirror array (:meth:`~optics_sim.optics.dmd.DMDConfig.native`), behind
    :class:`PairedPixels`.
    """
    module, _, name = ENGINES[cfg.engine].partition(":")
    engine = getattr(importlib.import_module(module), name)
    native = dataclasses.replace(bench, dmd=bench.dmd.native())
    loaded = engine(native, cfg, tracer=tracer, angle_at=angle_at, qe=qe)
    return loaded if native == bench else PairedPixels(loaded, bench)


class PairedPixels:
    """An engine for a DMD of paired pixels: patterns of its pixels, rendered by ``engine`` on
    the native mirror array (each pattern row shown by two mirror rows)."""

    def __init__(self, engine: RenderEngine, bench: BenchConfig):
        self.engine, self.bench = engine, bench

    def __getattr__(self, name):
        return getattr(self.engine, name)

    def render(self, pattern: np.ndarray, t_start_s: float, t_end_s: float, *, seed: int = 0,
               budget: float | None = None, variance: bool = False):
        """:meth:`RenderEngine.render` of a pattern of the paired pixels."""
        dmd = self.bench.dmd
        return self.engine.render(dmd.to_native(dmd.check_pattern(pattern)), t_start_s, t_end_s, seed=seed,
                                  budget=budget, variance=variance)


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
    sampling : dict
        The engine's sample budget per step (``{"spp": n}`` or ``{"rays_per_mirror": n}``).
    pixel_pitch_um : float
        Sensor pixel pitch.
    wavelength_band_nm : (float, float)
        1 % and 99 % quantiles of the sampled wavelengths.
    wavelength_mean_nm : float
        Mean sampled wavelength.
    config_hash : str
        Hash of the bench and render configuration.
    seconds_per_step : (S,) float64 ndarray
        Wall-clock render time of each step, all passes (0 for dark steps, which are not
        rendered).
    passes : int
        Renders of each step (each of the engine's budget, their own seeds) that the
        images average.
    pass_exposures : (passes, rows, cols) float32 ndarray
        Each pass's radiant exposure (J/mm^2); their mean is :attr:`exposure_j_per_mm2`.
    ray_variance : (rows, cols) float64 ndarray or None
        The rays' estimate of the Monte-Carlo variance of :attr:`exposure_j_per_mm2` in
        (J/mm^2)^2 (their sum of squares, for independent rays), where the engine
        reports it (the forward engines); None otherwise.
    """

    images: np.ndarray
    t_start_s: np.ndarray
    t_end_s: np.ndarray
    frame: np.ndarray
    galvo_angle_rad: np.ndarray
    sampling: dict
    pixel_pitch_um: float
    wavelength_band_nm: tuple[float, float]
    wavelength_mean_nm: float
    config_hash: str
    seconds_per_step: np.ndarray
    passes: int = 1
    pass_exposures: np.ndarray | None = None
    ray_variance: np.ndarray | None = None

    @property
    def exposure_variance(self) -> np.ndarray | None:
        """Monte-Carlo variance of :attr:`exposure_j_per_mm2` in (J/mm^2)^2 (rows, cols), or None.

        :attr:`ray_variance`, scaled with two or more passes to the scatter between them
        over the pixels that receive light: the rays are stratified, which lowers the
        noise below the independent-ray estimate (its variance by 10-20 % on the real
        bench, by 90 % for ideal optics, whose mirrors image onto whole pixels).
        """
        if self.ray_variance is None or self.passes < 2:
            return self.ray_variance
        lit = self.ray_variance > 0.1 * self.ray_variance.max()
        scatter = self.pass_exposures[:, lit].astype(np.float64).var(axis=0, ddof=1).sum() / self.passes
        return self.ray_variance * (scatter / max(self.ray_variance[lit].sum(), 1e-300))

    @property
    def exposure_j_per_mm2(self) -> np.ndarray:
        """Radiant exposure over all steps, ``sum_s images[s] * (t_end - t_start)``, (rows, cols)."""
        dt = (self.t_end_s - self.t_start_s).astype(np.float64)
        return np.tensordot(dt, self.images.astype(np.float64), axes=1).astype(np.float32)


def _steps(timeline: Iterable[Sequence]) -> list[tuple[float, float, int]]:
    steps = []
    for k, step in enumerate(timeline):
        if len(step) < 3:
            raise ParameterError(f"timeline[{k}]", step, "(t_start_s, t_end_s, frame_index)")
        t0, t1, frame = float(step[0]), float(step[1]), int(step[2])
        if not t1 > t0:
            raise ParameterError(f"timeline[{k}]", step, "t_end_s > t_start_s")
        steps.append((t0, t1, frame))
    if not steps:
        raise ParameterError("timeline", timeline, "at least one step")
    return steps


#: Seed stride between the passes of one step (odd, so the passes' seeds never repeat
#: within the 32 bits a Mitsuba seed has).
_PASS_SEED_STRIDE = 0x9E3779B1


def render_steps(engine: RenderEngine, patterns: np.ndarray, timeline: Iterable[Sequence], *,
                 progress: Callable[[int, int], None] | None = None,
                 shown: Callable[[int, float, float], np.ndarray] | None = None,
                 passes: int = 1, first_pass: int = 0) -> RenderResult:
    """Render the per-time-step images of one exposure.

    Parameters
    ----------
    engine : RenderEngine
        A loaded engine (:func:`make_engine`).
    patterns : (F, M, N) ndarray
        DMD pattern of each frame, in [0, 1].
    timeline : iterable of (t_start_s, t_end_s, frame_index, ...)
        Steps in the galvo time base; ``frame_index`` -1 is a dark DMD (not rendered).
        ``optics_sim.exposure.Timeline`` iterates as such tuples (its ``substeps``
        cut each frame into several steps).
    progress : callable, optional
        Called as ``progress(done, total)`` after each step.
    shown : callable, optional
        ``shown(frame, t_start_s, t_end_s) -> (M, N)`` pattern of a step when a frame's
        pattern changes within its period (the DMD's bit-planes,
        :class:`optics_sim.optics.dmd.BitPlaneDisplay`); default ``patterns[frame]``.
    passes : int
        Renders of each step at the engine's budget, averaged (their Monte-Carlo noise
        falls as ``1 / sqrt(passes)``; :func:`merge_passes` adds more later).
    first_pass : int
        Index of the first of these passes (each pass has its own seeds: pass 0's are
        those of a single-pass render).

    Returns
    -------
    RenderResult
    """
    cfg = engine.cfg
    patterns = check_array("patterns", patterns, ndim=3).astype(np.float32)
    passes = check_int("passes", passes, low=1)
    first_pass = check_int("first_pass", first_pass, low=0)
    steps = _steps(timeline)
    for _, _, frame in steps:
        if frame >= patterns.shape[0] or frame < -1:
            raise ParameterError("timeline", frame, f"frame indices in [-1, {patterns.shape[0] - 1}]")
    rows, cols = engine.shape
    images = np.zeros((len(steps), rows, cols), np.float32)
    exposures = np.zeros((passes, rows, cols))
    variance = np.zeros((rows, cols))
    known = True
    seconds = np.zeros(len(steps))
    for s, (t0, t1, frame) in enumerate(steps):
        if frame >= 0:
            start = time.perf_counter()
            pattern = patterns[frame] if shown is None else shown(frame, t0, t1)
            for p in range(passes):
                seed = (cfg.seed * 1_000_003 + s + (first_pass + p) * _PASS_SEED_STRIDE) % (1 << 32)
                image, step_variance = engine.render(pattern, t0, t1, seed=seed, variance=True)
                images[s] += image / passes
                exposures[p] += image * (t1 - t0)
                if step_variance is None:
                    known = False
                else:
                    variance += step_variance * ((t1 - t0) / passes) ** 2
            seconds[s] = time.perf_counter() - start
        if progress is not None:
            progress(s + 1, len(steps))
    t_start = np.array([s[0] for s in steps])
    t_end = np.array([s[1] for s in steps])
    angles = np.stack([np.asarray(engine.angle_at(t_start), float), np.asarray(engine.angle_at(t_end), float)],
                      axis=1)
    return RenderResult(
        images=images, t_start_s=t_start, t_end_s=t_end, frame=np.array([s[2] for s in steps], np.int64),
        galvo_angle_rad=angles, sampling=dict(engine.sampling), pixel_pitch_um=engine.bench.sensor_pitch_um,
        wavelength_band_nm=engine.wavelength_band_nm, wavelength_mean_nm=engine.wavelength_mean_nm,
        config_hash=config_hash(RenderRun(engine.bench, cfg)), seconds_per_step=seconds,
        passes=passes, pass_exposures=exposures.astype(np.float32), ray_variance=variance if known else None,
    )


def merge_passes(a: RenderResult, b: RenderResult) -> RenderResult:
    """One result of the passes of ``a`` and ``b``: two renders of the same exposure with
    different passes (``render_steps(..., first_pass=a.passes)`` for ``b``), averaged by
    their passes, the variance that of the average."""
    if a.config_hash != b.config_hash or not np.array_equal(a.t_start_s, b.t_start_s):
        raise ParameterError("b", b.config_hash,
                             f"a render of the same configuration and timeline as a ({a.config_hash})")
    passes = a.passes + b.passes
    wa, wb = a.passes / passes, b.passes / passes
    variance = None
    if a.ray_variance is not None and b.ray_variance is not None:
        variance = wa * wa * a.ray_variance + wb * wb * b.ray_variance
    return dataclasses.replace(a, images=(wa * a.images.astype(np.float64) + wb * b.images).astype(np.float32),
                               seconds_per_step=a.seconds_per_step + b.seconds_per_step, passes=passes,
                               pass_exposures=np.concatenate([a.pass_exposures, b.pass_exposures]),
                               ray_variance=variance)
