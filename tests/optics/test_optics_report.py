"""Diffraction kernels and the optics report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from benches import standalone_bench

from optics_sim.optics import diffraction


def test_airy_first_zero():
    na, wl = 0.1, 500.0
    r0 = diffraction.airy_zero_um(wl, na) * 1e-3
    assert diffraction.airy_intensity(r0, wl, na) < 1e-6
    assert diffraction.airy_intensity(0.0, wl, na) == 1.0


def test_psf_kernel_keeps_its_energy_and_widens_with_wavelength():
    bench = standalone_bench()
    k5 = diffraction.psf_kernel(bench, 500.0, na=0.05)
    k6 = diffraction.psf_kernel(bench, 650.0, na=0.05, size=k5.shape[0])
    assert k5.shape[0] % 2 == 1
    assert 0.995 <= k5.sum() <= 1.0  # nothing renormalised: the kernel holds 99.5 % of the energy
    # The paper's relay (NA 0.115, 525 nm, 5.5 um pixels): a centred point leaves 84 % in its pixel.
    central = diffraction.psf_kernel(bench, 525.0, na=0.115, oversample=32)
    assert central[central.shape[0] // 2, central.shape[0] // 2] == pytest.approx(0.844, abs=2e-3)
    np.testing.assert_allclose(k5, k5.T, atol=1e-15)
    c = k5.shape[0] // 2
    assert k6[c, c] < k5[c, c]


def test_psf_kernel_approaches_a_delta_for_large_na():
    k = diffraction.psf_kernel(standalone_bench(), 525.0, na=0.9, size=3)
    assert k[1, 1] > 0.95  # the Airy tails keep a few per cent outside


def test_report_has_the_issue_keys(tmp_path):
    from optics_sim.optics.report import write_optics_report

    summary = write_optics_report(standalone_bench(), tmp_path)
    data = json.loads((tmp_path / "optics.json").read_text())
    for name in ("AC508-075-A", "AC127-050-A"):
        for key in ("efl_mm", "bfl_mm"):
            assert set(data["lenses"][name][key]) == {"486.1", "525.0", "656.3"}
    assert data["relay1_magnification"] == pytest.approx(-0.668, rel=1e-2)
    # NA 0.115 at 525 nm on 5.5 um pixels: the pixel-integrated Airy pattern keeps 84 %.
    assert data["central_pixel_energy"]["ideal"] == pytest.approx(0.843, abs=5e-3)
    assert 0 < data["central_pixel_energy"]["centre"] < data["central_pixel_energy"]["ideal"]
    assert data["galvo_shear_mm_per_rad"] == pytest.approx(150.0, rel=2e-2)
    assert set(data["rms_spot_um"]) == {"centre", "half", "edge"}
    assert all((tmp_path / f).stat().st_size > 1000 for f in
               ("spots.png", "distortion.png", "relative_illumination.png", "psf_kernels.png"))
    assert summary["rms_spot_um"] == data["rms_spot_um"]


@pytest.fixture(scope="module")
def real_tracer():
    from optics_sim.optics.tracer import RelayTracer

    return RelayTracer(standalone_bench())


def test_wavefront_defocus_term(real_tracer):
    """Moving the sensor by delta adds -delta (1 - cos theta) to the wavefront."""
    import dataclasses

    from optics_sim.optics.tracer import RelayTracer

    delta_mm = 0.4
    moved = RelayTracer(dataclasses.replace(standalone_bench(), defocus_um=delta_mm * 1e3))
    a = diffraction.wavefront_psf(real_tracer, (0.0, 0.0), 525.0, n_pupil=32, size=5)
    b = diffraction.wavefront_psf(moved, (0.0, 0.0), 525.0, n_pupil=32, size=5)
    sin2 = np.sum(a.pupil_xy ** 2, axis=0) / a.radius_mm ** 2
    expected = -delta_mm * (1.0 - np.sqrt(1.0 - sin2)) / 525e-6
    expected -= expected.mean()
    change = b.opd_waves - a.opd_waves
    assert np.abs(expected).max() > 2.0  # a real test: several waves of defocus
    np.testing.assert_allclose(change, expected, atol=0.03 * np.abs(expected).max())


def test_wavefront_psf_of_the_aberrated_relay(real_tracer):
    from optics_sim.optics import analysis

    w = diffraction.wavefront_psf(real_tracer, (0.0, 0.0), 525.0, n_pupil=64)
    k = w.kernel
    assert k.sum() == pytest.approx(1.0)
    assert 0.0 < w.strehl < 0.3 and w.rms_opd_waves > 0.3  # far from diffraction-limited
    yy, xx = np.mgrid[:k.shape[0], :k.shape[1]]
    cy, cx = (k * yy).sum(), (k * xx).sum()
    rms_um = np.sqrt((((yy - cy) ** 2 + (xx - cx) ** 2) * k).sum()) * 5.5
    geo = analysis.spot(real_tracer, (0.0, 0.0)).rms_radius_um
    assert rms_um == pytest.approx(geo, rel=0.25)


def test_wavefront_psf_refuses_ideal_lenses():
    from optics_sim.optics.tracer import RelayTracer
    from physics._validate import ParameterError

    with pytest.raises(ParameterError, match="tracer"):
        diffraction.wavefront_psf(RelayTracer(standalone_bench(), ideal=True), (0, 0), 525.0)


def test_relative_illumination_is_converged():
    """The corner value of the default bench does not move with the pupil sampling (a square
    grid's moved by 3.5 % between 64 x 64 and 96 x 96)."""
    from optics_sim.optics import analysis
    from optics_sim.optics.tracer import cached_tracer

    tracer = cached_tracer(standalone_bench())
    values = [analysis.relative_illumination(tracer, pupil_samples=n)[1].min() for n in (16384, 65536, 262144)]
    assert max(values) - min(values) < 3e-4
    assert 0.98 < values[-1] < 0.995
