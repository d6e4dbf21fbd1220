"""The DMD as a grating: the mirror transform, the orders' efficiencies against an FFT of a phase screen."""

import dataclasses
import math

import numpy as np
import pytest

from optics_sim.optics.dmd import DMDConfig
from optics_sim.optics.grating import (
    coverage,
    extended_source_share,
    grating_orders,
    mirror_transform,
    pupil_fraction,
    reciprocal_vectors,
    tilt_normal,
)

WL = 525.0


def _incident(layout, incidence_deg=24.0):
    az = 0.0 if layout == "diamond" else math.pi / 4
    i = math.radians(incidence_deg)
    return -np.array([math.sin(i) * math.cos(az), math.sin(i) * math.sin(az), math.cos(i)]), az


@pytest.mark.parametrize("layout, fill", [("square", 0.92), ("diamond", 0.4)])
def test_mirror_transform_is_the_sinc_of_an_unclipped_square(layout, fill):
    dmd = DMDConfig(layout=layout, fill_factor=fill, rows=4, cols=4)
    q = np.random.default_rng(0).normal(scale=800.0, size=(50, 2))
    side = dmd.pitch_mm * math.sqrt(fill)
    angle = math.pi / 4 if layout == "diamond" else 0.0
    u = q[:, 0] * math.cos(angle) + q[:, 1] * math.sin(angle)
    v = -q[:, 0] * math.sin(angle) + q[:, 1] * math.cos(angle)
    expected = side**2 * np.sinc(u * side / (2 * np.pi)) * np.sinc(v * side / (2 * np.pi))
    np.testing.assert_allclose(mirror_transform(q, dmd), expected, atol=1e-12 * side**2 + 1e-9)
    assert coverage(dmd) == pytest.approx(fill, rel=1e-9)


def test_diamond_mirrors_are_clipped_at_their_neighbours_and_still_reflect_their_fill():
    dmd = DMDConfig(layout="diamond", rows=4, cols=4)
    # 10.36 um diamonds on rows 10.8 um apart overlap; clipped as they were, they covered 0.845 of
    # a cell; enlarged until their part within the cell is the fill factor's, they cover 0.92
    assert coverage(dmd) == pytest.approx(0.92, rel=1e-9)
    outline = dmd.mirror_outline_mm()
    assert abs(outline[0, 0]) > 0.5 * dmd.pitch_mm  # reaching past the cell, clipped there
    for fill in (0.5, 0.75, 1.0):
        assert coverage(dataclasses.replace(dmd, fill_factor=fill)) == pytest.approx(fill, rel=1e-6)
    a = dmd.lattice_vectors_mm()
    np.testing.assert_allclose(a @ reciprocal_vectors(dmd).T, np.eye(2), atol=1e-12)


def _phase_screen_coefficients(dmd, incident, azimuth, orders, n=256):
    """Fourier coefficients of one rasterised p x 2p supercell of the tilted-mirror array (FFT)."""
    p = dmd.pitch_mm
    wl_mm = WL * 1e-6
    normal = tilt_normal(dmd, azimuth)
    blaze = incident - 2 * (incident @ normal) * normal
    slope = 2 * np.pi / wl_mm * (-incident[2] + blaze[2]) * math.tan(math.radians(dmd.tilt_deg))
    e = np.array([math.cos(azimuth), math.sin(azimuth)])
    x = (np.arange(n) + 0.5) / n * p - p / 2
    y = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * p - 1.5 * p
    X, Y = np.meshgrid(x, y)
    a1, a2 = dmd.lattice_vectors_mm()
    centres = np.array([i * a1 + j * a2 for i in range(-2, 3) for j in range(-3, 4)])
    points = np.stack([X.ravel(), Y.ravel()], axis=1)
    nearest = np.argmin(((points[:, None] - centres[None]) ** 2).sum(-1), axis=1)
    rel = points - centres[nearest]
    half = dmd.mirror_outline_mm()[0, 0] / math.sqrt(2)  # the diamond's half side (enlarged to fill its cell)
    ru = (rel[:, 0] + rel[:, 1]) / math.sqrt(2)
    rv = (-rel[:, 0] + rel[:, 1]) / math.sqrt(2)
    inside = (np.abs(ru) <= half) & (np.abs(rv) <= half)
    screen = (inside * np.exp(1j * slope * (rel @ e))).reshape(2 * n, n)
    spectrum = np.fft.fft2(screen) / screen.size
    b = reciprocal_vectors(dmd)
    out = []
    for h, k in orders:
        G = h * b[0] + k * b[1]
        ku, kv = int(round(G[0] * p)) % n, int(round(G[1] * 2 * p)) % (2 * n)
        out.append(abs(spectrum[kv, ku]) ** 2)
    return np.array(out)


