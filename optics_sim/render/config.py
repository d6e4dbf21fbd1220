"""How the bench is rendered: the render configuration, its engines and the DMD's reflectance."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from physics._validate import ParameterError, check_choice, check_int, check_positive, check_range

from ..config import require_derived
from ..optics.dmd import DMDConfig
from ..radiometry import LEDConfig

SAMPLERS = ("multijitter", "independent", "ldsampler", "stratified")
VARIANTS = ("llvm_ad_mono",)
ENGINES = {
    "mitsuba_forward": "optics_sim.render.mitsuba_engine:MitsubaEngine",
    "mitsuba": "optics_sim.render.mitsuba_engine:MitsubaEngine",
    "light_trace": "optics_sim.render.light_trace:LightTraceEngine",
}
"""Engine name -> the class implementing :class:`optics_sim.render.engine.RenderEngine`."""
DIFFRACTION_PSFS = ("airy", "wavefront")
"""The diffraction models (:mod:`optics_sim.render.psf_offsets`)."""


@dataclass(frozen=True)
class RenderConfig:
    """How the bench is rendered.

    Parameters
    ----------
    variant : {'llvm_ad_mono'}
        Mitsuba variant. Mono: the sensor draws one wavelength per ray itself and the
        tracer handles the dispersion (see docs/render.md for the choice).
    spp : int or None
        Backward Mitsuba engine: samples per pixel per time step. None: set by the
        bench's ``camera.quality`` (``optics_sim.bench.setup.QUALITIES``).
    sampler : {'multijitter', 'independent', 'ldsampler', 'stratified'}
        Mitsuba sampler; the stratified ones halve the noise of ``independent``.
    max_depth : int or None
        Path depth; None picks 1 (emissive DMD) or 2 (LED-lit: DMD then LED).
    emissive_dmd : bool
        The DMD emits the pattern itself (no LED, no mirror tilt): faster, for tests.
    seed : int
        Base seed; step ``s`` renders with seed ``seed * 1_000_003 + s``.
    texels_per_pitch : int
        Resolution of the DMD textures, texels per mirror pitch.
    wavelength_table_size : int
        Entries of the inverse-CDF wavelength table handed to the sensor.
    diffraction : bool
        Diffraction by the relay, as ``diffraction_psf`` says; False renders the
        geometric image.
    diffraction_psf : {'airy', 'wavefront'}
        ``'airy'`` (default): every traced ray's landing point (or, backward, every film
        sample) moves by a sample of the Airy PSF of the working NA at its own
        wavelength: the geometric image convolved with diffraction. ``'wavefront'``
        (forward engines): every ray lands at its chief ray's landing point moved by a
        sample of the wavefront PSF of its field and wavelength, interpolated over 9
        field heights and 3 wavelengths (aberrations and diffraction together; the
        grid takes about 8 s at 256 x 256 and is cached per relay). See
        :mod:`optics_sim.render.psf_offsets`.
    mirror_reflectance : float
        Reflectance of the aluminium micromirrors (the window transmission of the
        DMD, passed twice, comes from ``DMDConfig``). The default 0.91 is bulk
        aluminium's normal-incidence reflectance in the green (*assumed*: a DMD's
        mirrors, oxidised and patterned, may reflect less). The rest of the optical
        efficiency: :mod:`optics_sim.render.throughput`.
    led_distance_mm : float
        Distance of the LED rectangle from the DMD centre; the rectangle covers the
        illumination cone (``led.cone_half_angle_deg``) about the reflected axis from every
        point of the pattern region.
    led : LEDConfig
        Spectrum, radiance and incidence of the LED.
    engine : {'mitsuba_forward', 'mitsuba', 'light_trace'}
        The render engine (:data:`ENGINES`): ``'mitsuba_forward'`` (default), forward
        paths from the lit mirrors of the LED-lit Mitsuba scene through the relay,
        splatted onto the film (the ``cosup_forward`` integrator,
        :mod:`optics_sim.render.plugins`); ``'mitsuba'``, backward paths from the film
        through the same scene with Mitsuba's ``path`` integrator
        (:mod:`optics_sim.render.mitsuba_engine`); ``'light_trace'``, forward rays from
        a DMD that emits the pattern itself, without the Mitsuba scene
        (:mod:`optics_sim.render.light_trace`). The forward engines use
        ``rays_per_mirror``, not ``spp``, ``sampler``, ``max_depth`` or
        ``texels_per_pitch``; ``emissive_dmd`` is a mode of ``'mitsuba'`` only.
    rays_per_mirror : int or None
        Forward engines' budget: rays per time step for each mirror of pattern value 1.
        None: set by the bench's ``camera.quality``.
    """

    variant: Literal["llvm_ad_mono"] = "llvm_ad_mono"
    spp: int | None = None
    sampler: Literal["multijitter", "independent", "ldsampler", "stratified"] = "multijitter"
    max_depth: int | None = None
    emissive_dmd: bool = False
    seed: int = 0
    texels_per_pitch: int = 8
    wavelength_table_size: int = 256
    diffraction: bool = True
    diffraction_psf: Literal["airy", "wavefront"] = "airy"
    mirror_reflectance: float = 0.91
    led_distance_mm: float = 40.0
    led: LEDConfig = field(default_factory=LEDConfig)
    engine: Literal["mitsuba_forward", "mitsuba", "light_trace"] = "mitsuba_forward"
    rays_per_mirror: int | None = None

    def __post_init__(self):
        check_choice("render.variant", self.variant, VARIANTS)
        for name in ("diffraction", "emissive_dmd"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"render.{name}", getattr(self, name), "true or false")
        if self.spp is not None:
            check_int("render.spp", self.spp, low=1, high=1 << 16)
        check_choice("render.sampler", self.sampler, SAMPLERS)
        if self.sampler == "ldsampler" and self.spp is not None and self.spp & (self.spp - 1):
            raise ParameterError("render.spp", self.spp, "a power of two for the 'ldsampler' sampler")
        if self.max_depth is not None:
            check_int("render.max_depth", self.max_depth, low=1, high=16)
        check_int("render.seed", self.seed, low=0)
        check_int("render.texels_per_pitch", self.texels_per_pitch, low=2, high=64)
        check_int("render.wavelength_table_size", self.wavelength_table_size, low=2, high=1 << 16)
        check_range("render.mirror_reflectance", self.mirror_reflectance, 0.0, 1.0)
        check_positive("render.led_distance_mm", self.led_distance_mm)
        check_choice("render.engine", self.engine, tuple(ENGINES))
        check_choice("render.diffraction_psf", self.diffraction_psf, DIFFRACTION_PSFS)
        if self.diffraction and self.diffraction_psf == "wavefront" and self.engine == "mitsuba":
            raise ParameterError("render.diffraction_psf", self.diffraction_psf,
                                 "'airy' with render.engine='mitsuba' (a backward render moves film samples, "
                                 "which only a symmetric PSF allows; the forward engines take 'wavefront')")
        if self.emissive_dmd and self.engine != "mitsuba":
            raise ParameterError("render.emissive_dmd", self.emissive_dmd,
                                 f"False with render.engine={self.engine!r} (an emissive DMD is a mode of 'mitsuba')")
        if self.rays_per_mirror is not None:
            check_int("render.rays_per_mirror", self.rays_per_mirror, low=1, high=1 << 24)

    @property
    def diffraction_model(self) -> str | None:
        """The diffraction model rendered: ``diffraction_psf``, or None without diffraction."""
        return self.diffraction_psf if self.diffraction else None

    def budget(self, name: str) -> int:
        """``spp`` or ``rays_per_mirror``, which a standalone render configuration must set itself."""
        return require_derived(f"render.{name}", getattr(self, name), "camera.quality")


def dmd_reflectance(cfg: RenderConfig, dmd: DMDConfig) -> float:
    """Fraction of the light an on-mirror sends on: mirror reflectance x window twice."""
    return cfg.mirror_reflectance * dmd.window_transmission**2


def texel_rows_per_period(dmd: DMDConfig, texels_per_pitch: int, name: str = "render.texels_per_pitch") -> int:
    """Texel rows of one period of the mirror lattice in the backward render's texture.

    The period is one row of mirrors (two, an even and an odd one, for the diamond
    layout); texels are squares of ``pitch / texels_per_pitch``, so the period must be
    a whole number of them tall (any count for rows a pitch or half a pitch apart).

    Raises
    ------
    ParameterError
        Naming ``name`` when the period is not a whole number of texels.
    """
    periods = dmd.rows_per_period
    tall = periods * dmd.row_spacing * texels_per_pitch
    if abs(tall - round(tall)) > 1e-9:
        raise ParameterError(name, texels_per_pitch, f"a count that makes {periods} rows of "
                             f"{dmd.row_spacing:g} pitch (dmd.row_spacing) a whole number of texels")
    return round(tall)
