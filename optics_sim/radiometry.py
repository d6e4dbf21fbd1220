"""LED spectrum and radiometry: from the LED to photons (or photoelectrons) per pixel.

Chain: LED radiant power (or radiance) -> irradiance on the DMD -> [DMD, relay
transmission, vignetting: the renderer] -> sensor-plane irradiance in W/mm^2 ->
photons per pixel per exposure ``E * pixel_area * exposure_s * lambda / (h c)``.

The LED spectrum is colour-science's single-LED model (Ohno 2005,
``colour.sd_single_led``): ``g = exp(-((l - l0) / w)^2)``, ``S = (g + 2 g^5) / 3``.
Its width parameter ``w`` is not the FWHM; :func:`led_spectrum` picks ``w`` so that
the spectrum's FWHM is ``LEDConfig.fwhm_nm``.

Two ways to set the signal level:

* physical: from the LED power through the rendered irradiance (this module's
  conversions);
* prescribed: :func:`signal_scale` scales an image of expected photoelectrons so
  that the mean of its brightest ``top_fraction`` of pixels (chosen on the image smoothed
  over 2 pixels) is a target number of photoelectrons (e.g. half the full well); the same factor applies
  to the LED power.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from physics._validate import ParameterError, check_array, check_positive, check_range

PLANCK_J_S = 6.62607015e-34
LIGHT_SPEED_M_PER_S = 299_792_458.0
HC_J_NM = PLANCK_J_S * LIGHT_SPEED_M_PER_S * 1e9  # photon energy = HC_J_NM / lambda_nm


@dataclass(frozen=True)
class LEDConfig:
    """The illumination (Luminus CBT-90-G; spectrum *assumed*, see bench facts).

    Parameters
    ----------
    peak_nm : float
        Peak wavelength in nm.
    fwhm_nm : float
        Full width at half maximum of the spectrum in nm.
    radiant_power_w : float
        Radiant power of the beam reaching the DMD, in W (*assumed*).
    beam_area_mm2 : float
        Cross-section of that beam perpendicular to its axis, in mm^2 (*assumed*).
    cone_half_angle_deg : float
        Half-angle of the illumination cone at the DMD in degrees (*assumed*): wide enough
        that the relay's acceptance (4.4 degrees on the object side) and the diffraction
        orders that reach it are lit. The render's LED covers this cone and no more
        (its radiance was the power over a 5-degree cone while it covered 10, so the
        light that the DMD's diffraction brings into the relay came from directions the
        LED did not emit: 18 % too much with ``camera.signal_e = 0``).
    radiance_w_per_mm2_sr : float or None
        Band-integrated radiance of the illumination; when set it replaces
        ``radiant_power_w`` (and ``beam_area_mm2`` is not used).
    incidence_deg : float
        Angle between the beam axis and the DMD normal (24 deg on the bench).
    wavelength_min_nm, wavelength_max_nm, wavelength_step_nm : float
        Grid of the tabulated spectrum in nm.
    """

    peak_nm: float = 525.0
    fwhm_nm: float = 35.0
    radiant_power_w: float = 0.1
    beam_area_mm2: float = 100.0
    cone_half_angle_deg: float = 10.0
    radiance_w_per_mm2_sr: float | None = None
    incidence_deg: float = 24.0
    wavelength_min_nm: float = 400.0
    wavelength_max_nm: float = 700.0
    wavelength_step_nm: float = 1.0

    def __post_init__(self):
        check_positive("peak_nm", self.peak_nm)
        check_positive("fwhm_nm", self.fwhm_nm)
        # 0 W failed inside the render (as an unknown Mitsuba plugin); a dark frame is the sensor's, not the LED's
        check_positive("radiant_power_w", self.radiant_power_w)
        check_positive("beam_area_mm2", self.beam_area_mm2)
        check_range("cone_half_angle_deg", self.cone_half_angle_deg, 0.1, 45.0)
        if self.radiance_w_per_mm2_sr is not None:
            check_positive("radiance_w_per_mm2_sr", self.radiance_w_per_mm2_sr)
        check_range("incidence_deg", self.incidence_deg, 0.0, 89.9)
        check_positive("wavelength_min_nm", self.wavelength_min_nm)
        check_positive("wavelength_step_nm", self.wavelength_step_nm)
        if not self.wavelength_min_nm < self.peak_nm < self.wavelength_max_nm:
            raise ParameterError(
                "wavelength_max_nm",
                (self.wavelength_min_nm, self.wavelength_max_nm),
                f"the spectrum grid must contain peak_nm={self.peak_nm}",
            )

    @property
    def cone_solid_angle_sr(self) -> float:
        """Projected solid angle of the illumination cone, ``pi sin^2(alpha)``, in sr."""
        return math.pi * math.sin(math.radians(self.cone_half_angle_deg)) ** 2


@cache
def _ohno_fwhm_per_width() -> float:
    # FWHM / w of (g + 2 g^5) / 3 with g = exp(-x^2): solve g + 2 g^5 = 1.5 for g.
    from scipy.optimize import brentq

    g = brentq(lambda g: g + 2 * g**5 - 1.5, 0.5, 1.0)
    return 2.0 * math.sqrt(-math.log(g))


def led_spectrum(config: LEDConfig) -> tuple[np.ndarray, np.ndarray]:
    """Return the LED's relative spectral power on its grid, normalised to unit area.

    Returns
    -------
    wavelengths_nm : (N,) ndarray
    spectrum_per_nm : (N,) ndarray
        Spectral power per nm with ``trapz(spectrum, wavelengths) == 1``.
    """
    import colour

    shape = colour.SpectralShape(config.wavelength_min_nm, config.wavelength_max_nm, config.wavelength_step_nm)
    sd = colour.sd_single_led(config.peak_nm, shape=shape, half_spectral_width=config.fwhm_nm / _ohno_fwhm_per_width())
    wavelengths, values = np.asarray(sd.wavelengths, float), np.asarray(sd.values, float)
    return wavelengths, values / np.trapezoid(values, wavelengths)


def led_radiance_w_per_mm2_sr(config: LEDConfig) -> float:
    """Band-integrated radiance of the illumination at the DMD in W / (mm^2 sr).

    From the power: the beam's irradiance ``P / A`` across its cross-section equals
    ``L * pi sin^2(alpha)`` for a uniform cone of half-angle alpha.
    """
    if config.radiance_w_per_mm2_sr is not None:
        return float(config.radiance_w_per_mm2_sr)
    return config.radiant_power_w / config.beam_area_mm2 / config.cone_solid_angle_sr


def dmd_irradiance_w_per_mm2(config: LEDConfig) -> float:
    """Irradiance on the DMD plane in W/mm^2: ``L * pi sin^2(alpha) * cos(incidence)``."""
    return led_radiance_w_per_mm2_sr(config) * config.cone_solid_angle_sr * math.cos(math.radians(config.incidence_deg))


def photon_energy_j(wavelengths_nm) -> np.ndarray:
    """Energy of one photon, ``h c / lambda``, in joules."""
    return HC_J_NM / np.asarray(wavelengths_nm, dtype=float)


def irradiance_to_photons(
    irradiance_w_per_mm2, wavelengths_nm, *, pixel_area_mm2: float, exposure_s: float
) -> np.ndarray:
    """Convert sensor-plane irradiance to photons per pixel per exposure.

    Parameters
    ----------
    irradiance_w_per_mm2 : (H, W) or (B, H, W) array_like
        Irradiance in W/mm^2, one image per wavelength band (band-integrated).
    wavelengths_nm : float or (B,) array_like
        Wavelength of the image or of each band, in nm.
    pixel_area_mm2 : float
        Pixel area in mm^2 (``SensorConfig.pixel_area_mm2``).
    exposure_s : float
        Integration time of this irradiance in seconds.

    Returns
    -------
    ndarray
        Photons per pixel, the shape of ``irradiance_w_per_mm2``.
    """
    irradiance = check_array("irradiance_w_per_mm2", irradiance_w_per_mm2, ndim=(2, 3)).astype(float)
    area = check_positive("pixel_area_mm2", pixel_area_mm2)
    exposure_s = check_positive("exposure_s", exposure_s, allow_zero=True)
    wl = np.atleast_1d(np.asarray(wavelengths_nm, dtype=float))
    bands = 1 if irradiance.ndim == 2 else irradiance.shape[0]
    if wl.size != bands or np.any(wl <= 0):
        raise ParameterError("wavelengths_nm", wavelengths_nm, f"expected {bands} positive wavelength(s) in nm")
    energy = photon_energy_j(wl).reshape((bands, 1, 1) if irradiance.ndim == 3 else ())
    return irradiance * area * exposure_s / energy


@dataclass(frozen=True)
class WavelengthSampler:
    """Inverse-CDF sampler of wavelengths with density proportional to ``S(l) QE(l) l``.

    ``S`` is the normalised LED energy spectrum, ``QE`` the sensor's effective QE
    (1 when none is given) and the factor ``l`` converts energy to photon number,
    so the samples follow the spectrum of the photoelectrons. A renderer that traces
    each sample at its wavelength with the band-integrated LED radiance and averages
    the sensor irradiance E over samples gets the photoelectrons of a pixel as
    ``E * pixel_area_mm2 * exposure_s * electrons_per_joule`` (see :meth:`electrons`),
    to pass to :meth:`optics_sim.sensor.Sensor.expose_electrons`.

    Attributes
    ----------
    wavelengths_nm : (N,) ndarray
        Grid in nm.
    cdf : (N,) ndarray
        Cumulative distribution on the grid, from 0 to 1 (piecewise-linear, i.e. a
        piecewise-constant density between grid points).
    electrons_per_joule : float
        ``integral S(l) QE(l) l / (h c) dl``: photoelectrons per joule of LED energy.
    """

    wavelengths_nm: np.ndarray
    cdf: np.ndarray
    electrons_per_joule: float

    def sample(self, u) -> np.ndarray:
        """Map uniform samples ``u`` in [0, 1) to wavelengths in nm (same shape)."""
        return np.interp(np.asarray(u, dtype=float), self.cdf, self.wavelengths_nm)

    def pdf(self, wavelengths_nm) -> np.ndarray:
        """Density of :meth:`sample` in 1/nm at ``wavelengths_nm`` (0 outside the grid)."""
        wl = np.asarray(wavelengths_nm, dtype=float)
        density = np.diff(self.cdf) / np.diff(self.wavelengths_nm)
        index = np.clip(np.searchsorted(self.wavelengths_nm, wl, side="right") - 1, 0, density.size - 1)
        inside = (wl >= self.wavelengths_nm[0]) & (wl <= self.wavelengths_nm[-1])
        return np.where(inside, density[index], 0.0)

    def electrons(self, irradiance_w_per_mm2, *, pixel_area_mm2: float, exposure_s: float) -> np.ndarray:
        """Photoelectrons per pixel from the sample-averaged irradiance (W/mm^2), same shape."""
        area = check_positive("pixel_area_mm2", pixel_area_mm2)
        exposure_s = check_positive("exposure_s", exposure_s, allow_zero=True)
        return np.asarray(irradiance_w_per_mm2, dtype=float) * area * exposure_s * self.electrons_per_joule


def wavelength_sampler(config: LEDConfig, qe=None) -> WavelengthSampler:
    """Build the sampler of LED x QE photoelectron wavelengths.

    Parameters
    ----------
    config : LEDConfig
        The LED.
    qe : callable or (N,) array_like, optional
        Effective QE: a function of wavelength in nm, or values on the LED grid
        (``led_spectrum(config)[0]``). For example
        ``lambda wl: sensor.quantum_efficiency(wl)[0]`` (channel 0; channel 1 for the
        green pixels of a Bayer sensor). None samples photon number only.

    Returns
    -------
    WavelengthSampler
    """
    wl, spectrum = led_spectrum(config)
    if qe is None:
        efficiency = np.ones_like(wl)
    elif callable(qe):
        efficiency = np.broadcast_to(np.asarray(qe(wl), dtype=float), wl.shape)
    else:
        efficiency = np.asarray(qe, dtype=float)
        if efficiency.shape != wl.shape:
            raise ParameterError("qe", qe, f"expected {wl.size} values on the LED wavelength grid")
    if np.any(efficiency < 0) or not np.any(efficiency > 0):
        raise ParameterError("qe", qe, "QE must be >= 0 and positive somewhere on the LED spectrum")
    density = spectrum * efficiency * wl
    steps = 0.5 * (density[1:] + density[:-1]) * np.diff(wl)
    cdf = np.concatenate([[0.0], np.cumsum(steps)])
    return WavelengthSampler(wl, cdf / cdf[-1], float(cdf[-1] / HC_J_NM))


def brightest_mean(image, *, top_fraction: float = 0.01, choose_sigma_px: float = 0.0) -> float:
    """Mean of the brightest ``top_fraction`` of the pixels (at least one pixel).

    Parameters
    ----------
    image : array_like
        Pixel values; (rows, cols) when ``choose_sigma_px > 0``.
    top_fraction : float
        Fraction of the pixels averaged.
    choose_sigma_px : float
        Choose the brightest on the image smoothed by a Gaussian of this standard deviation
        (pixels), then average their own values; 0: choose on the image itself.
    """
    values = check_array("image", image, ndim=(1, 2, 3)).astype(float)
    top_fraction = check_range("top_fraction", top_fraction, 1e-9, 1.0)
    choose_sigma_px = check_range("choose_sigma_px", choose_sigma_px, 0.0, 1e3)
    chooser = values
    if choose_sigma_px > 0:
        from scipy import ndimage

        chooser = ndimage.gaussian_filter(check_array("image", values, ndim=2), choose_sigma_px, mode="nearest")
    values, chooser = values.ravel(), chooser.ravel()
    count = max(1, int(round(top_fraction * values.size)))
    return float(values[np.argpartition(chooser, values.size - count)[values.size - count :]].mean())


def signal_scale(mean_e, target_e: float, *, top_fraction: float = 0.01, choose_sigma_px: float = 2.0) -> float:
    """Factor that makes the brightest ``top_fraction`` of pixels average ``target_e``.

    Parameters
    ----------
    mean_e : array_like
        Expected photoelectrons per pixel (``Sensor.mean_photoelectrons`` or
        :meth:`WavelengthSampler.electrons`) at some reference LED power.
    target_e : float
        Wanted mean of the brightest pixels, in photoelectrons.
    top_fraction : float
        Fraction of pixels that count as the brightest (default the top 1 %).
    choose_sigma_px : float
        The brightest pixels are chosen on ``mean_e`` smoothed by a Gaussian of this many
        pixels (:func:`brightest_mean`): a noisy render's brightest pixels are those whose
        noise is high, which overstate the level (``benchmarks/signal_level.py``).

    Returns
    -------
    float
        Multiply the photon (or electron) image, or equivalently the LED power, by it.
    """
    target_e = check_positive("target_e", target_e)
    bright = brightest_mean(mean_e, top_fraction=top_fraction, choose_sigma_px=choose_sigma_px)
    if bright <= 0:
        raise ParameterError("mean_e", mean_e, "the image has no signal to scale")
    return target_e / bright
