"""The forward light tracer against the Mitsuba render of the same bench."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import render_cfg, small_bench
from scipy import ndimage

from optics_sim.render.engine import make_engine
from optics_sim.render.light_trace import allocate_rays
from physics._validate import ParameterError


@pytest.fixture(scope="module")
def bench_and_tracer():
    from optics_sim.optics.tracer import cached_tracer

    bench = small_bench(rows=32, cols=32, roi=(56, 64), ideal=False)
    return bench, cached_tracer(bench)


def _pattern(bench, density=1 / 8, seed=1):
    rng = np.random.default_rng(seed)
    return (rng.random((bench.dmd.rows, bench.dmd.cols)) < density).astype(np.float32)


def test_light_tracer_agrees_with_the_mitsuba_render(bench_and_tracer):
    bench, tracer = bench_and_tracer
    pattern = _pattern(bench)
    t0 = 0.4 * bench.galvo.duration_s
    t1 = t0 + 0.05 * bench.galvo.duration_s  # a moving window: the sweep blur is rendered
    mitsuba = make_engine(bench, render_cfg(spp=256), tracer=tracer).render(pattern, t0, t1, seed=1)
    light = make_engine(bench, render_cfg(engine="light_trace", rays_per_mirror=4096), tracer=tracer)
    forward = light.render(pattern, t0, t1, seed=1)
    assert forward.sum() == pytest.approx(mitsuba.sum(), rel=0.01)
    # Per pixel both carry Monte-Carlo noise; a 2-pixel blur leaves the shared image.
    a, b = ndimage.gaussian_filter(mitsuba, 2.0), ndimage.gaussian_filter(forward, 2.0)
    assert np.abs(a - b).sum() < 0.03 * a.sum()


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
                  rays_per_mirror=spp * rows * cols / lit)
    assert light < 0.5 * mitsuba


def test_seeded_and_reproducible(bench_and_tracer):
    bench, tracer = bench_and_tracer
    renderer = make_engine(bench, render_cfg(engine="light_trace", rays_per_mirror=64), tracer=tracer)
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


def test_bad_input_names_the_parameter(bench_and_tracer):
    bench, tracer = bench_and_tracer
    renderer = make_engine(bench, render_cfg(engine="light_trace", rays_per_mirror=16), tracer=tracer)
    with pytest.raises(ParameterError, match="pattern"):
        renderer.render(np.ones((3, 3)), 0.0, 1e-6)
    with pytest.raises(ParameterError, match="t_end_s"):
        renderer.render(_pattern(bench), 1e-6, 0.0)
    with pytest.raises(ParameterError, match="render.engine"):
        render_cfg(engine="photon_map")
