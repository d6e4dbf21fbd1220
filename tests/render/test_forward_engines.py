"""The forward engines (the Mitsuba integrator and the light tracer) against the backward Mitsuba render."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import render_cfg, small_bench
from scipy import ndimage

from optics_sim.render.engine import make_engine
from optics_sim.render.mirror_sampling import allocate_rays
from physics._validate import ParameterError

FORWARD = ("mitsuba_forward", "light_trace")


@pytest.fixture(scope="module")
def bench_and_tracer():
    from optics_sim.optics.tracer import cached_tracer

    bench = small_bench(rows=32, cols=32, roi=(56, 64), ideal=False)
    return bench, cached_tracer(bench)


def _pattern(bench, density=1 / 8, seed=1):
    rng = np.random.default_rng(seed)
    return (rng.random((bench.dmd.rows, bench.dmd.cols)) < density).astype(np.float32)


def _blur(image):
    return ndimage.gaussian_filter(image.astype(np.float64), 2.0)


@pytest.mark.parametrize(("layout", "shape", "roi", "budgets"), [
    ("square", (32, 32), (56, 64), {"mitsuba": 256, "mitsuba_forward": 1024, "light_trace": 1024}),
    ("diamond", (32, 32), (56, 64), {"mitsuba": 256, "mitsuba_forward": 1024, "light_trace": 1024}),
    # The paper's frame: fields out to 3.9 mm, where the LED sits beside the imaging cone.
    ("diamond", (574, 714), (400, 520), {"mitsuba": 64, "mitsuba_forward": 256, "light_trace": 256}),
], ids=["square", "diamond", "diamond-714x574"])
def test_all_engines_agree(layout, shape, roi, budgets):
    """Same power to 0.5 %, and images that differ by no more than their Monte-Carlo noise."""
    from optics_sim.optics.tracer import cached_tracer

    bench = small_bench(rows=shape[0], cols=shape[1], roi=roi, ideal=False, layout=layout, fill=0.92)
    tracer = cached_tracer(bench)
    pattern = _pattern(bench)
    t0 = 0.4 * bench.galvo.duration_s
    t1 = t0 + 0.05 * bench.galvo.duration_s  # a moving window: the sweep blur is rendered
    images = {}
    for engine, budget in budgets.items():
        renderer = make_engine(bench, render_cfg(engine=engine, budget=budget), tracer=tracer)
        images[engine] = [renderer.render(pattern, t0, t1, seed=seed) for seed in (1, 2)]
    reference = images["mitsuba"]
    for engine in FORWARD:
        a, b = images[engine], reference
        assert a[0].sum() == pytest.approx(b[0].sum(), rel=5e-3), engine
        # Two seeds of one engine measure its noise; a bias would add to the difference.
        predicted = np.sqrt(0.5 * (np.mean(_blur(a[0] - a[1]) ** 2) + np.mean(_blur(b[0] - b[1]) ** 2)))
        assert np.sqrt(np.mean(_blur(a[0] - b[0]) ** 2)) < 1.25 * predicted, engine


def test_light_tracer_is_less_noisy_per_ray_budget(bench_and_tracer):
    """Rays start only on lit mirrors, so at equal cost the image is much cleaner."""
    bench, tracer = bench_and_tracer
    pattern = _pattern(bench, density=1 / 16)
    t = 0.5 * bench.galvo.duration_s
    lit = int(pattern.sum())
    rows, cols = bench.roi_rows, bench.roi_cols

    def noise(render, **kw):
        a = render(pattern, t, t, seed=1, **kw)
        b = render(pattern, t, t, seed=2, **kw)
        return np.std(a - b) / np.sqrt(2) / a.mean()

    spp = 64
    mitsuba = noise(make_engine(bench, render_cfg(spp=spp), tracer=tracer).render)
    # The same number of traced rays as the Mitsuba render.
    light = noise(make_engine(bench, render_cfg(engine="light_trace", rays_per_mirror=1), tracer=tracer).render,
                  budget=spp * rows * cols / lit)
    assert light < 0.5 * mitsuba


@pytest.mark.parametrize("engine", FORWARD)
def test_seeded_and_reproducible(bench_and_tracer, engine):
    bench, tracer = bench_and_tracer
    renderer = make_engine(bench, render_cfg(engine=engine, rays_per_mirror=64), tracer=tracer)
    pattern = _pattern(bench)
    a = renderer.render(pattern, 0.0, 1e-6, seed=5)
    # Parallel atomic adds may sum a pixel's rays in any order: equal to rounding.
    np.testing.assert_allclose(renderer.render(pattern, 0.0, 1e-6, seed=5), a, rtol=1e-5, atol=1e-6 * a.max())
    assert np.abs(renderer.render(pattern, 0.0, 1e-6, seed=6) - a).max() > 1e-3 * a.max()
    assert not renderer.render(np.zeros_like(pattern), 0.0, 1e-6).any()


def test_allocation_sums_and_is_proportional():
    pattern = np.array([0.5, 1.0, 0.25, 0.25])
    counts = np.array([allocate_rays(pattern, 1000, xi) for xi in np.linspace(0, 1, 64, endpoint=False)])
    assert (counts.sum(1) == 1000).all()
    np.testing.assert_allclose(counts.mean(0), 1000 * pattern / pattern.sum(), atol=0.5)
    assert (counts.max(0) - counts.min(0) <= 1).all()  # floor or ceil of the share


@pytest.mark.parametrize("engine", FORWARD)
def test_bad_input_names_the_parameter(bench_and_tracer, engine):
    bench, tracer = bench_and_tracer
    renderer = make_engine(bench, render_cfg(engine=engine, rays_per_mirror=16), tracer=tracer)
    with pytest.raises(ParameterError, match="pattern"):
        renderer.render(np.ones((3, 3)), 0.0, 1e-6)
    with pytest.raises(ParameterError, match="t_end_s"):
        renderer.render(_pattern(bench), 1e-6, 0.0)
    with pytest.raises(ParameterError, match="seed"):
        renderer.render(_pattern(bench), 0.0, 1e-6, seed=-1)
    with pytest.raises(ParameterError, match="render.engine"):
        render_cfg(engine="photon_map")


def test_the_forward_integrator_lights_the_mirrors_with_the_scenes_led(bench_and_tracer):
    """The LED's radiance, the mirrors' reflectance and the LED's incidence all act through the scene."""
    from optics_sim.radiometry import LEDConfig

    bench, tracer = bench_and_tracer
    pattern = _pattern(bench)
    t = 0.5 * bench.galvo.duration_s

    def power(engine="mitsuba_forward", **kw):
        cfg = render_cfg(engine=engine, budget=256 if engine == "mitsuba_forward" else 64, **kw)
        return make_engine(bench, cfg, tracer=tracer).render(pattern, t, t, seed=3).sum()

    base = power()
    assert power(mirror_reflectance=0.5) == pytest.approx(0.5 * base, rel=1e-4)
    bright = dataclasses.replace(render_cfg().led, radiance_w_per_mm2_sr=3.0)
    assert power(led=bright) == pytest.approx(3.0 * base, rel=1e-4)
    # An LED 16 degrees off twice the tilt: the on-mirrors send its light past the relay.
    askew = LEDConfig(radiance_w_per_mm2_sr=1.0, incidence_deg=40.0)
    assert power(led=askew) < 1e-3 * base
    assert power("mitsuba", led=askew) < 1e-3 * base
