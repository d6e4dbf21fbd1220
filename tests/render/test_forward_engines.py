"""The forward engines (the Mitsuba integrator and the light tracer) against the backward Mitsuba render."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import render_cfg, small_bench
from scipy import ndimage

from optics_sim.render.engine import make_engine
from optics_sim.render.mirror_sampling import allocate_rays, splat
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
    # The splat sums in a fixed order: a rerun repeats bit for bit.
    np.testing.assert_array_equal(renderer.render(pattern, 0.0, 1e-6, seed=5), a)
    assert np.abs(renderer.render(pattern, 0.0, 1e-6, seed=6) - a).max() > 1e-3 * a.max()
    assert not renderer.render(np.zeros_like(pattern), 0.0, 1e-6).any()


def test_allocation_sums_and_is_proportional():
    pattern = np.array([0.5, 1.0, 0.25, 0.25])
    counts = np.array([allocate_rays(pattern, 1000, xi) for xi in np.linspace(0, 1, 64, endpoint=False)])
    assert (counts.sum(1) == 1000).all()
    np.testing.assert_allclose(counts.mean(0), 1000 * pattern / pattern.sum(), atol=0.5)
    assert (counts.max(0) - counts.min(0) <= 1).all()  # floor or ceil of the share


def test_splat_sums_each_pixels_rays_in_fixed_point():
    from drjit.llvm.ad import Array2f, Bool, Float

    rng = np.random.default_rng(3)
    n, shape, pitch = 200_000, (6, 9), 0.0055
    u, v = rng.uniform(-0.03, 0.03, n), rng.uniform(-0.02, 0.02, n)
    value = rng.uniform(0.0, 2.5e-7, n) * (rng.random(n) < 0.9)
    keep = rng.random(n) < 0.8

    def run(values, **kw):
        uv = Array2f(Float(u.astype(np.float32)), Float(v.astype(np.float32)))
        return splat(uv, Float(values.astype(np.float32)), Bool(keep), shape, pitch, (0.001, -0.002),
                     full_scale=2.5e-7, **kw)

    image, squares = run(value, second_moment=True)
    col = np.floor((u.astype(np.float32) - 0.001) / pitch + 0.5 * shape[1]).astype(int)
    row = np.floor(0.5 * shape[0] - (v.astype(np.float32) + 0.002) / pitch).astype(int)
    inside = keep & (col >= 0) & (col < shape[1]) & (row >= 0) & (row < shape[0])
    assert 0 < inside.sum() < keep.sum()  # some rays land outside the region
    pixel = row[inside] * shape[1] + col[inside]
    w = value.astype(np.float32).astype(np.float64)[inside]
    np.testing.assert_allclose(image, np.bincount(pixel, w, shape[0] * shape[1]), rtol=1e-6)
    np.testing.assert_allclose(squares, np.bincount(pixel, w * w, shape[0] * shape[1]), rtol=1e-9)
    with pytest.raises(RuntimeError, match="1 rays carried more than 2.0 x the splat's full scale"):
        run(np.where(np.arange(n) == np.flatnonzero(inside)[0], 6e-7, value))
    with pytest.raises(RuntimeError, match="or not a number"):
        run(np.where(np.arange(n) == np.flatnonzero(inside)[1], np.nan, value))
    with pytest.raises(ParameterError, match="full_scale"):
        splat(Array2f(Float(0.0), Float(0.0)), Float(1.0), Bool(True), shape, pitch, (0, 0), full_scale=0.0)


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
    with pytest.raises(ParameterError, match="seed=1099511627776"):  # the samplers' seeds are 32-bit
        renderer.render(_pattern(bench), 0.0, 1e-6, seed=2**40)
    with pytest.raises(ParameterError, match="t_start_s=nan"):
        renderer.render(_pattern(bench), float("nan"), 1e-6)
    # outside the sweep the drive's angle is extrapolated: the image left the sensor, silently black
    with pytest.raises(ParameterError, match="of the galvo's sweep"):
        renderer.render(_pattern(bench), 1.0, 1.0001)
    with pytest.raises(ParameterError, match="render.engine"):
        render_cfg(engine="photon_map")


def test_an_engine_renders_in_its_own_variant_whatever_the_caller_set_since(bench_and_tracer):
    import mitsuba as mi

    bench, tracer = bench_and_tracer
    renderer = make_engine(bench, render_cfg(engine="light_trace", rays_per_mirror=16), tracer=tracer)
    before = renderer.render(_pattern(bench), 0.0, 1e-6, seed=2)
    mi.set_variant("scalar_rgb")
    try:
        np.testing.assert_array_equal(renderer.render(_pattern(bench), 0.0, 1e-6, seed=2), before)
    finally:
        mi.set_variant(renderer.cfg.variant)


def test_an_led_the_relay_is_not_made_or_focused_for_is_refused(bench_and_tracer):
    from optics_sim.radiometry import LEDConfig

    bench, tracer = bench_and_tracer

    def engine(**led):
        return make_engine(bench, render_cfg(engine="light_trace", rays_per_mirror=16,
                                             led=LEDConfig(**led)), tracer=tracer)

    with pytest.raises(ParameterError, match="render.led.peak_nm=650.*bench.band_nm"):
        engine(peak_nm=650.0)
    wide = dataclasses.replace(bench, band_nm=(500.0, 700.0))
    with pytest.raises(ParameterError, match="LED's 1-99 % band.*400-700 nm"):
        make_engine(wide, render_cfg(engine="light_trace", led=LEDConfig(peak_nm=690.0, fwhm_nm=60.0,
                                                                          wavelength_max_nm=800.0)))
    with pytest.raises(ParameterError, match="render.led.incidence_deg=0.*twice the mirrors' tilt"):
        engine(incidence_deg=0.0)
    with pytest.raises(ParameterError, match="radiant_power_w=0"):
        LEDConfig(radiant_power_w=0.0)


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
    assert power(mirror_reflectance=0.5) == pytest.approx(0.5 / render_cfg().mirror_reflectance * base, rel=1e-4)
    bright = dataclasses.replace(render_cfg().led, radiance_w_per_mm2_sr=3.0)
    assert power(led=bright) == pytest.approx(3.0 * base, rel=1e-4)
    # An LED 16 degrees off twice the tilt: the on-mirrors send its light past the relay.
    askew = LEDConfig(radiance_w_per_mm2_sr=1.0, incidence_deg=40.0)
    assert power(led=askew) < 1e-3 * base
    assert power("mitsuba", led=askew) < 1e-3 * base


def test_airy_offsets_follow_the_encircled_energy():
    import drjit as dr
    from drjit.llvm.ad import Array2f, Float

    from optics_sim.optics.diffraction import airy_encircled_energy
    from optics_sim.render.psf_offsets import AiryOffsets

    na, wavelength, n = 0.115, 525.0, 1_000_000
    u = np.random.default_rng(0).random((2, n)).astype(np.float32)
    du, dv = AiryOffsets(na)(Array2f(Float(u[0]), Float(u[1])), dr.full(Float, wavelength, n))
    r = np.hypot(np.asarray(du), np.asarray(dv))
    x = 2 * np.pi * na * r / (wavelength * 1e-6)
    for edge in (1.0, 3.83, 7.0, 30.0, 300.0):
        assert np.mean(x < edge) == pytest.approx(airy_encircled_energy(edge), abs=2e-3), edge
    angle = np.arctan2(np.asarray(dv), np.asarray(du))
    assert np.histogram(angle, 8)[0] == pytest.approx(np.full(8, n / 8), rel=0.02)


def _pixel_transfer(na, wavelengths_nm, pitch_mm, half, n=4_000_000):
    """P(a point uniform in a pixel lands, moved by an Airy sample at a wavelength drawn from the
    quantile table ``wavelengths_nm``, in the pixel at each offset up to ``half``)."""
    from optics_sim.optics.diffraction import airy_radius_mm

    rng = np.random.default_rng(7)
    wavelength = np.interp(rng.random(n), np.linspace(0, 1, len(wavelengths_nm)), wavelengths_nm)
    r = airy_radius_mm(rng.random(n), wavelength, na) / pitch_mm
    phi = 2 * np.pi * rng.random(n)
    i = np.floor(rng.random(n) + r * np.sin(phi)).astype(int)
    j = np.floor(rng.random(n) + r * np.cos(phi)).astype(int)
    keep = (np.abs(i) <= half) & (np.abs(j) <= half)
    kernel = np.zeros((2 * half + 1, 2 * half + 1))
    np.add.at(kernel, (i[keep] + half, j[keep] + half), 1.0 / n)
    return kernel


def test_diffraction_is_the_pixel_integrated_airy_pattern():
    """With aberration-free lenses diffraction is the only blur. Each engine's diffracted image
    equals the geometric image rendered on an 8 x finer sensor grid, convolved there with the
    Airy pattern (per wavelength of the band) and binned to the pixels, within the Monte-Carlo
    noise (a 4 x finer grid is not fine enough: 2 x the noise); the geometric image differs
    from it by many times that noise."""
    from scipy.signal import fftconvolve

    from optics_sim.optics.tracer import cached_tracer

    coarse = small_bench(rows=8, cols=8, roi=(16, 22), ideal=True, fill=0.92)
    fine = dataclasses.replace(coarse, sensor_pitch_um=coarse.sensor_pitch_um / 8, roi_rows=128, roi_cols=176)
    pattern = _pattern(coarse, density=1 / 4, seed=3)
    t = 0.5 * coarse.galvo.duration_s

    def render(bench, engine, diffraction, budget, seeds=(1, 2)):
        renderer = make_engine(bench, render_cfg(engine=engine, budget=budget, diffraction=diffraction),
                               tracer=cached_tracer(bench))
        return renderer, [renderer.render(pattern, t, t, seed=s).astype(np.float64) for s in seeds]

    renderer, (geometric_fine,) = render(fine, "light_trace", False, 1 << 16, seeds=(5,))
    kernel = _pixel_transfer(renderer.tracer.working_na, renderer.wavelength_quantiles_nm, fine.pitch_mm, half=80)
    diffracted_fine = fftconvolve(geometric_fine, kernel, mode="same")
    expected = diffracted_fine.reshape(16, 8, 22, 8).mean(axis=(1, 3))
    geometric = geometric_fine.reshape(16, 8, 22, 8).mean(axis=(1, 3))
    for engine, budget in (("light_trace", 1 << 15), ("mitsuba_forward", 1 << 15), ("mitsuba", 1 << 12)):
        _, (a, b) = render(coarse, engine, True, budget)
        noise = np.sqrt(np.mean((a - b) ** 2) / 2)
        image = 0.5 * (a + b)
        assert np.sqrt(np.mean((image - expected) ** 2)) < 1.5 * noise, engine
        assert np.sqrt(np.mean((image - geometric) ** 2)) > 10 * noise, engine


@pytest.mark.parametrize("engine", FORWARD)
def test_the_reported_variance_is_the_renders_noise(bench_and_tracer, engine):
    """The rays' sum of squares bounds the scatter between seeds (stratified rays scatter a
    little less); with passes, the variance is scaled to their own scatter; passes merge."""
    from optics_sim.render.engine import merge_passes, render_steps

    bench, tracer = bench_and_tracer
    renderer = make_engine(bench, render_cfg(engine=engine, rays_per_mirror=256), tracer=tracer)
    pattern = _pattern(bench)
    t = 0.5 * bench.galvo.duration_s
    renders = [renderer.render(pattern, t, t + 1e-6, seed=seed, variance=True) for seed in range(1, 9)]
    images = np.stack([image for image, _ in renders])
    reported = np.mean([variance for _, variance in renders], axis=0)
    lit = images.mean(0) > 0.2 * images.mean(0).max()
    ratio = images.var(axis=0, ddof=1)[lit].mean() / reported[lit].mean()
    assert 0.6 < ratio < 1.1

    timeline = [(t, t + 1e-6, 0)]
    eight = render_steps(renderer, pattern[None], timeline, passes=8)
    assert eight.exposure_variance.sum() / eight.ray_variance.sum() == pytest.approx(ratio, rel=0.25)
    one = render_steps(renderer, pattern[None], timeline)
    np.testing.assert_array_equal(one.exposure_variance, one.ray_variance)
    two = render_steps(renderer, pattern[None], timeline, passes=2, first_pass=1)
    merged = merge_passes(one, two)
    assert merged.passes == 3 and merged.pass_exposures.shape[0] == 3
    np.testing.assert_allclose(merged.ray_variance.sum(), one.ray_variance.sum() / 3, rtol=0.05)
    np.testing.assert_allclose(merged.images[0], (one.images[0] + 2 * two.images[0]) / 3, rtol=1e-5, atol=1e-12)
    assert not np.array_equal(one.images, two.images)  # the passes have their own seeds
    np.testing.assert_array_equal(one.pass_exposures[0], eight.pass_exposures[0])  # pass 0: the same seeds


@pytest.mark.parametrize("engine", ["mitsuba_forward", "mitsuba"])
def test_an_engine_leaves_nothing_held_once_its_scene_is_built(bench_and_tracer, engine):
    """Held on, every bench of a long study kept its tracer for the life of the process."""
    from optics_sim.render import plugins

    bench, tracer = bench_and_tracer
    before = dict(plugins._HELD)
    renderer = make_engine(bench, render_cfg(engine=engine, budget=4), tracer=tracer)
    assert plugins._HELD == before
    assert renderer.render(_pattern(bench), 0.0, 1e-6, seed=1).sum() > 0


@pytest.mark.parametrize("layout", ["diamond", "square"])
def test_ray_starts_cover_the_reflecting_polygon_uniformly_and_waste_none(layout):
    """Sampled on the outline with the clipped part weighted 0, the enlarged diamonds lost 15 %
    of their rays; through the fan of triangles every ray lands on the mirror, at uniform density."""
    import drjit as dr
    import mitsuba as mi

    from optics_sim.optics.dmd import DMDConfig, clip_to_cell
    from optics_sim.render.mirror_sampling import MirrorSampler

    mi.set_variant(render_cfg().variant)
    dmd = DMDConfig(rows=3, cols=3, layout=layout)
    sampler = MirrorSampler(dmd)
    pattern = np.zeros((3, 3), np.float32)
    pattern[1, 1] = 1.0
    table = sampler.allocate(pattern, 20_000, seed=4)
    starts = sampler.starts(table, 0.0, 1e-4, lambda u: 500.0 + 0.0 * u)
    dr.eval(starts.xy_mm)
    x, y = dmd.pixel_centres_mm()
    points = np.stack([np.asarray(starts.xy_mm.x) - x[1, 1], np.asarray(starts.xy_mm.y) - y[1, 1]], axis=1)
    polygon = clip_to_cell(dmd.mirror_outline_mm(), dmd.neighbour_offsets_mm())
    edges = np.roll(polygon, -1, axis=0) - polygon
    inside = np.all(edges[:, 0] * (points[:, None, 1] - polygon[:, 1]) - edges[:, 1] * (points[:, None, 0]
                                                                                        - polygon[:, 0]) >= -1e-7,
                    axis=1)
    assert inside.all() and sampler.mirror_area_mm2 == pytest.approx(0.92 * dmd.pitch_mm * dmd.row_pitch_mm)
    # uniform: each quadrant about the centre holds its share of the polygon's area (a quarter, by symmetry)
    quadrants = np.bincount((points[:, 0] > 0) * 2 + (points[:, 1] > 0), minlength=4) / len(points)
    np.testing.assert_allclose(quadrants, 0.25, atol=0.01)
    ring = np.mean(np.hypot(*points.T) < 0.25 * dmd.pitch_mm)  # a disc inside the mirror: its area share
    assert ring == pytest.approx(np.pi * (0.25 * dmd.pitch_mm) ** 2 / sampler.mirror_area_mm2, rel=0.05)
