"""LED spectrum, photon conversion, wavelength sampling and signal-level scaling."""

import math

import numpy as np
import pytest

from optics_sim.radiometry import (
    LEDConfig,
    brightest_mean,
    dmd_irradiance_w_per_mm2,
    irradiance_to_photons,
    led_radiance_w_per_mm2_sr,
    led_spectrum,
    signal_scale,
    wavelength_sampler,
)
from optics_sim.sensor import Sensor, SensorConfig
from physics._validate import ParameterError


def measured_fwhm(wavelengths, values):
    fine = np.linspace(wavelengths[0], wavelengths[-1], 200_001)
    above = fine[np.interp(fine, wavelengths, values) >= values.max() / 2]
    return above[-1] - above[0]


@pytest.mark.parametrize("peak, fwhm", [(525.0, 35.0), (600.0, 20.0)])
def test_led_spectrum_peak_fwhm_and_normalisation(peak, fwhm):
    wl, spectrum = led_spectrum(LEDConfig(peak_nm=peak, fwhm_nm=fwhm, wavelength_step_nm=0.5))
    assert np.trapezoid(spectrum, wl) == pytest.approx(1.0)
    assert wl[np.argmax(spectrum)] == pytest.approx(peak)
    assert measured_fwhm(wl, spectrum) == pytest.approx(fwhm, abs=0.1)


def test_power_radiance_and_dmd_irradiance_agree():
    led = LEDConfig(radiant_power_w=0.2, beam_area_mm2=50.0, cone_half_angle_deg=10.0)
    radiance = led_radiance_w_per_mm2_sr(led)
    assert radiance == pytest.approx(0.2 / 50.0 / (math.pi * math.sin(math.radians(10.0)) ** 2))
    assert dmd_irradiance_w_per_mm2(led) == pytest.approx(0.2 / 50.0 * math.cos(math.radians(24.0)))
    assert led_radiance_w_per_mm2_sr(LEDConfig(radiance_w_per_mm2_sr=3.0)) == 3.0


def test_irradiance_to_photons_uses_hc_over_lambda():
    # 1e-9 W/mm^2 on a 5.5 um pixel for 1 ms at 525 nm: 3.025e-17 J / 3.7838e-19 J.
    photons = irradiance_to_photons(np.full((2, 3), 1e-9), 525.0, pixel_area_mm2=30.25e-6, exposure_s=1e-3)
    np.testing.assert_allclose(photons, 79.946, rtol=1e-4)
    stack = irradiance_to_photons(np.ones((2, 1, 1)) * 1e-9, [400.0, 800.0], pixel_area_mm2=30.25e-6, exposure_s=1e-3)
    assert stack[1, 0, 0] == pytest.approx(2.0 * stack[0, 0, 0])
    with pytest.raises(ParameterError, match="wavelengths_nm"):
        irradiance_to_photons(np.ones((2, 4, 4)), 525.0, pixel_area_mm2=1.0, exposure_s=1.0)


def test_sampler_follows_led_times_qe_times_lambda():
    led = LEDConfig()
    wl, spectrum = led_spectrum(led)
    qe = np.interp(wl, [400.0, 700.0], [0.2, 0.8])
    sampler = wavelength_sampler(led, qe)
    samples = sampler.sample(np.random.default_rng(0).random(400_000))
    density = spectrum * qe * wl
    expected_mean = np.trapezoid(density * wl, wl) / np.trapezoid(density, wl)
    assert samples.mean() == pytest.approx(expected_mean, abs=0.1)
    assert np.trapezoid(sampler.pdf(wl), wl) == pytest.approx(1.0, abs=1e-3)
    assert np.all(sampler.pdf([300.0, 800.0]) == 0.0)


def test_sampler_electrons_match_the_spectral_photon_path():
    led = LEDConfig()
    cfg = SensorConfig(qe_curve_nm=(400.0, 700.0), qe_curve=((0.2, 0.8),))
    sensor = Sensor(cfg)
    wl, spectrum = led_spectrum(led)
    irradiance = np.full((4, 4), 2e-9)
    # Path 1: per-band irradiance -> photons -> QE (what a spectral renderer would pass).
    weights = spectrum * np.gradient(wl)
    photons = irradiance_to_photons(
        irradiance[None] * weights[:, None, None],
        wl,
        pixel_area_mm2=cfg.pixel_area_mm2,
        exposure_s=1e-3,
    )
    via_photons = sensor.mean_photoelectrons(photons, wavelengths_nm=wl)
    # Path 2: sampled wavelengths, band-integrated irradiance times electrons per joule.
    sampler = wavelength_sampler(led, lambda w: sensor.quantum_efficiency(w)[0])
    via_sampler = sampler.electrons(irradiance, pixel_area_mm2=cfg.pixel_area_mm2, exposure_s=1e-3)
    np.testing.assert_allclose(via_sampler, via_photons, rtol=2e-3)


def test_signal_scale_sets_the_brightest_pixels():
    image = np.random.default_rng(1).gamma(2.0, 10.0, (100, 100))
    scale = signal_scale(image, 6750.0)
    assert brightest_mean(image * scale, choose_sigma_px=2.0) == pytest.approx(6750.0)
    assert brightest_mean(np.arange(1000.0), top_fraction=0.01) == pytest.approx(994.5)
    with pytest.raises(ParameterError, match="mean_e"):
        signal_scale(np.zeros((4, 4)), 100.0)


def test_the_signal_level_of_a_noisy_render_is_its_expected_images():
    """Monte-Carlo noise must not choose the brightest pixels: chosen on the image smoothed
    over 2 px, 10 % noise per pixel moves their mean by under 5 % even on a flat ridge, the
    worst case (chosen on the noisy image itself they overstate it by about a fifth)."""
    rows, cols = np.mgrid[:120, :160]
    expected = np.exp(-((rows - 60.0) ** 2) / (2 * 25.0**2)) * (cols > 20) * (cols < 140) + 0.05
    level = brightest_mean(expected)
    for seed in range(3):
        noisy = expected * (1 + 0.1 * np.random.default_rng(seed).standard_normal(expected.shape))
        assert signal_scale(noisy, 1.0) * level == pytest.approx(1.0, abs=0.05)
        assert signal_scale(noisy, 1.0, choose_sigma_px=0.0) * level < 0.9
    with pytest.raises(ParameterError, match="choose_sigma_px"):
        brightest_mean(expected, choose_sigma_px=-1.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"fwhm_nm": -5.0}, "fwhm_nm"),
        ({"peak_nm": 900.0}, "wavelength_max_nm"),
        ({"incidence_deg": 95.0}, "incidence_deg"),
    ],
)
def test_bad_led_parameters(kwargs, name):
    with pytest.raises(ParameterError) as err:
        LEDConfig(**kwargs)
    assert err.value.name == name
