"""The CMV4000 sensor model: response, fixed patterns, noise, limits, CFA, writers."""

import json

import imageio.v3 as iio
import numpy as np
import pytest

from optics_sim.config import from_dict, to_dict
from optics_sim.io import read_exr
from optics_sim.sensor import Sensor, SensorConfig, to_raw16, write_frame_exr, write_raw16
from physics._validate import ParameterError


def test_defaults_are_the_datasheet_figures():
    cfg = SensorConfig()
    assert cfg.pitch_um == 5.5 and cfg.full_well_e == 13_500 and cfg.read_noise_e == 13
    assert cfg.dark_current_e_per_s == 125 and cfg.dark_doubling_temp_c == 6.5
    # 0.075 DN/e- at 10 bit becomes 0.3 DN/e- at 12 bit.
    assert cfg.system_gain_dn_per_e == pytest.approx(0.3)
    assert SensorConfig(adc_bits=10, analog_gain=2.0).system_gain_dn_per_e == pytest.approx(0.15)


@pytest.mark.parametrize(
    "field, value",
    [
        ("adc_bits", 7),
        ("adc_bits", 17),
        ("cfa", "RGBW"),
        ("full_well_e", -1.0),
        ("qe", 1.5),
        ("prnu_rms", -0.1),
    ],
)
def test_bad_parameters_name_themselves(field, value):
    with pytest.raises(ParameterError) as err:
        SensorConfig(**{field: value})
    assert err.value.name == field


def test_qe_curve_rows_must_match_the_cfa():
    with pytest.raises(ParameterError, match="qe_curve"):
        SensorConfig(qe_curve_nm=(400.0, 700.0), qe_curve=((0.5, 0.5),), cfa="GBRG")


def test_config_round_trips_through_dicts():
    cfg = SensorConfig(
        cfa="RGGB",
        qe_curve_nm=(400.0, 600.0),
        qe_curve=((0.1, 0.2), (0.5, 0.4), (0.3, 0.1)),
        adc_bits=10,
    )
    assert from_dict(SensorConfig, to_dict(cfg)) == cfg


def test_mean_response_follows_qe_gain_and_offset():
    cfg = SensorConfig(prnu_rms=0.0, dsnu_rms_e_per_s=0.0)
    frame = Sensor(cfg).expose(np.full((64, 64), 5000.0), exposure_s=0.01, rng=3)
    expected_e = 5000.0 * cfg.qe + cfg.dark_current_e_per_s * 0.01
    assert frame.electrons.mean() == pytest.approx(expected_e, rel=0.005)
    assert frame.dn.mean() == pytest.approx(cfg.system_gain_dn_per_e * expected_e + cfg.offset_dn, rel=0.005)
    # Shot noise: the electron variance equals the mean (Poisson).
    assert frame.electrons.var() == pytest.approx(expected_e, rel=0.1)


def test_fixed_patterns_depend_on_seed_and_array_position_only():
    sensor = Sensor(SensorConfig(seed=7))
    big = sensor.prnu_gain((64, 64), (100, 200))
    small = sensor.prnu_gain((16, 8), (110, 230))
    np.testing.assert_array_equal(small, big[10:26, 30:38])
    again = Sensor(SensorConfig(seed=7)).dark_rate_e_per_s((16, 8), (110, 230))
    np.testing.assert_array_equal(again, sensor.dark_rate_e_per_s((16, 8), (110, 230)))
    other = Sensor(SensorConfig(seed=8)).prnu_gain((64, 64), (100, 200))
    assert not np.allclose(other, big)


def test_fixed_pattern_amplitudes():
    cfg = SensorConfig()
    sensor = Sensor(cfg)
    prnu = sensor.prnu_gain((128, 128))
    dark = sensor.dark_rate_e_per_s((128, 128))
    assert prnu.std() == pytest.approx(cfg.prnu_rms, rel=0.05)
    assert dark.std() == pytest.approx(cfg.dsnu_rms_e_per_s, rel=0.05)
    assert dark.mean() == pytest.approx(cfg.dark_current_e_per_s, rel=0.02)


