"""Absolute radiometry of a render against a hand calculation.

An open DMD of uniform radiance L behind on-mirrors of reflectance R (mirror x window
twice) and fill factor f is an extended Lambertian-like source of radiance L R f; a
relay conserves radiance, so the sensor irradiance on axis is ``E = L R f pi NA^2``
(``NA`` the image-side working NA), before vignetting, which is nil on axis.
"""

import math

import numpy as np
import pytest
from conftest import render_cfg, small_bench

from optics_sim.optics.tracer import cached_tracer
from optics_sim.render.config import dmd_reflectance
from optics_sim.render.engine import make_engine


@pytest.mark.parametrize("engine", ["mitsuba_forward", "light_trace"])
@pytest.mark.parametrize("ideal", [True, False], ids=["ideal-lenses", "doublets"])
def test_open_dmd_irradiance_on_axis_is_the_hand_calculation(engine, ideal):
    bench = small_bench(rows=64, cols=64, roi=(100, 100), ideal=ideal, layout="square", fill=0.92)
    tracer = cached_tracer(bench)
    cfg = render_cfg(engine=engine, budget=256)
    image = make_engine(bench, cfg, tracer=tracer).render(np.ones((64, 64), np.float32), 0.0, 0.0, seed=1)
    centre = image[40:60, 40:60].mean()  # 20 x 20 pixels about the axis, far from the image's edge
    hand = (cfg.led.radiance_w_per_mm2_sr * dmd_reflectance(cfg, bench.dmd) * bench.dmd.fill_factor
            * math.pi * tracer.working_na**2)
    assert centre == pytest.approx(hand, rel=0.02)
