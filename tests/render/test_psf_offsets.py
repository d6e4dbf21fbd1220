"""The render's two diffraction models (optics_sim.render.psf_offsets) against the wavefront PSF."""

import numpy as np
import pytest
from benches import standalone_bench

from optics_sim.optics.diffraction import wavefront_psf, wavefront_psf_grid
from optics_sim.optics.dmd import DMDConfig
from optics_sim.optics.tracer import RelayTracer
from optics_sim.render.config import RenderConfig
from optics_sim.render.engine import make_engine
from optics_sim.render.mirror_sampling import RayStarts, relay_rays
from optics_sim.render.psf_offsets import AiryOffsets, WavefrontOffsets, diffraction_offsets
from physics._validate import ParameterError

RADII_UM = np.array([5.5, 8.25, 11.0, 16.5, 22.0])


def _landing_energy(tracer, diffraction, xy, n=300_000, seed=0):
    """Encircled energy about the centroid (at RADII_UM) of ``n`` rays from DMD point ``xy`` at 525 nm."""
    from drjit.llvm.ad import Array2f, Float

    rng = np.random.default_rng(seed)

    def uniform():
        return Float(rng.random(n).astype(np.float32))

    def constant(value):
        return Float(np.full(n, value, np.float32))

    starts = RayStarts(xy_mm=Array2f(constant(xy[0]), constant(xy[1])), pupil=Array2f(uniform(), uniform()),
                       t_s=constant(0.0), wavelength_nm=constant(525.0),
                       diffraction=[uniform() for _ in range(5)])
    rays = relay_rays(tracer, lambda t: 0.0 * t, starts, diffraction)
    uv, keep = rays.uv, np.asarray(rays.valid)
    u, v = np.asarray(uv.x)[keep] * 1e3, np.asarray(uv.y)[keep] * 1e3
    r = np.hypot(u - u.mean(), v - v.mean())
    return np.array([(r <= radius).mean() for radius in RADII_UM])


def _psf_energy(fine: np.ndarray, cell_um: float) -> np.ndarray:
    n = fine.shape[0]
    c = (np.arange(n) + 0.5 - n / 2) * cell_um
    x, y = np.meshgrid(c, -c)
    w = fine / fine.sum()
    r = np.hypot(x - (w * x).sum(), y - (w * y).sum())
    return np.array([w[r <= radius].sum() for radius in RADII_UM])


@pytest.fixture(scope="module")
def tracer():
    return RelayTracer(standalone_bench())


def test_wavefront_landing_follows_the_wavefront_psf_between_its_nodes(tracer):
    """Rays landing by the 'wavefront' model against the wavefront PSF traced at their own field (8 times
    oversampled), at a node of the grid (the axis) and at fields between nodes in height and azimuth:
    encircled energy from one to four pixels within 6 % (measured: 1.6 %, 0.6 %, 2.2 %, 4.8 %); the 'airy'
    model is further off at every field (measured 5.5-14 %)."""
    grid = wavefront_psf_grid(tracer)
    wave, airy = WavefrontOffsets(grid), AiryOffsets(tracer.working_na)
    cell_um = tracer.bench.pitch_mm * 1e3 / 8
    for xy in [(0.0, 0.0), (0.35, 0.35), (1.0, -0.5), (-1.2, 1.1)]:
        expected = _psf_energy(wavefront_psf(tracer, xy, 525.0, oversample=8).fine, cell_um)
        wave_error = np.abs(_landing_energy(tracer, wave, xy) / expected - 1).max()
        airy_error = np.abs(_landing_energy(tracer, airy, xy) / expected - 1).max()
        assert wave_error < 0.06, (xy, wave_error)
        assert wave_error < airy_error, (xy, wave_error, airy_error)


def test_the_grid_spans_the_field_and_band_and_each_psf_sums_to_one(tracer):
    grid = wavefront_psf_grid(tracer)
    bench = tracer.bench
    assert grid.heights_mm[0] == 0.0
    assert grid.heights_mm[-1] == pytest.approx(np.hypot(*bench.dmd.half_extent_mm))
    assert tuple(grid.wavelengths_nm[[0, -1]]) == bench.band_nm
    np.testing.assert_allclose(grid.psf.sum(axis=(-1, -2)), 1.0, rtol=1e-9)
    assert grid.cell_mm == pytest.approx(bench.pitch_mm / 4)


def test_wavefront_renders_conserve_the_airy_renders_power():
    """Both models move light, neither makes or loses it: a 32 x 32 pattern rendered forward both ways
    carries the same power within 1 % (measured 0.04 %)."""
    bench = standalone_bench(dmd=DMDConfig(rows=32, cols=32))
    pattern = (np.random.default_rng(0).random((32, 32)) > 0.7).astype(float)
    power = {psf: make_engine(bench, RenderConfig(engine="mitsuba_forward", rays_per_mirror=256,
                                                  diffraction_psf=psf)).render(pattern, 0.0, 1e-4, seed=3).sum()
             for psf in ("airy", "wavefront")}
    assert power["wavefront"] == pytest.approx(power["airy"], rel=0.01)


def test_an_ideal_relays_wavefront_model_is_the_airy_pattern():
    assert isinstance(diffraction_offsets("wavefront", RelayTracer(standalone_bench(), ideal=True)), AiryOffsets)
    assert diffraction_offsets(None, RelayTracer(standalone_bench(), ideal=True)) is None


def test_the_wavefront_model_needs_a_forward_engine_and_an_untilted_sensor():
    with pytest.raises(ParameterError, match="render.diffraction_psf"):
        RenderConfig(engine="mitsuba", diffraction_psf="wavefront")
    with pytest.raises(ParameterError, match="render.diffraction_psf"):
        RenderConfig(diffraction_psf="fourier")
    RenderConfig(engine="mitsuba", diffraction=False, diffraction_psf="wavefront")
    with pytest.raises(ParameterError, match="bench.sensor_tilt_deg"):
        wavefront_psf_grid(RelayTracer(standalone_bench(sensor_tilt_deg=(1.0, 0.0))))


def test_the_airy_pattern_of_an_elliptical_pupil_is_stretched_along_its_short_axis():
    from drjit.llvm.ad import Array2f, Float

    rng = np.random.default_rng(1)
    u = Array2f(Float(rng.random(200_000).astype(np.float32)), Float(rng.random(200_000).astype(np.float32)))
    round_u, round_v = (np.asarray(a) for a in AiryOffsets(0.1)(u, Float(525.0)))
    du, dv = (np.asarray(a) for a in AiryOffsets(0.1, 0.05)(u, Float(525.0)))
    np.testing.assert_allclose(du, 2.0 * round_u, rtol=1e-5, atol=1e-9)
    np.testing.assert_array_equal(dv, round_v)
    assert np.median(np.abs(du)) == pytest.approx(2.0 * np.median(np.abs(dv)), rel=0.05)