def test_dark_current_doubles_every_doubling_temperature():
    base = Sensor(SensorConfig()).dark_rate_e_per_s((32, 32))
    warm = Sensor(SensorConfig(temperature_c=25.0 + 6.5)).dark_rate_e_per_s((32, 32))
    np.testing.assert_allclose(warm, 2.0 * base)


def test_temporal_noise_comes_from_the_given_generator():
    sensor = Sensor()
    photons = np.full((32, 32), 1000.0)
    a = sensor.expose(photons, exposure_s=1e-3, rng=np.random.default_rng(5))
    b = sensor.expose(photons, exposure_s=1e-3, rng=np.random.default_rng(5))
    c = sensor.expose(photons, exposure_s=1e-3, rng=6)
    np.testing.assert_array_equal(a.dn, b.dn)
    assert not np.array_equal(a.dn, c.dn)
    assert c.noise_seed == 6 and a.noise_seed is None
    with pytest.raises(ParameterError, match="rng"):
        sensor.expose(photons, exposure_s=1e-3, rng=None)


@pytest.mark.parametrize(("render_variance", "expected"), [(0.0, 1000.0), (400.0, 1000.0), (1000.0, 1000.0),
                                                        (2500.0, 2500.0)])
def test_a_renders_variance_is_counted_as_shot_noise(render_variance, expected):
    """A noisy estimate of the signal gets only the missing shot noise: the electrons keep the
    mean, and their variance is the signal's (Poisson) unless the render's alone is larger."""
    sensor = Sensor(SensorConfig(prnu_rms=0.0, dsnu_rms_e_per_s=0.0, dark_current_e_per_s=0.0))
    rng = np.random.default_rng(3)
    rendered = 1000.0 + np.sqrt(render_variance) * rng.standard_normal((256, 256))
    frame = sensor.expose_electrons(rendered, exposure_s=1e-4, rng=4,
                                    render_variance_e=np.full(rendered.shape, render_variance))
    assert frame.electrons.mean() == pytest.approx(1000.0, rel=2e-3)
    assert frame.electrons.var() == pytest.approx(expected, rel=0.03)
    with pytest.raises(ParameterError, match="render_variance_e"):
        sensor.expose_electrons(rendered, exposure_s=1e-4, rng=4, render_variance_e=np.ones((3, 3)))


def test_full_well_clips_before_the_12_bit_adc():
    cfg = SensorConfig()
    from scipy.stats import norm

    frame = Sensor(cfg).expose(np.full((128, 128), 1e6), exposure_s=1e-3, rng=0)
    assert frame.electrons.max() == cfg.full_well_e and frame.electrons.min() == cfg.full_well_e
    level = cfg.system_gain_dn_per_e * cfg.full_well_e + cfg.offset_dn
    assert level < cfg.dn_max
    # The read noise's upper tail is clipped at the ADC's maximum: E[min(X, c)] of a normal X.
    sigma = cfg.system_gain_dn_per_e * cfg.read_noise_e
    a = (cfg.dn_max + 0.5 - level) / sigma
    expected = level - sigma * (norm.pdf(a) - a * norm.sf(a))
    assert frame.dn.mean() == pytest.approx(expected, abs=0.1)


def test_adc_clips_at_its_maximum_at_10_bit():
    cfg = SensorConfig(adc_bits=10)
    frame = Sensor(cfg).expose(np.full((32, 32), 1e6), exposure_s=1e-3, rng=0)
    assert np.all(frame.dn == 1023)
    low = Sensor(SensorConfig(offset_dn=0.0)).expose(np.zeros((32, 32)), exposure_s=0.0, rng=0)
    assert low.dn.min() == 0  # negative read noise is clipped, not wrapped round


