"""EMVA 1288 photon transfer on simulated flat fields recovers the configured sensor."""

import re

import numpy as np
import pytest

from optics_sim.sensor import Sensor, SensorConfig
from optics_sim.sensor.photon_transfer import (
    analyse_dark_current,
    analyse_photon_transfer,
    pair_statistics,
    simulate_dark_pairs,
    simulate_flat_pairs,
)
from physics._validate import ParameterError

PHOTONS = np.linspace(0.0, 30_000.0, 25)[1:]


def photon_transfer(cfg, seed=1):
    sensor = Sensor(cfg)
    bright = simulate_flat_pairs(sensor, PHOTONS, exposure_s=1e-3, rng=seed)
    dark = simulate_flat_pairs(sensor, [0.0], exposure_s=1e-3, rng=seed + 100)[0]
    return analyse_photon_transfer(bright, dark, photons=PHOTONS), bright


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"adc_bits": 10},
        {"analog_gain": 2.0, "read_noise_e": 6.0},
        {"adc_bits": 14, "offset_dn": 200.0},
    ],
)
def test_gain_read_noise_and_qe_within_5_percent(changes):
    cfg = SensorConfig(**changes)
    result, _ = photon_transfer(cfg)
    assert result.system_gain_dn_per_e == pytest.approx(cfg.system_gain_dn_per_e, rel=0.05)
    assert result.read_noise_e == pytest.approx(cfg.read_noise_e, rel=0.05)
    assert result.quantum_efficiency == pytest.approx(cfg.qe, rel=0.05)
    assert result.violations == ()


@pytest.mark.parametrize(
    ("changes", "levels", "violation"),
    [
        ({}, PHOTONS[:8], "saturation not reached"),
        ({"adc_bits": 10, "offset_dn": 0.0}, PHOTONS, "dark pixels at 0 DN"),
        ({"adc_bits": 8, "read_noise_e": 2.0, "offset_dn": 10.0}, PHOTONS, "dark noise .* under 0.49 DN"),
    ],
)
def test_data_that_break_emvas_conditions_say_which(changes, levels, violation):
    """They gave wrong numbers silently: a saturation of 3411 e-, read noise 7.2 e- for 13, 0 e- at 8 bit."""
    sensor = Sensor(SensorConfig(**changes))
    bright = simulate_flat_pairs(sensor, levels, exposure_s=1e-3, rng=1)
    dark = simulate_flat_pairs(sensor, [0.0], exposure_s=1e-3, rng=101)[0]
    violations = analyse_photon_transfer(bright, dark).violations
    assert len(violations) == 1 and re.search(violation, violations[0])


def test_a_bayer_sensor_is_analysed_one_channel_at_a_time():
    with pytest.raises(ParameterError, match="sensor.cfa='GBRG'.*one channel at a time"):
        simulate_flat_pairs(Sensor(SensorConfig(cfa="GBRG")), PHOTONS, exposure_s=1e-3, rng=1)


def test_saturation_is_the_full_well_at_12_bit_and_the_adc_at_10_bit():
    cfg12 = SensorConfig()
    result12, _ = photon_transfer(cfg12)
    assert 0.9 * cfg12.full_well_e < result12.saturation_capacity_e <= cfg12.full_well_e
    cfg10 = SensorConfig(adc_bits=10)
    result10, bright10 = photon_transfer(cfg10)
    adc_limit_e = (cfg10.dn_max - cfg10.offset_dn) / cfg10.system_gain_dn_per_e
    assert adc_limit_e < cfg10.full_well_e
    assert 0.9 * adc_limit_e < result10.saturation_capacity_e <= adc_limit_e
    # Beyond saturation the ADC output is pinned at its maximum and the variance vanishes.
    assert np.all(bright10[-1] == cfg10.dn_max)
    assert result10.variance_dn2[-1] == pytest.approx(-result10.dark_variance_dn2)


@pytest.mark.parametrize("temperature_c, factor", [(25.0, 1.0), (31.5, 2.0)])
def test_dark_signal_slope_is_the_dark_current(temperature_c, factor):
    cfg = SensorConfig(temperature_c=temperature_c)
    times = np.array([0.01, 0.5, 1.0, 2.0])
    dark = simulate_dark_pairs(Sensor(cfg), times, rng=3)
    result = analyse_dark_current(dark, times, system_gain_dn_per_e=cfg.system_gain_dn_per_e)
    expected = cfg.dark_current_e_per_s * factor
    assert result.dark_current_e_per_s == pytest.approx(expected, rel=0.03)
    assert result.dark_current_from_variance_e_per_s == pytest.approx(expected, rel=0.05)
    assert result.offset_dn == pytest.approx(cfg.offset_dn, abs=0.5)


def test_pair_statistics_remove_fixed_patterns():
    rng = np.random.default_rng(0)
    pattern = 50.0 * rng.standard_normal((64, 64))
    a = pattern + rng.normal(0.0, 2.0, (64, 64))
    b = pattern + rng.normal(0.0, 2.0, (64, 64)) + 1.0
    mean, variance = pair_statistics(a, b)
    assert variance == pytest.approx(4.0, rel=0.1)
    assert mean == pytest.approx(pattern.mean() + 0.5, abs=0.1)


def test_too_few_levels_below_saturation_is_an_error():
    sensor = Sensor(SensorConfig())
    bright = simulate_flat_pairs(sensor, [1e6, 2e6], exposure_s=1e-3, rng=0)
    dark = simulate_flat_pairs(sensor, [0.0], exposure_s=1e-3, rng=1)[0]
    with pytest.raises(ParameterError, match="bright_pairs"):
        analyse_photon_transfer(bright, dark)


def test_integer_settings_are_ints_and_the_black_level_is_below_the_adcs_top():
    from optics_sim.sensor import SensorConfig
    from physics._validate import ParameterError

    config = SensorConfig(seed=1.0, array_rows_px=2048.0)  # as a TOML file may give them
    assert type(config.seed) is int and type(config.array_rows_px) is int
    with pytest.raises(ParameterError, match=r"offset_dn=5000.*below the ADC's largest output 4095"):
        SensorConfig(offset_dn=5000)
