"""What share of the LED's light the bench carries to the sensor, factor by factor.

The render traces geometry: the LED's radiance, the mirrors' outlines (their fill of
the DMD) and the relay's acceptance and vignetting. The rest of the optical efficiency
is a factor on the radiance, gathered here once per bench so that every engine applies
the same one:

- on the DMD, the mirrors' reflectance (``render.mirror_reflectance``) and its window,
  passed twice (``bench.dmd.window_transmission``): :func:`~optics_sim.render.config.dmd_reflectance`;
- the DMD as a grating: diffraction over ray optics for the rendered LED, which fills
  the relay's acceptance from an extended rectangle
  (:func:`~optics_sim.optics.grating.extended_source_share`, for the DMD centre; 24
  samples across the acceptance give it to 1e-4);
- the relay's surfaces, its glass and its galvo mirror (:func:`~optics_sim.optics.coatings.relay_transmission`).

The grating's share and the relay's transmission depend on the wavelength: over the
default LED's band the share swings between 0.86 and 1.04 as the diffraction orders move
across the pupil (standard deviation 0.060 over the spectrum), the transmission rises from
0.916 at 470 nm to 0.943 at 580 nm. Both are the means over the photoelectrons' spectrum
(:func:`~optics_sim.radiometry.wavelength_sampler`, the LED x the sensor's QE), at
:data:`SPECTRAL_SAMPLES` of its quantiles: for the default bench (a 32 x 32 region) the
share's mean is 0.9436 at 8 (0.9383 at 40), where the design wavelength alone gave 0.8994;
and a 470 nm LED rendered 2.3 % too bright, a 450 nm one about 22 %.
"""

from __future__ import annotations

import dataclasses
import functools
import math

from ..optics.bench import BenchConfig
from ..optics.coatings import relay_transmission
from ..optics.grating import extended_source_share
from ..radiometry import LEDConfig, led_radiance_w_per_mm2_sr, wavelength_sampler
from .config import RenderConfig, dmd_reflectance
from .scene import from_led, led_azimuth_rad


@dataclasses.dataclass(frozen=True)
class Throughput:
    """The factors of the optical efficiency that the render's geometry leaves out (each in [0, 1]).

    Attributes
    ----------
    dmd : float
        Mirror reflectance x window transmission squared.
    grating : float
        Diffraction over ray optics: the share of the light that ray optics sends into the
        relay that its diffraction orders still send there.
    lenses : float
        Product of ``1 - R`` over the relay's surfaces, times its glass's internal transmittance.
    galvo : float
        The galvo mirror's reflectance.
    """

    dmd: float
    grating: float
    lenses: float
    galvo: float

    @property
    def after_dmd(self) -> float:
        """What follows the DMD's reflection: grating x lenses x galvo."""
        return self.grating * self.lenses * self.galvo

    @property
    def total(self) -> float:
        """The factor on the LED's radiance: ``dmd x after_dmd``."""
        return self.dmd * self.after_dmd

    def lit_radiance_w_per_mm2_sr(self, led: LEDConfig) -> float:
        """What a fully lit mirror sends into the relay as the render counts it: the LED's
        radiance (W / mm^2 / sr) times :attr:`total`."""
        return float(led_radiance_w_per_mm2_sr(led) * self.total)


#: Quantiles of the photoelectrons' spectrum that the wavelength-dependent factors are averaged at.
SPECTRAL_SAMPLES = 8


def throughput(bench: BenchConfig, cfg: RenderConfig, tracer, *, sampler=None) -> Throughput:
    """The :class:`Throughput` of ``bench`` rendered with ``cfg``; ``tracer`` (its relay) gives the acceptance.

    ``sampler``: the render's :func:`~optics_sim.radiometry.wavelength_sampler` (the LED x
    the sensor's QE), which weights the spectral means; None: the LED's photon number.
    """
    import numpy as np
    from drjit.llvm.ad import Array2f, Float

    sampler = wavelength_sampler(cfg.led) if sampler is None else sampler
    wavelengths = sampler.sample((np.arange(SPECTRAL_SAMPLES) + 0.5) / SPECTRAL_SAMPLES)
    relay = [relay_transmission(bench, float(wl)) for wl in wavelengths]
    _, _, area = tracer.source_slopes(Array2f(Float(0.0), Float(0.0)), Array2f(Float(0.5), Float(0.5)), Float(0.0))
    slope = math.sqrt(float(area) / math.pi)
    grating = float(np.mean([_grating_share(bench, cfg, slope, round(float(wl), 6)) for wl in wavelengths]))
    return Throughput(dmd_reflectance(cfg, bench.dmd), grating, float(np.mean([r["lenses"] for r in relay])),
                      float(np.mean([r["galvo"] for r in relay])))


@functools.lru_cache(maxsize=128)
def _grating_share(bench: BenchConfig, cfg: RenderConfig, acceptance_slope: float, wavelength_nm: float) -> float:
    mirrors = bench.dmd.native()
    share = extended_source_share(mirrors, wavelength_nm, lambda d: from_led(bench, cfg, d),
                                  led_azimuth_rad(mirrors.layout), acceptance_slope, pupil_samples=24)
    return share["ratio"]
