"""The relay against Optiland and against its own paraxial data."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from benches import standalone_bench

from optics_sim.optics import analysis
from optics_sim.optics.lenses import CATALOGUE
from optics_sim.optics.tracer import RelayTracer

optiland_models = pytest.importorskip("optiland_models")
WAVELENGTHS = (486.1, 525.0, 656.3)


@pytest.fixture(scope="module")
def tracer():
    return RelayTracer(standalone_bench())


@pytest.mark.parametrize("name", sorted(CATALOGUE))
@pytest.mark.parametrize("wavelength", WAVELENGTHS)
def test_efl_bfl_match_optiland(name, wavelength):
    lens = CATALOGUE[name]
    back = 100.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        o = optiland_models.lens_optic(lens, wavelength, back_mm=back)
        efl, bfl = float(o.paraxial.f2()), float(o.paraxial.F2()) + back
    ours = lens.paraxial(wavelength)
    assert ours.efl_mm == pytest.approx(efl, rel=1e-3)
    assert ours.bfl_mm == pytest.approx(bfl, rel=1e-3)


def test_relay1_magnification_from_chief_rays(tracer):
    traced = analysis.relay1_magnification(tracer)
    assert traced < 0  # inverted intermediate image
    assert traced == pytest.approx(tracer.layout.relay1_magnification, rel=5e-3)
    assert tracer.layout.relay1_magnification == pytest.approx(-50.0 / 75.0, rel=5e-3)


def test_galvo_shear_is_twice_f4(tracer):
    shear = analysis.galvo_shear_mm_per_rad(tracer)
    assert shear > 0  # positive drive moves the image towards +u
    assert shear == pytest.approx(2.0 * tracer.layout.f4_mm, rel=1e-2)


def test_rms_spots_match_optiland_unfolded(tracer):
    fields = analysis.field_points_mm(tracer.bench)
    ours = analysis.rms_spots_um(tracer, n_pupil=48)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        o = optiland_models.relay_optic(tracer.layout, tracer.s_sensor_mm, 525.0,
                                        tracer.stop_s_mm, [xy[0] for xy in fields.values()])
        theirs = optiland_models.rms_spots_um(o, num_points=48)
    for (name, value), ref in zip(ours.items(), theirs, strict=True):
        assert value == pytest.approx(ref, rel=0.1), name


def test_identical_rays_land_where_optiland_lands_them(tracer):
    from optiland.rays import RealRays

    from optics_sim.optics.tracer import Array2f64, Float64

    fields = analysis.field_points_mm(tracer.bench)
    g = (np.arange(8) + 0.5) / 8
    px, py = (a.ravel() for a in np.meshgrid(g, g))
    x0 = np.full(px.size, fields["edge"][0])
    xy = Array2f64(x0, np.zeros_like(x0))
    d = tracer.directions_from_dmd(xy, Array2f64(px, py), Float64(656.3), Float64(0.0))
    uv, _, valid = tracer.trace_from_dmd(xy, Array2f64(px, py), Float64(656.3), Float64(0.0),
                                         aim="stop")
    d = np.asarray(d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        o = optiland_models.relay_optic(tracer.layout, tracer.s_sensor_mm, 656.3,
                                        tracer.stop_s_mm, [0.0])
        z0 = float(np.asarray(o.surface_group.positions).ravel()[0])
        rays = RealRays(x0, np.zeros_like(x0), np.full_like(x0, z0), d[0], d[1], d[2],
                        np.ones_like(x0), np.full_like(x0, 0.6563))
        o.surface_group.trace(rays)
        xo = np.asarray(o.surface_group.x[-1])
    ok = np.asarray(valid)
    assert ok.all()
    np.testing.assert_allclose(np.asarray(uv.x), xo, atol=1e-8)


def test_ideal_lenses_give_point_spots():
    tracer = RelayTracer(standalone_bench(), ideal=True)
    spots = analysis.rms_spots_um(tracer, wavelengths_nm=[505.0, 525.0, 545.0], n_pupil=16)
    assert max(spots.values()) < 0.1
    real = analysis.rms_spots_um(RelayTracer(standalone_bench()), n_pupil=16)
    assert min(real.values()) > 1.0  # the aberrations are really switched off


def test_best_focus_beats_paraxial_focus():
    best = RelayTracer(standalone_bench())
    par = RelayTracer(dataclasses.replace(standalone_bench(), focus="paraxial"))
    wls = [505.0, 525.0, 545.0]
    b = analysis.rms_spots_um(best, wavelengths_nm=wls, n_pupil=16, aim="paraxial")
    p = analysis.rms_spots_um(par, wavelengths_nm=wls, n_pupil=16, aim="paraxial")
    assert sum(v * v for v in b.values()) < sum(v * v for v in p.values())
    shifted = RelayTracer(dataclasses.replace(standalone_bench(), defocus_um=100.0))
    assert shifted.s_sensor_mm - best.s_sensor_mm == pytest.approx(0.1, abs=1e-9)


def _encircled_energy(image: np.ndarray, spacing_um: float, radii_um) -> np.ndarray:
    """Share of ``image``'s light within each radius of its centroid (samples ``spacing_um`` apart)."""
    coords = np.arange(image.shape[0]) * spacing_um
    x, y = np.meshgrid(coords, coords)
    w = image / image.sum()
    r = np.hypot(x - (w * x).sum(), y - (w * y).sum())
    return np.array([w[r <= radius].sum() for radius in radii_um])