def test_quantisation_gives_integer_levels():
    cfg = SensorConfig(
        read_noise_e=0.0,
        dark_current_e_per_s=0.0,
        dsnu_rms_e_per_s=0.0,
        prnu_rms=0.0,
        offset_dn=10.4,
        adc_bits=8,
    )
    sensor = Sensor(cfg)
    assert np.all(sensor.expose(np.zeros((16, 16)), exposure_s=1.0, rng=0).dn == 10)
    # Without noise, electrons map to round(K e + offset): one DN step is 1 / K electrons.
    electrons = np.array([[0.0, 1 / cfg.system_gain_dn_per_e, 2.6 / cfg.system_gain_dn_per_e]])
    np.testing.assert_array_equal(sensor.electrons_to_dn(electrons, rng=0), [[10, 11, 13]])
    assert sensor.electrons_to_dn(electrons, rng=0).dtype == np.uint16


@pytest.mark.parametrize("pattern", ["GBRG", "RGGB", "GRBG", "BGGR"])
def test_bayer_channel_map_reads_the_pattern_row_wise(pattern):
    sensor = Sensor(SensorConfig(cfa=pattern))
    channels = sensor.channel_map((4, 4), (0, 0))
    letters = "".join("RGB"[c] for c in channels[:2, :2].ravel())
    assert letters == pattern
    shifted = sensor.channel_map((2, 2), (0, 1))
    np.testing.assert_array_equal(shifted, channels[:2, 1:3])


def test_bayer_pixels_get_their_channel_qe():
    cfg = SensorConfig(cfa="GBRG")
    mean = Sensor(cfg).mean_photoelectrons(np.full((4, 4), 1000.0), origin_px=(0, 0))
    r, g, b = (1000.0 * q for q in cfg.cfa_qe)
    np.testing.assert_allclose(mean[:2, :2], [[g, b], [r, g]])


def test_spectral_photon_stack_uses_the_qe_curve():
    cfg = SensorConfig(qe_curve_nm=(400.0, 600.0), qe_curve=((0.2, 0.6),), fill_factor=0.5)
    sensor = Sensor(cfg)
    photons = np.stack([np.full((8, 8), 100.0), np.full((8, 8), 300.0)])
    mean = sensor.mean_photoelectrons(photons, wavelengths_nm=[450.0, 550.0])
    np.testing.assert_allclose(mean, 0.5 * (0.3 * 100.0 + 0.5 * 300.0))
    with pytest.raises(ParameterError, match="wavelengths_nm"):
        sensor.mean_photoelectrons(photons)


def test_roi_must_fit_on_the_array():
    with pytest.raises(ParameterError, match="origin_px"):
        Sensor().expose(np.zeros((16, 16)), exposure_s=1e-3, rng=0, origin_px=(2040, 0))


def test_writers_store_dn_and_metadata(tmp_path):
    cfg = SensorConfig(adc_bits=12)
    frame = Sensor(cfg).expose(np.full((24, 40), 3000.0), exposure_s=2e-3, rng=11)
    for suffix in (".png", ".tiff"):
        path = write_raw16(tmp_path / f"raw{suffix}", frame, cfg)
        np.testing.assert_array_equal(iio.imread(path), frame.dn)
    left = write_raw16(tmp_path / "left.png", frame, cfg, left_aligned=True)
    np.testing.assert_array_equal(iio.imread(left), frame.dn.astype(np.uint16) << 4)
    exr, js = write_frame_exr(tmp_path / "frame.exr", frame, cfg)
    channels, header = read_exr(exr)
    np.testing.assert_array_equal(channels["dn"], frame.dn)
    np.testing.assert_array_equal(channels["electrons"], frame.electrons)
    assert json.loads(header["sensor_config"]) == to_dict(cfg)
    meta = json.loads(js.read_text())
    assert meta["noise_seed"] == 11 and meta["exposure_s"] == 2e-3 and "dn" in meta["units"]


def test_raw16_rejects_values_beyond_the_bit_depth():
    with pytest.raises(ParameterError, match="dn"):
        to_raw16(np.array([[1024]]), 10)


