"""Glass, lenses, DMD, galvo and bench configuration: values and bad-input errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from benches import STANDALONE, standalone_bench

from optics_sim.config import from_dict, to_dict
from optics_sim.optics.bench import BenchConfig, build_layout
from optics_sim.optics.dmd import DMDConfig, clip_to_cell, polygon_area
from optics_sim.optics.galvo import GalvoConfig
from optics_sim.optics.glass import GLASSES
from optics_sim.optics.lenses import CATALOGUE, Lens, Surface, get_lens
from physics._validate import ParameterError


@pytest.mark.parametrize("name, n525", [("N-BK7", 1.51987), ("SF2", 1.65499),
                                        ("N-SF11", 1.79637), ("E-BAF11", 1.67198)])
def test_glass_indices_at_525nm(name, n525):
    assert GLASSES[name].index(525.0) == pytest.approx(n525, abs=2e-5)


@pytest.mark.parametrize("name", sorted(GLASSES))
def test_glasses_are_normally_dispersive(name):
    n = GLASSES[name].index(np.array([450.0, 550.0, 650.0]))
    assert n[0] > n[1] > n[2]


def test_wavelength_outside_glass_formula_is_rejected():
    with pytest.raises(ParameterError, match="E-BAF11"):
        GLASSES["E-BAF11"].index(750.0)
    with pytest.raises(ParameterError, match="band_nm"):
        BenchConfig(band_nm=(380.0, 545.0))


def test_flipped_lens_swaps_front_and_back_focal_distances():
    lens = CATALOGUE["AC508-075-A"]
    a, b = lens.paraxial(525.0), lens.flipped().paraxial(525.0)
    assert b.efl_mm == pytest.approx(a.efl_mm, rel=1e-12)
    assert b.bfl_mm == pytest.approx(a.ffd_mm, rel=1e-12)
    assert lens.flipped().flipped() == lens


def test_unreachable_surface_is_rejected():
    with pytest.raises(ParameterError, match="cannot be reached"):
        Lens("bad", (Surface(20.0, 0.5, 10.0, "N-BK7"), Surface(-20.0, 0.0, 10.0)))
    with pytest.raises(ParameterError, match="radius_mm"):
        Surface(5.0, 1.0, 10.0, "N-BK7")


def test_overlapping_elements_are_rejected():
    with pytest.raises(ParameterError, match="galvo.mirror_diameter_mm"):
        build_layout(BenchConfig(galvo=GalvoConfig(mirror_diameter_mm=250.0)))
    with pytest.raises(ParameterError, match="defocus_um"):
        BenchConfig(defocus_um=-6000.0)


@pytest.mark.parametrize("kwargs, name", [
    ({"sensor_pitch_um": 0.0}, "bench.sensor_pitch_um"),
    ({"sensor_pitch_um": -5.5}, "bench.sensor_pitch_um"),
    ({"roi_offset_mm": (5.5, 0.0)}, "bench.roi_offset_mm"),
    ({"lens2": "AC254-100-A"}, "bench.lens2"),
    ({"focus": "auto"}, "bench.focus"),
])
def test_bad_bench_values_name_the_parameter(kwargs, name):
    with pytest.raises(ParameterError) as err:
        BenchConfig(**{**STANDALONE, **kwargs})
    assert err.value.name == name


def test_sensor_outside_the_image_is_rejected():
    bench = standalone_bench(roi_rows=64, roi_cols=64, roi_offset_mm=(4.0, 0.0))
    with pytest.raises(ParameterError, match="overlaps the image"):
        build_layout(bench)


@pytest.mark.parametrize("kwargs, name", [({"pitch_um": 0.0}, "dmd.pitch_um"),
                                          ({"pitch_um": 0.0108}, "dmd.pitch_um"),  # typed in mm
                                          ({"layout": "hex"}, "dmd.layout"),
                                          ({"fill_factor": 1.5}, "dmd.fill_factor")])
def test_bad_dmd_values(kwargs, name):
    with pytest.raises(ParameterError) as err:
        DMDConfig(**kwargs)
    assert err.value.name == name


def test_dmd_centres_follow_the_architecture_convention():
    sq = DMDConfig(layout="square", rows=3, cols=4)
    x, y = sq.pixel_centres_mm()
    assert x[0, 0] == pytest.approx(-1.5 * sq.pitch_mm)
    assert y[0, 0] == pytest.approx(sq.pitch_mm)  # row 0 at the top (+y)
    dia = DMDConfig(layout="diamond", rows=3, cols=4)
    xd, _ = dia.pixel_centres_mm()
    np.testing.assert_allclose(xd[1] - x[1], 0.5 * dia.pitch_mm)
    np.testing.assert_allclose(xd[0], x[0])
    # the mirror's reflecting area, its outline within its cell, is the fill factor's share of the cell
    for cfg in (sq, dia):
        area = polygon_area(clip_to_cell(cfg.mirror_outline_mm(), cfg.neighbour_offsets_mm()))
        assert area == pytest.approx(cfg.fill_factor * cfg.pitch_mm ** 2)


def test_linear_drive_sweeps_the_span():
    g = GalvoConfig(span_rad=2e-3, duration_s=1e-3, start_s=0.0)
    t = np.linspace(0, 1e-3, 5)
    np.testing.assert_allclose(g.angle_at(t), [-1e-3, -5e-4, 0, 5e-4, 1e-3])
    assert g.speed_rad_per_s == pytest.approx(2.0)


def test_sinusoidal_drive_nonlinearity_and_jitter():
    t = np.linspace(0, 1e-3, 101)
    sine = GalvoConfig(drive="sinusoidal", span_rad=2e-3, duration_s=1e-3, start_s=0.0, sine_duty=0.8)
    a = sine.angle_at(t)
    assert a[0] == pytest.approx(-1e-3) and a[-1] == pytest.approx(1e-3)
    speed = np.diff(a)
    assert speed[50] > speed[0]  # fastest in the middle
    bow = GalvoConfig(span_rad=2e-3, duration_s=1e-3, start_s=0.0, nonlinearity=0.1).angle_at(t)
    assert bow[0] == pytest.approx(-1e-3) and bow[50] == pytest.approx(1e-4)
    jit = GalvoConfig(span_rad=2e-3, duration_s=1e-3, start_s=0.0, jitter_rad=1e-5, jitter_seed=3)
    err = jit.angle_at(np.linspace(0, 1e-3, 20001)) - GalvoConfig(
        span_rad=2e-3, duration_s=1e-3, start_s=0.0).angle_at(np.linspace(0, 1e-3, 20001))
    assert 0.3e-5 < err.std() < 3e-5
    again = dataclasses.replace(jit).angle_at(t)
    np.testing.assert_array_equal(again, jit.angle_at(t))


@pytest.mark.parametrize("kwargs, name", [({"nonlinearity": 0.6}, "galvo.nonlinearity"),
                                          ({"jitter_rad": 1.0}, "galvo.jitter_rad")])
def test_a_drive_that_turns_back_or_jitters_past_any_span_is_refused(kwargs, name):
    with pytest.raises(ParameterError) as err:
        GalvoConfig(**kwargs)
    assert err.value.name == name
    # at the limit the sweep still runs one way: its speed falls to 0 at the end and no further
    galvo = GalvoConfig(span_rad=2e-3, duration_s=1e-3, start_s=0.0, nonlinearity=0.5)
    angle = galvo.angle_at(np.linspace(0, 1e-3, 1001))
    assert np.all(np.diff(angle) >= -1e-15)


def test_drive_evaluates_in_drjit_too():
    from optics_sim.optics.tracer import Float

    g = GalvoConfig(drive="sinusoidal", jitter_rad=1e-5, span_rad=1e-3, duration_s=1.6e-3, start_s=0.0)
    t = np.linspace(0, g.duration_s, 7)
    np.testing.assert_allclose(np.asarray(g.angle_at(Float(t))), g.angle_at(t), atol=1e-8)


def test_bench_round_trips_through_config_dicts():
    bench = BenchConfig(defocus_um=25.0, dmd=DMDConfig(layout="square"),
                        galvo=GalvoConfig(drive="sinusoidal"))
    assert from_dict(BenchConfig, to_dict(bench)) == bench


def test_ideal_lens_keeps_the_real_focal_length():
    real, ideal = get_lens("AC127-050-A"), get_lens("AC127-050-A", ideal=True)
    assert ideal.efl_mm == pytest.approx(real.paraxial(525.0).efl_mm)
    assert ideal.paraxial(400.0).efl_mm == ideal.paraxial(700.0).efl_mm
    assert not math.isclose(real.paraxial(486.1).efl_mm, real.paraxial(656.3).efl_mm)
