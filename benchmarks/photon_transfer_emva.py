"""EMVA 1288 photon transfer of the sensor model: what the analysis recovers of what is set.

Simulated flat-field pairs, 64 x 64 pixels, 24 levels from 1250 to 30 000 photons per
pixel, 1 ms, and a dark pair (the seeds of ``tests/sensor/test_sensor_emva.py``), analysed
with :func:`optics_sim.sensor.photon_transfer.analyse_photon_transfer`, for the defaults and
three other configurations; then the dark current from dark pairs at 0.01-2 s at 25 and
31.5 C (one doubling). Prints the tables of docs/sensor.md ("Validated").

Run: ``python benchmarks/photon_transfer_emva.py`` (about 10 s here).
"""

from __future__ import annotations

import numpy as np
from _common import machine_line, no_options

from optics_sim.sensor import Sensor, SensorConfig
from optics_sim.sensor.photon_transfer import (
    analyse_dark_current,
    analyse_photon_transfer,
    simulate_dark_pairs,
    simulate_flat_pairs,
)

PHOTONS = np.linspace(0.0, 30_000.0, 25)[1:]
CONFIGURATIONS = {"defaults (12 bit)": {}, "10 bit": {"adc_bits": 10},
                  "analog gain 2, read noise 6 e-": {"analog_gain": 2.0, "read_noise_e": 6.0},
                  "14 bit, offset 200 DN": {"adc_bits": 14, "offset_dn": 200.0}}
DARK_TIMES_S = np.array([0.01, 0.5, 1.0, 2.0])


def _percent(estimate: float, truth: float) -> str:
    return f"{100 * (estimate / truth - 1):+.1f} %"


def main() -> None:
    no_options(__doc__)
    print(machine_line())
    print("| configuration | K set -> estimated | read noise set -> estimated | QE (set 0.60) | saturation capacity |"
          " EMVA conditions broken |")
    print("|---|---|---|---|---|---|")
    for name, changes in CONFIGURATIONS.items():
        cfg = SensorConfig(**changes)
        sensor = Sensor(cfg)
        bright = simulate_flat_pairs(sensor, PHOTONS, exposure_s=1e-3, rng=1)
        dark = simulate_flat_pairs(sensor, [0.0], exposure_s=1e-3, rng=101)[0]
        r = analyse_photon_transfer(bright, dark, photons=PHOTONS)
        k = cfg.system_gain_dn_per_e
        print(f"| {name} | {k:.4f} -> {r.system_gain_dn_per_e:.4f} ({_percent(r.system_gain_dn_per_e, k)}) | "
              f"{cfg.read_noise_e:g} -> {r.read_noise_e:.2f} ({_percent(r.read_noise_e, cfg.read_noise_e)}) | "
              f"{r.quantum_efficiency:.3f} | {r.saturation_capacity_e:,.0f} e- | {'; '.join(r.violations) or 'none'} |")
    print("\n| temperature | dark current set | from the mean | from the variance | offset intercept |")
    print("|---|---|---|---|---|")
    for temperature in (25.0, 31.5):
        cfg = SensorConfig(temperature_c=temperature)
        r = analyse_dark_current(simulate_dark_pairs(Sensor(cfg), DARK_TIMES_S, rng=3), DARK_TIMES_S,
                                 system_gain_dn_per_e=cfg.system_gain_dn_per_e)
        print(f"| {temperature:g} C | {cfg.dark_current_e_per_s * cfg.dark_scale:.1f} e-/s | "
              f"{r.dark_current_e_per_s:.1f} e-/s | {r.dark_current_from_variance_e_per_s:.1f} e-/s | "
              f"{r.offset_dn:.2f} DN |")


if __name__ == "__main__":
    main()