def test_poisson_quantile_is_scipys_inverse_cdf():
    from scipy.stats import poisson

    from optics_sim.sensor.model import poisson_quantile

    rng = np.random.default_rng(5)
    mean = np.concatenate([np.zeros(50), rng.random(200) * 2, rng.random(200) * 40, rng.random(200) * 5e4, [1e9] * 50])
    u = rng.random(mean.shape)
    np.testing.assert_array_equal(poisson_quantile(u, mean), poisson.ppf(u, mean))
    # a generator's 0.0 gave NaN electrons; the ends of the 53-bit grid are finite counts
    ends = poisson_quantile(np.array([0.0, 1.0 - 2.0**-53]), np.array([5.0, 5.0]))
    assert np.all(np.isfinite(ends)) and ends[0] == 0.0


def test_a_last_digit_change_of_one_mean_changes_at_most_that_pixel():
    """Parallel sums in the render differ in their last digits between runs (a dark pixel may get
    1e-12 instead of 0); the noise must not amplify them. numpy's Poisson sampler draws no uniform
    for a zero mean, so such a change shifted the noise of every later pixel."""
    sensor = Sensor(SensorConfig(dark_current_e_per_s=0.0, dsnu_rms_e_per_s=0.0))
    mean = np.random.default_rng(1).random((60, 80)) * 3000
    mean[:, :10] = 0.0
    nudged = mean.copy()
    nudged[5, 7] = 1e-12
    a = sensor.expose_electrons(mean, exposure_s=1e-3, rng=3).dn
    b = sensor.expose_electrons(nudged, exposure_s=1e-3, rng=3).dn
    changed = np.argwhere(a != b)
    assert len(changed) == 0 or (len(changed) == 1 and tuple(changed[0]) == (5, 7))


def test_bayer_channels_follow_the_pattern_and_the_roi_origin():
    from optics_sim.sensor.model import SENSOR_PRESETS, bayer_channels, sensor_preset

    gbrg = bayer_channels("GBRG", (2, 3))
    np.testing.assert_array_equal(gbrg, [[1, 2, 1], [0, 1, 0]])
    np.testing.assert_array_equal(bayer_channels("GBRG", (2, 2), (1, 1)), [[1, 0], [2, 1]])
    assert not bayer_channels("none", (3, 3)).any()
    assert sensor_preset("cmv4000-colour").cfa == "GBRG" and sensor_preset("cmv4000-mono").cfa == "none"
    assert set(SENSOR_PRESETS) == {"cmv4000-mono", "cmv4000-colour"}
    with pytest.raises(ParameterError, match="camera preset"):
        sensor_preset("cmv4000")


def test_bad_wavelengths_and_a_scalar_cfa_qe_are_refused_by_name():
    """NaN wavelengths were ignored by a flat QE (or named mean_e after interpolating a curve);
    a scalar cfa_qe raised a bare TypeError."""
    with pytest.raises(ParameterError, match="wavelengths_nm"):
        Sensor(SensorConfig()).quantum_efficiency([float("nan")])
    with pytest.raises(ParameterError, match="wavelengths_nm"):
        Sensor(SensorConfig()).quantum_efficiency([-5.0])
    with pytest.raises(ParameterError, match="cfa_qe=0.5"):
        SensorConfig(cfa_qe=0.5)


def test_a_bayer_sensors_flat_qe_holds_for_the_green_led_only():
    """At 630 nm the flat cfa_qe gave red pixels 0.06 of their light; a real one takes 0.4-0.5."""
    from optics_sim.bench import BenchSetup, effective_setup
    from optics_sim.optics.bench import BenchConfig
    from optics_sim.radiometry import LEDConfig
    from optics_sim.render.config import RenderConfig

    red = BenchSetup(sensor=SensorConfig(cfa="GBRG"), render=RenderConfig(led=LEDConfig(peak_nm=630.0)),
                     bench=BenchConfig(band_nm=(600.0, 660.0), design_wavelength_nm=630.0))
    with pytest.raises(ParameterError, match="sensor.cfa_qe.*render.led.peak_nm = 630.*qe_curve"):
        effective_setup(red, (32, 32), 4, validate_only=True)
    mono = BenchSetup(render=red.render, bench=red.bench)
    assert effective_setup(mono, (32, 32), 4, validate_only=True).sensor.cfa == "none"
