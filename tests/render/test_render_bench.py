"""Renders through the real relay tracer: magnification, galvo shear and energy against the tracer."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MITSUBA_ENGINES, centroids, render_cfg, small_bench

from optics_sim.render.engine import make_engine, render_steps

SPACING = 8  # dot-grid period in mirrors


@pytest.fixture(scope="module", params=MITSUBA_ENGINES)
def renderer(request):
    from optics_sim.optics.tracer import cached_tracer

    bench = small_bench(rows=48, cols=48, roi=(80, 100), ideal=False)
    budget = 64 if request.param == "mitsuba" else 1024
    return make_engine(bench, render_cfg(engine=request.param, budget=budget), tracer=cached_tracer(bench))


def _dots(bench):
    pattern = np.zeros((bench.dmd.rows, bench.dmd.cols), np.float32)
    pattern[SPACING // 2 :: SPACING, SPACING // 2 :: SPACING] = 1.0
    x, y = bench.dmd.pixel_centres_mm()
    return pattern, x[pattern > 0], y[pattern > 0]


def _measure(image, bench, x, y, magnification, shift_u=0.0):
    """Centroid of each dot: the irradiance within half a grid period of its predicted image."""
    rows, cols = image.shape
    u = (np.arange(cols) - (cols - 1) / 2) * bench.pitch_mm + bench.roi_offset_mm[0]
    v = ((rows - 1) / 2 - np.arange(rows)) * bench.pitch_mm + bench.roi_offset_mm[1]
    uu, vv = np.meshgrid(u, v)
    pu, pv = magnification * x + shift_u, magnification * y
    dist = np.hypot(uu[..., None] - pu, vv[..., None] - pv)
    labels = np.where(dist.min(-1) < 0.45 * SPACING * abs(magnification) * bench.dmd.pitch_mm,
                      dist.argmin(-1) + 1, 0)
    return centroids(image, labels, bench.pitch_mm, bench.roi_offset_mm)


def test_dot_grid_magnification_matches_the_tracer(renderer):
    from optics_sim.optics.analysis import spot

    bench = renderer.bench
    pattern, x, y = _dots(bench)
    t_rest = 0.5 * bench.galvo.duration_s  # the linear drive passes 0 at mid-sweep
    image = renderer.render(pattern, t_rest, t_rest)
    tracer = renderer_tracer(renderer)
    c = _measure(image, bench, x, y, tracer.layout.magnification)
    # The tracer's spot centroids (pupil uniform in projected solid angle, as rendered).
    fields = np.unique(x)
    u_spot = [spot(tracer, (f, 0.0), wavelengths_nm=[renderer.wavelength_mean_nm], aim="paraxial").centroid_mm[0]
              for f in fields]
    expected = np.polyfit(fields, u_spot, 1)[0]
    assert np.polyfit(x, c[:, 0], 1)[0] == pytest.approx(expected, rel=5e-3)
    assert np.polyfit(y, c[:, 1], 1)[0] == pytest.approx(expected, rel=5e-3)


def test_per_step_shear_matches_the_tracer(renderer):
    from optics_sim.optics.analysis import galvo_shear_mm_per_rad

    bench = renderer.bench
    pattern, x, y = _dots(bench)
    d = bench.galvo.duration_s
    window = 1e-3 * d
    timeline = [(0.3 * d, 0.3 * d + window, 0), (0.7 * d, 0.7 * d + window, 0)]
    result = render_steps(renderer, pattern[None], timeline)
    tracer = renderer_tracer(renderer)
    mid = result.galvo_angle_rad.mean(axis=1)
    shear = galvo_shear_mm_per_rad(tracer)
    m = tracer.layout.magnification
    c0 = _measure(result.images[0], bench, x, y, m, shear * mid[0])
    c1 = _measure(result.images[1], bench, x, y, m, shear * mid[1])
    measured = np.mean(c1[:, 0] - c0[:, 0]) / (mid[1] - mid[0])
    assert measured == pytest.approx(shear, rel=1e-2)
    assert abs(np.mean(c1[:, 1] - c0[:, 1])) < 0.1 * bench.pitch_mm  # no motion along v


def test_open_dmd_irradiance_is_radiance_times_path_transmission(renderer):
    from drjit.llvm.ad import Array2f, Float

    bench = renderer.bench
    t_rest = 0.5 * bench.galvo.duration_s
    image = renderer.render(np.ones((bench.dmd.rows, bench.dmd.cols), np.float32), t_rest, t_rest)
    # Centre 20 x 20 pixels, far from the image edge (the pattern images to ~63 px).
    r0, c0 = bench.roi_rows // 2 - 10, bench.roi_cols // 2 - 10
    rendered = image[r0 : r0 + 20, c0 : c0 + 20].mean()
    rng = np.random.default_rng(0)
    n = 400_000
    half = 10 * bench.pitch_mm
    uv = Array2f(*(rng.uniform(-half, half, (2, n)) + np.array(bench.roi_offset_mm)[:, None]))
    wl = renderer.wavelength_mean_nm
    _, _, w = renderer_tracer(renderer).trace_from_sensor(uv, Array2f(*rng.random((2, n))), Float(wl), Float(0.0))
    reflectance = bench.dmd.window_transmission**2 * renderer.cfg.mirror_reflectance
    # the factors the geometry leaves out: the grating's share, the relay's surfaces and glass, the galvo
    # (left out here, the test passed while the share at the design wavelength, 1.08, made up for the rest)
    after = renderer.throughput.after_dmd
    assert rendered == pytest.approx(1.0 * reflectance * after * np.mean(np.asarray(w)), rel=0.02)


def renderer_tracer(renderer):
    from optics_sim.optics.tracer import cached_tracer

    return cached_tracer(renderer.bench)