def test_order_efficiencies_match_an_fft_of_the_mirror_array():
    dmd = DMDConfig(layout="diamond", rows=4, cols=4)
    incident, azimuth = _incident("diamond")
    orders = grating_orders(dmd, WL, incident, azimuth)
    strongest = np.argsort(-orders.efficiency)[:15]
    fft = _phase_screen_coefficients(dmd, incident, azimuth, zip(orders.h[strongest], orders.k[strongest], strict=True))
    np.testing.assert_allclose(orders.efficiency[strongest], fft, atol=2e-3)
    # The blaze: the strongest order leaves near the tilted mirrors' specular beam (the normal).
    assert np.degrees(np.arccos(orders.direction[strongest[0], 2])) < 2.5


def test_orders_carry_the_coverage_and_the_relay_takes_its_share():
    dmd = DMDConfig(layout="square", rows=4, cols=4)
    incident, azimuth = _incident("square")
    orders = grating_orders(dmd, WL, incident, azimuth)
    # Parseval: the propagating orders carry nearly all of the mirrors' coverage.
    assert 0.9 * coverage(dmd) < orders.efficiency.sum() <= coverage(dmd) + 1e-9
    share = pupil_fraction(dmd, WL, incident[None], azimuth, acceptance_slope=math.tan(math.asin(0.077)))
    assert 0.5 < share["into_pupil"] < 1 and share["orders_in_pupil"] >= 1
    wide = pupil_fraction(dmd, WL, incident[None], azimuth, acceptance_slope=10.0)
    assert wide["into_pupil"] == pytest.approx(orders.efficiency.sum() / coverage(dmd))


def test_the_optics_command_writes_dmd_and_psf_files(tmp_path):
    import json

    from optics_sim.config import replace_dotted
    from optics_sim.run.commands import optics_command
    from optics_sim.run.config import RunConfig

    config = replace_dotted(replace_dotted(RunConfig(), "scene.rows", 32), "scene.cols", 32)
    optics_command(config, tmp_path / "optics")
    dmd = json.loads((tmp_path / "optics" / "dmd.json").read_text())
    assert dmd["layout"] == "diamond" and dmd["row_spacing_um"] == pytest.approx(10.8)
    # The backward render's mirror texture covers what the clipped mirror polygon does.
    assert dmd["coverage_rendered"] == pytest.approx(dmd["coverage"], abs=3e-3)
    assert 0.5 < dmd["grating_efficiency_into_pupil"] < 1 and dmd["orders_in_pupil"] >= 1
    passed = dmd["throughput"]
    assert passed["total"] == pytest.approx(passed["dmd"] * passed["grating"] * passed["lenses"] * passed["galvo"])
    assert 0.5 < passed["total"] < 1
    # Its configuration is saved: the LED and the mirrors' reflectance ([render]) change dmd.json.
    from optics_sim.config import load_toml

    assert load_toml(RunConfig, tmp_path / "optics" / "config.toml") == config
    psf = json.loads((tmp_path / "optics" / "psf.json").read_text())
    # The Airy pattern at the image-side NA 0.115, integrated over a 5.5 um pixel: 0.84 in the centre pixel.
    assert psf["central_pixel_energy"]["ideal"] == pytest.approx(0.844, abs=0.01)
    assert psf["wavelength_nm"] == 525.0


@pytest.mark.parametrize("layout", ["square", "diamond"])
def test_a_narrow_source_counted_over_the_pupil_gives_the_plane_wave_share(layout):
    """The pupil-side integral of an extended source against the incident-side orders of its directions."""
    dmd = DMDConfig(layout=layout, rows=4, cols=4)
    axis, azimuth = _incident(layout)
    slope = math.tan(math.asin(0.077))
    cone = math.cos(math.radians(2.0))
    share = extended_source_share(dmd, WL, lambda d: d @ axis >= cone, azimuth, slope, pupil_samples=160)
    plane = pupil_fraction(dmd, WL, axis, azimuth, slope)["into_pupil"]
    assert share["ratio"] == pytest.approx(plane, rel=0.02)
    # Ray optics: the cone's specular image lies inside the acceptance, at the mirrors' coverage.
    assert share["ray_optics"] < coverage(dmd)


def test_a_source_beyond_every_strong_order_loses_only_the_wide_angles():
    dmd = DMDConfig(layout="square", rows=4, cols=4)
    axis, azimuth = _incident("square")
    slope = math.tan(math.asin(0.077))
    cosines = np.cos(np.radians([6.0, 12.0, 24.0]))
    widths = [extended_source_share(dmd, WL, lambda d, c=c: d @ axis >= c, azimuth, slope)["ratio"] for c in cosines]
    plane = pupil_fraction(dmd, WL, axis, azimuth, slope)["into_pupil"]
    # A wider source sends more orders into the acceptance, up to the whole reflected light
    # (one uniform radiance from everywhere gives back ray optics, to the thin element's 5 %).
    assert plane < widths[0] < widths[1] < widths[2]
    assert widths[2] == pytest.approx(1.0, abs=0.05)
