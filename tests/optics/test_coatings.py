"""The relay's coated surfaces and its glass: what they and the galvo mirror pass."""

import dataclasses

import numpy as np
import pytest

from optics_sim.optics.bench import build_layout
from optics_sim.optics.coatings import AR_REFLECTANCE, marginal_heights_mm, mean_thickness_mm, relay_transmission
from optics_sim.optics.glass import get_glass
from optics_sim.optics.tracer import cached_tracer
from physics._validate import ParameterError
from tests.benches import standalone_bench


def test_the_doublets_pass_eight_coated_and_four_cemented_surfaces():
    bench = standalone_bench()
    passed = relay_transmission(bench, 525.0)
    assert len(cached_tracer(bench).segment_surfaces(1) + cached_tracer(bench).segment_surfaces(2)) == 12
    assert passed["surfaces"] == 12
    coated = (1 - AR_REFLECTANCE) ** 8
    # Each cemented interface reflects well under 0.5 % (two glasses of close index).
    assert coated * (1 - 4 * 5e-3) < passed["coatings"] < coated
    assert passed["galvo"] == bench.galvo.reflectance
    assert passed["lenses"] == pytest.approx(passed["coatings"] * passed["glass"])
    assert passed["total"] == pytest.approx(passed["lenses"] * passed["galvo"])


def test_the_glass_absorbs_by_its_catalogue_table_and_more_in_the_blue():
    n_sf11 = get_glass("N-SF11")
    # The catalogue's 25 mm sample at a tabulated wavelength, and Beer-Lambert over other thicknesses.
    assert n_sf11.internal_transmittance(546.0, 25.0) == pytest.approx(0.978)
    assert n_sf11.internal_transmittance(546.0, 50.0) == pytest.approx(0.978**2)
    assert n_sf11.internal_transmittance(546.0, 0.0) == 1.0
    assert get_glass("E-BAF11").internal_transmittance(500.0, 10.0) == pytest.approx(0.999)
    bench = standalone_bench()
    blue, design, green = (relay_transmission(bench, wl)["glass"] for wl in (505.0, 525.0, 545.0))
    assert blue < design < green
    # About 17 mm of glass per doublet, the flints absorbing most: N-SF11 keeps 0.967 of 25 mm at 525 nm.
    assert 0.97 < design < 0.99


def test_the_glass_beam_is_the_paraxial_marginal_rays_footprint():
    layout = build_layout(standalone_bench())
    heights = marginal_heights_mm(layout, 525.0)
    ratio = heights / np.array([s.semi_diameter_mm for s in layout.surfaces])
    # The stop is lens 2's aperture: the ray grazes it there and passes inside every other aperture.
    assert ratio.max() == pytest.approx(1.0)
    assert layout.surfaces[int(np.argmax(ratio))].element == "lens2"
    # A flint is thicker towards its edge: its mean over the beam lies between centre and aperture's mean.
    front, back = layout.surfaces[0], layout.surfaces[1]
    centre = abs(back.s_mm - front.s_mm)
    beam = mean_thickness_mm(front, back, 0.5 * (heights[0] + heights[1]))
    aperture = mean_thickness_mm(front, back, front.semi_diameter_mm)
    assert front.glass_after == "N-SF11" and centre < beam < aperture


def test_glass_transmittance_names_a_wavelength_outside_its_table():
    with pytest.raises(ParameterError, match="wavelength_nm.*400-700 nm"):
        get_glass("N-BK7").internal_transmittance(750.0, 1.0)
    with pytest.raises(ParameterError, match="thickness_mm"):
        get_glass("N-BK7").internal_transmittance(525.0, -1.0)


def test_ideal_lenses_pass_everything_and_the_galvo_its_reflectance():
    bench = standalone_bench()
    bench = dataclasses.replace(bench, ideal=True, galvo=dataclasses.replace(bench.galvo, reflectance=0.9))
    passed = relay_transmission(bench, 525.0)
    assert passed["surfaces"] == 0 and passed["lenses"] == 1.0 and passed["total"] == pytest.approx(0.9)
