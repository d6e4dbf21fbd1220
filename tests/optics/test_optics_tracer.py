"""The tracer contract used by the Mitsuba sensor plugin (docs/architecture.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from benches import standalone_bench

from optics_sim.optics import analysis
from optics_sim.optics.tracer import Array2f, Array2f64, Float, Float64, RelayTracer


@pytest.fixture(scope="module")
def tracer():
    return RelayTracer(standalone_bench())


def _trace(tracer, u, v, n, *, angle=0.0, wavelength=525.0, seed=0):
    rng = np.random.default_rng(seed)
    uv = Array2f(np.full(n, u, np.float32), np.full(n, v, np.float32))
    pupil = Array2f(rng.random(n, np.float32), rng.random(n, np.float32))
    o, d, w = tracer.trace_from_sensor(uv, pupil, Float(wavelength), Float(angle))
    return np.asarray(o), np.asarray(d), np.asarray(w)


def _dmd_hit(o, d):
    return o[0] - o[2] * d[0] / d[2], o[1] - o[2] * d[1] / d[2]


def test_rays_leave_in_front_of_lens1_towards_the_dmd(tracer):
    o, d, w = _trace(tracer, 0.3, -0.2, 20000)
    assert o.dtype == np.float32
    assert np.allclose(o[2], tracer.z_exit_mm)
    assert 0 < tracer.z_exit_mm < tracer.layout.surfaces[0].s_mm
    assert np.all(d[2] < 0)
    np.testing.assert_allclose(np.linalg.norm(d, axis=0), 1.0, atol=1e-5)
    assert 0.5 < np.mean(w > 0) < 1.0  # aimed at the stop: few rays wasted, some clipped
    dead = w == 0
    assert np.all(d[:, dead] == np.array([[0.0], [0.0], [-1.0]]))


def test_sensor_point_maps_upright_to_dmd_point(tracer):
    u, v = 0.4, -0.25
    o, d, w = _trace(tracer, u, v, 20000)
    x, y = _dmd_hit(o[:, w > 0], d[:, w > 0])
    m = tracer.layout.magnification
    assert np.average(x, weights=w[w > 0]) == pytest.approx(u / m, rel=2e-2)
    assert np.average(y, weights=w[w > 0]) == pytest.approx(v / m, rel=2e-2)


def test_on_axis_irradiance_is_pi_na_squared(tracer):
    _, _, w = _trace(tracer, 0.0, 0.0, 200000)
    na = analysis.working_na(tracer)
    assert w.mean() == pytest.approx(np.pi * na * na, rel=2e-2)


def test_a_galvo_mirror_that_is_the_stop_narrows_the_na_along_the_sweep_only():
    """Seen along the beam a round mirror at 45 degrees is an ellipse: 0.71 of the aimed pupil
    passed a 5 mm mirror, but the NA (and the Airy pattern) of a round stop was taken."""
    import math

    from optics_sim.optics.galvo import GalvoConfig
    from optics_sim.render.psf_offsets import diffraction_offsets

    small = RelayTracer(standalone_bench(ideal=True, galvo=GalvoConfig(mirror_diameter_mm=5.0)))
    assert small.working_na_sweep == pytest.approx(small.working_na * math.cos(math.radians(45.0)), rel=0.02)
    _, _, w = _trace(small, 0.0, 0.0, 200000)
    assert w.mean() == pytest.approx(np.pi * small.working_na * small.working_na_sweep, rel=0.03)  # the ellipse
    airy = diffraction_offsets("airy", small)
    assert airy.stretch_u == pytest.approx(small.working_na / small.working_na_sweep)
    default = RelayTracer(standalone_bench())
    assert default.working_na_sweep == default.working_na and diffraction_offsets("airy", default).stretch_u == 1.0


@pytest.mark.parametrize("u, angle", [(0.0, 0.0), (0.95, 0.0), (1.0, 5e-4)])
def test_pupil_sampling_covers_the_whole_beam(u, angle):
    """A wider sampled pupil finds no extra light: the aimed disc holds the whole beam."""
    tight = RelayTracer(standalone_bench(focus="paraxial"))
    wide = RelayTracer(standalone_bench(focus="paraxial", pupil_margin=0.5))
    e = [_trace(t, u, 0.7 * u, 200000, angle=angle)[2].mean() for t in (tight, wide)]
    assert e[0] == pytest.approx(e[1], rel=1e-2)


def test_galvo_angle_and_wavelength_are_per_ray(tracer):
    n = 4000
    rng = np.random.default_rng(3)
    uv = Array2f(np.zeros(n, np.float32), np.zeros(n, np.float32))
    pupil = Array2f(rng.random(n, np.float32), rng.random(n, np.float32))
    angles = np.where(np.arange(n) % 2 == 0, -2e-3, 2e-3).astype(np.float32)
    o, d, w = (np.asarray(a) for a in tracer.trace_from_sensor(uv, pupil, Float(525.0),
                                                                 Float(angles)))
    x, _ = _dmd_hit(o, d)
    ok = w > 0
    shift = x[ok & (angles > 0)].mean() - x[ok & (angles < 0)].mean()
    # image moves to +u with the angle, so a fixed sensor point sees DMD points at -x
    expected = -2 * tracer.layout.f4_mm * 4e-3 / tracer.layout.magnification
    assert shift == pytest.approx(expected, rel=2e-2)
    wl = np.where(np.arange(n) % 2 == 0, 486.1, 656.3).astype(np.float32)
    o, d, w = (np.asarray(a) for a in tracer.trace_from_sensor(uv, pupil, Float(wl), Float(0.0)))
    assert not np.allclose(d[0][wl < 500], d[0][wl > 500])


def test_rays_outside_the_field_are_vignetted(tracer):
    _, _, w = _trace(tracer, 20.0, 0.0, 2000)  # far outside lens 4's clear aperture
    assert np.all(w == 0)


def test_float32_lands_close_to_float64(tracer):
    n = 2000
    rng = np.random.default_rng(5)
    u = rng.uniform(-1, 1, n)
    v = rng.uniform(-1, 1, n)
    p = rng.random((2, n))
    res = []
    for A2, F in ((Array2f, Float), (Array2f64, Float64)):
        o, d, w = tracer.trace_from_sensor(A2(u, v), A2(p[0], p[1]), F(525.0), F(1e-4))
        res.append((np.asarray(_dmd_hit(np.asarray(o, float), np.asarray(d, float))),
                    np.asarray(w) > 0))
    ok = res[0][1] & res[1][1]
    assert np.abs(res[0][0][:, ok] - res[1][0][:, ok]).max() < 1e-3  # < 1 um on the DMD


def test_tilted_sensor_defocuses_off_axis_only():
    bench = standalone_bench(ideal=True, focus="paraxial")
    tilted = RelayTracer(dataclasses.replace(bench, sensor_tilt_deg=(0.0, 2.0)))
    flat = RelayTracer(bench)
    edge = (1.3, 0.0)
    assert analysis.spot(flat, edge, n_pupil=12).rms_radius_um < 0.1
    assert analysis.spot(tilted, (0.0, 0.0), n_pupil=12).rms_radius_um < 0.1
    # 0.87 mm image height * tan(2 deg) = 30 um of defocus at NA 0.115
    assert analysis.spot(tilted, edge, n_pupil=12).rms_radius_um > 1.0