RADII_UM = np.array([5.5, 8.25, 11.0, 16.5, 22.0])


@pytest.fixture(scope="module")
def wave_optics():
    """A tracer sampling the sensor at 0.5 um, and the encircled energy (at ``RADII_UM``) of its wavefront PSF
    at the centre, half and edge of the field, 525 nm."""
    from optics_sim.optics.diffraction import wavefront_psf

    fine = RelayTracer(dataclasses.replace(standalone_bench(), sensor_pitch_um=0.5))
    fields = analysis.field_points_mm(fine.bench)
    energy = {name: _encircled_energy(wavefront_psf(fine, xy, 525.0, n_pupil=96, oversample=1).kernel, 0.5,
                                      RADII_UM) for name, xy in fields.items()}
    return fine, fields, energy


def test_wavefront_psf_matches_optilands_fft_psf(wave_optics):
    """The PSF from the traced optical path differences (sampled on a 0.5 um grid) against Optiland's FFT PSF
    of the same relay at the centre, half and edge of the field, 525 nm: encircled energy about the centroid
    from 5.5 um (one sensor pixel) to 22 um within 5 % (measured: within 2.4 %, at the centre's 8.25 um)."""
    from optiland.psf import FFTPSF

    fine, fields, energy = wave_optics
    heights = [xy[0] for xy in fields.values()]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        o = optiland_models.relay_optic(fine.layout, fine.s_sensor_mm, 525.0, fine.stop_s_mm, heights)
        for name, xy in fields.items():
            psf = FFTPSF(o, (0.0, xy[0] / max(heights)), 0.525, num_rays=128, grid_size=1024)
            spacing = 0.525 * psf._get_working_FNO() / (psf.grid_size / (psf.num_rays - 1))
            theirs = _encircled_energy(np.asarray(psf.psf, float), float(spacing), RADII_UM)
            np.testing.assert_allclose(energy[name], theirs, rtol=0.05, err_msg=name)


def test_the_renders_rays_with_airy_offsets_approach_the_wave_optics_psf(wave_optics):
    """The render's diffraction model, each traced ray displaced by a sample of the Airy pattern, against the
    wavefront PSF: encircled energy within 15 % at every field and radius (measured: worst 13 %, at the
    centre's one pixel), and over the three fields closer than the geometric spot alone (mean errors
    measured 5.8 / 3.6 / 4.9 % against 11.8 / 5.9 / 3.3 %: the edge's coma dominates its blur)."""
    from optics_sim.optics.diffraction import airy_radius_mm

    fine, fields, energy = wave_optics
    na = analysis.working_na(fine)
    rng = np.random.default_rng(0)
    mean_errors = []
    for name, xy in fields.items():
        spot = analysis.spot(fine, xy, n_pupil=96)
        u, v = spot.u_mm * 1e3, spot.v_mm * 1e3
        # The Airy offsets average to zero; their rare huge tail samples would move a sample centroid.
        centre = (u.mean(), v.mean())
        repeats = 20
        r = airy_radius_mm(rng.random(u.size * repeats), 525.0, na) * 1e3
        angle = rng.random(r.size) * 2 * np.pi
        blurred = (np.repeat(u, repeats) + r * np.cos(angle), np.repeat(v, repeats) + r * np.sin(angle))
        errors = [np.abs(_point_energy(*points, centre) / energy[name] - 1) for points in ((u, v), blurred)]
        assert errors[1].max() < 0.15, (name, errors[1])
        mean_errors.append([e.mean() for e in errors])
    geometric, with_airy = np.mean(mean_errors, axis=0)
    assert with_airy < 0.75 * geometric


def _point_energy(u, v, centre) -> np.ndarray:
    """Share of the points within each of ``RADII_UM`` of ``centre``."""
    r = np.hypot(u - centre[0], v - centre[1])
    return np.array([np.mean(r <= radius) for radius in RADII_UM])
