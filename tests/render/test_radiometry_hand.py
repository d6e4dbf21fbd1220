"""Absolute radiometry of a render against a hand calculation.

An open DMD of uniform radiance L behind on-mirrors of reflectance R (mirror x window
twice) and fill factor f is an extended Lambertian-like source of radiance L R f; a
relay conserves radiance, so the sensor irradiance on axis is ``E = L R f pi NA^2 g T``
(``NA`` the image-side working NA; ``g`` the grating's share over ray optics, ``T`` the
relay's surfaces and galvo), before vignetting, which is nil on axis.
"""

import math

import numpy as np
import pytest
from conftest import render_cfg, small_bench

from optics_sim.optics.coatings import relay_transmission
from optics_sim.optics.grating import coverage
from optics_sim.optics.tracer import cached_tracer
from optics_sim.render.engine import make_engine


@pytest.mark.parametrize("engine", ["mitsuba_forward", "light_trace"])
@pytest.mark.parametrize("ideal", [True, False], ids=["ideal-lenses", "doublets"])
def test_open_dmd_irradiance_on_axis_is_the_hand_calculation(engine, ideal):
    bench = small_bench(rows=64, cols=64, roi=(100, 100), ideal=ideal, layout="square", fill=0.92)
    tracer = cached_tracer(bench)
    cfg = render_cfg(engine=engine, budget=256)
    engine = make_engine(bench, cfg, tracer=tracer)
    image = engine.render(np.ones((64, 64), np.float32), 0.0, 0.0, seed=1)
    centre = image[40:60, 40:60].mean()  # 20 x 20 pixels about the axis, far from the image's edge
    passed = engine.throughput
    relay = relay_transmission(bench, bench.design_wavelength_nm)
    assert passed.dmd == pytest.approx(cfg.mirror_reflectance * bench.dmd.window_transmission**2)
    # the relay's surfaces and glass over the LED's spectrum: near their value at its peak
    assert passed.lenses == pytest.approx(relay["lenses"], abs=0.01) and passed.galvo == relay["galvo"]
    # The grating's share: near 1 for an LED this wide, to the thin element's 5 % (tests/optics/test_grating.py).
    assert (passed.lenses == 1.0) == ideal and 0.8 < passed.grating < 1.05
    hand = (cfg.led.radiance_w_per_mm2_sr * passed.dmd * bench.dmd.fill_factor * math.pi * tracer.working_na**2
            * passed.grating * passed.lenses * passed.galvo)
    assert centre == pytest.approx(hand, rel=0.02)


@pytest.mark.parametrize("peak_nm", [470.0, 600.0])
def test_the_relays_transmission_is_the_leds_spectrums(peak_nm):
    """Taken at the design wavelength, a 470 nm LED rendered 2.3 % too bright."""
    import dataclasses

    from optics_sim.radiometry import LEDConfig
    from optics_sim.render.throughput import throughput

    bench = small_bench(rows=16, cols=16, roi=(40, 40), ideal=False)
    cfg = dataclasses.replace(render_cfg(engine="light_trace", budget=16), led=LEDConfig(peak_nm=peak_nm, fwhm_nm=10.0))
    passed = throughput(bench, cfg, cached_tracer(bench))
    at_peak, at_design = (relay_transmission(bench, wl)["lenses"] for wl in (peak_nm, bench.design_wavelength_nm))
    assert passed.lenses == pytest.approx(at_peak, abs=1e-3) and abs(at_peak - at_design) > 5e-3


def test_led_power_to_electrons_per_pixel_is_the_hand_calculation():
    """From the LED's radiant power to photoelectrons per pixel, the default bench (docs/sensor.md's numbers)."""
    from optics_sim.bench import BenchSetup, effective_setup
    from optics_sim.bench.camera import BenchCamera

    shape = (48, 48)
    setup = effective_setup(BenchSetup(), shape, 4)
    camera = BenchCamera(setup)
    window_s = 1e-4
    image = camera.exposure_image(np.ones(shape, np.float32), 0.0, window_s, seed=1)
    rows, cols = image.shape
    centre = image[rows // 2 - 6: rows // 2 + 6, cols // 2 - 6: cols // 2 + 6].mean()

    led, bench, render = setup.render.led, setup.bench, setup.render
    cone_sr = math.pi * math.sin(math.radians(led.cone_half_angle_deg)) ** 2
    radiance = led.radiant_power_w / led.beam_area_mm2 / cone_sr
    passed = camera.engine.throughput
    irradiance = (radiance * render.mirror_reflectance * bench.dmd.window_transmission**2 * passed.grating
                  * passed.lenses * bench.galvo.reflectance * coverage(bench.dmd.native())
                  * math.pi * camera.engine.tracer.working_na**2)
    photons_per_joule = 525e-9 / (6.62607015e-34 * 2.99792458e8)
    hand = irradiance * window_s * bench.pitch_mm**2 * setup.sensor.qe * photons_per_joule
    assert centre == pytest.approx(hand, rel=0.05)
