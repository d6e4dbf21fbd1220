"""Renders through the ideal stand-in relay: eq. 1, single micromirrors, motion blur, compile once."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MITSUBA_ENGINES, constant_drive, render_cfg, small_bench, staircase_drive
from standin import ParaxialRelay

from optics_sim.render.engine import make_engine, render_steps
from physics import StreakOperator

PITCH_DMD_MM = 10.8e-3


@pytest.mark.parametrize("engine", MITSUBA_ENGINES)
def test_streak_equals_eq1_resampled_to_the_sensor_grid(engine):
    # One DMD pixel images onto 2 x 2 sensor pixels and the staircase drive shifts by one
    # DMD pixel per frame: the ideal bench then is eq. 1 upsampled by 2.
    rows, cols, T = 8, 8, 4
    m = 2 * 5.5e-3 / PITCH_DMD_MM
    relay = ParaxialRelay(magnification=m, na=0.07)
    period = 1e-4
    step_rad = 2 * 5.5e-3 / (2 * relay.f4_mm)
    roi = (2 * rows, 2 * (cols + T - 1))
    bench = small_bench(rows=rows, cols=cols, roi=roi, offset=(roi[1] / 2 * 5.5e-3 - 44e-3, 0.0))
    rng = np.random.default_rng(1)
    video = rng.random((T, rows, cols)).astype(np.float32)
    mask = (rng.random((rows, cols)) < 0.5).astype(np.float32)
    timeline = [(k * period, (k + 1) * period, k) for k in range(T)]
    spp = 32
    renderer = make_engine(bench, render_cfg(engine=engine, budget=spp if engine == "mitsuba" else 4096,
                                             sampler="independent"),
                           tracer=relay, angle_at=staircase_drive(period, step_rad))
    exposure = render_steps(renderer, video * mask, timeline).exposure_j_per_mm2 / period
    scale = relay.irradiance_per_radiance * renderer.throughput.total  # the efficiency beyond the geometry
    op = StreakOperator(mask, T)
    expected = np.kron(op.forward(video), np.ones((2, 2))) * scale
    err = np.abs(exposure - expected)
    if engine == "mitsuba_forward":
        # Rays in proportion to the grey levels: no blend noise, only the rays' count noise
        # (4096 per mirror of value 1, about 1000 per sensor pixel, stratified).
        assert err.max() < 0.01 * expected.max()  # measured 0.26 %
        assert err.mean() < 0.002 * expected.max()  # measured 0.05 %
        return
    # Grey mirrors blend on and off per sample: Bernoulli noise w (1 - w) / spp per step.
    shown = video * mask
    variance = np.kron(op.forward(shown * (1 - shown) / np.where(mask > 0, mask, 1)), np.ones((2, 2)))
    sigma = scale * np.sqrt(variance / spp)
    assert np.all(err <= 5 * sigma + 1e-3 * expected.max()), (err / (sigma + 1e-12)).max()
    assert err.mean() < 1.5 * sigma.mean()


SINGLE_MIRROR_BUDGET = {"mitsuba": 256, "mitsuba_forward": 1 << 16}
EXPECTED_SUBSAMPLES = 128  # per pixel and axis: the expected image's edges to 1/128 pixel


def _single_mirror(layout: str, fill: float, engine: str = "mitsuba") -> tuple[np.ndarray, np.ndarray]:
    """Rendered and expected (geometric) image of the centre mirror of a 3 x 3 DMD."""
    from optics_sim.render.scene import _inside_convex

    m, pitch_s = 4.0, 5.5e-3
    relay = ParaxialRelay(magnification=m, na=0.01)  # object side 0.04: inside the LED's cover
    bench = small_bench(rows=3, cols=3, layout=layout, fill=fill, roi=(16, 16))
    x_c, y_c = (c[1, 1] for c in bench.dmd.pixel_centres_mm())
    bench = small_bench(rows=3, cols=3, layout=layout, fill=fill, roi=(16, 16), offset=(m * x_c, m * y_c))
    renderer = make_engine(bench, render_cfg(engine=engine, budget=SINGLE_MIRROR_BUDGET[engine],
                                             sampler="independent", texels_per_pitch=32),
                           tracer=relay, angle_at=constant_drive(0.0))
    pattern = np.zeros((3, 3), np.float32)
    pattern[1, 1] = 1.0
    # The geometry alone: the optical efficiency beyond it (which depends on the mirror's shape) divided out.
    image = renderer.render(pattern, 0.0, 1e-4) / renderer.throughput.total
    # Expected: per-pixel area of the magnified mirror outline (the ROI is centred on
    # the mirror, which sits half a pitch right of the origin in the diamond layout).
    sub = (np.arange(EXPECTED_SUBSAMPLES) + 0.5) / EXPECTED_SUBSAMPLES
    j = np.arange(16)
    u = ((j[:, None] + sub[None, :]).ravel() - 8) * pitch_s
    uu, vv = np.meshgrid(u, -u)
    inside = _inside_convex(np.stack([uu / m, vv / m], -1), bench.dmd.mirror_outline_mm())
    n = EXPECTED_SUBSAMPLES
    expected = inside.reshape(16, n, 16, n).mean(axis=(1, 3)) * relay.irradiance_per_radiance
    return image, expected


@pytest.mark.parametrize("engine", MITSUBA_ENGINES)
@pytest.mark.parametrize(("layout", "fill"), [("square", 1.0), ("square", 0.5), ("diamond", 0.5)])
def test_single_micromirror_image_matches_its_outline(layout, fill, engine):
    image, expected = _single_mirror(layout, fill, engine)
    full = expected.max()
    cover = expected / full
    if engine == "mitsuba":
        sigma = full * np.sqrt(cover * (1 - cover) / 256)
        texel = 0.03 * full  # the texture resolves the outline to 1/32 pitch = 1/4 pixel here
        assert np.all(np.abs(image - expected) <= 5 * sigma + texel)
    else:
        # Rays on the exact outline, about 1000 per pixel: their count noise (~1.5 % at the
        # edges, 0.3 % inside) stays below 3 %, which a shift of the outline by 1/30 pixel exceeds.
        assert np.all(np.abs(image - expected) <= 0.03 * full)
    assert image.sum() == pytest.approx(expected.sum(), rel=0.02 if engine == "mitsuba" else 3e-3)


@pytest.mark.parametrize("engine", MITSUBA_ENGINES)
def test_fill_factor_scales_power_and_diamond_differs_from_square(engine):
    square, _ = _single_mirror("square", 1.0, engine)
    half, _ = _single_mirror("square", 0.5, engine)
    diamond, _ = _single_mirror("diamond", 0.5, engine)
    assert half.sum() / square.sum() == pytest.approx(0.5, rel=0.02)
    assert diamond.sum() == pytest.approx(half.sum(), rel=0.02)
    # Same area, different shape: the diamond's column profile is a triangle, not flat.
    prof_sq, prof_di = half.sum(0), diamond.sum(0)
    assert prof_di.max() / prof_di.sum() > 1.2 * prof_sq.max() / prof_sq.sum()


@pytest.mark.parametrize("engine", MITSUBA_ENGINES)
def test_galvo_sweep_within_a_step_is_motion_blur(engine):
    relay = ParaxialRelay(magnification=0.668)
    bench = small_bench(rows=5, cols=5, roi=(12, 48))
    pattern = np.zeros((5, 5), np.float32)
    pattern[:, 2] = 1.0  # one column of mirrors: many samples per sensor column
    sweep_mm = 0.1  # image motion within the step
    rate = sweep_mm / (2 * relay.f4_mm) / 1e-4
    blurred = make_engine(bench, render_cfg(engine=engine, budget=256 if engine == "mitsuba" else 4096),
                          tracer=relay, angle_at=lambda t: (t - 5e-5) * rate).render(pattern, 0.0, 1e-4)
    u = (np.arange(48) - 23.5) * 5.5e-3
    profile = blurred.sum(0)
    mean = np.sum(profile * u) / profile.sum()
    var = np.sum(profile * (u - mean) ** 2) / profile.sum()
    dot = 0.668 * 10.8e-3
    assert mean == pytest.approx(0.0, abs=0.02 * sweep_mm)
    assert var == pytest.approx((sweep_mm**2 + dot**2) / 12, rel=0.1)  # uniform streak (x) the dot


@pytest.mark.parametrize("engine", MITSUBA_ENGINES)
def test_kernel_compiles_once_across_steps(engine):
    import drjit as dr

    relay = ParaxialRelay()
    bench = small_bench(rows=4, cols=4, roi=(8, 8))
    renderer = make_engine(bench, render_cfg(engine=engine, budget=4), tracer=relay, angle_at=constant_drive(0.0))
    # Two steps first: the first step's kernels may also hold work an earlier test left queued.
    renderer.render(np.ones((4, 4), np.float32), 0.0, 1e-4, seed=0)
    renderer.render(np.where(np.eye(4) > 0, 1.0, 0.5).astype(np.float32), 1e-4, 3e-4, seed=7)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()  # clear
        # Another pattern (the forward engine then traces another number of rays), window and seed.
        renderer.render(np.where(np.arange(16).reshape(4, 4) % 3 > 0, 1.0, 0.25).astype(np.float32), 3e-4, 4e-4,
                        seed=11)
        history = dr.kernel_history([dr.KernelType.JIT])
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert history and all(k["cache_hit"] for k in history)


def test_vignetted_rays_give_zeros_not_nan():
    class Vignetting(ParaxialRelay):
        def trace_from_sensor(self, uv, pupil, wl, angle):
            import drjit as dr

            o, d, w = super().trace_from_sensor(uv, pupil, wl, angle)
            return o, d, dr.select(pupil.x < 0.5, w, dr.nan)

    bench = small_bench(rows=4, cols=4, roi=(8, 8))
    renderer = make_engine(bench, render_cfg(spp=8), tracer=Vignetting(), angle_at=constant_drive(0.0))
    image = renderer.render(np.ones((4, 4), np.float32), 0.0, 1e-4)
    assert np.all(np.isfinite(image)) and image.max() > 0


def test_a_dmd_whose_orders_miss_the_pupil_is_named():
    """At a 1 um pitch no diffraction order enters the relay; the render failed on a zero radiance bound."""
    import dataclasses

    from physics._validate import ParameterError

    bench = small_bench(rows=4, cols=4, roi=(8, 8))
    bench = dataclasses.replace(bench, dmd=dataclasses.replace(bench.dmd, pitch_um=1.0))
    with pytest.raises(ParameterError, match=r"bench.dmd.pitch_um=1.0 .*diffraction orders reach the relay's pupil"):
        make_engine(bench, render_cfg(engine="mitsuba_forward", budget=4), tracer=ParaxialRelay(magnification=1.0,
                                                                                                na=0.07))
