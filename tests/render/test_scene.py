"""DMD rasterisation, scene dictionaries and render-config validation (no rendering)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import render_cfg, small_bench

from optics_sim.config import from_dict, to_dict
from optics_sim.optics.dmd import DMDConfig, dmd_preset
from optics_sim.render.config import RenderConfig
from optics_sim.render.scene import DMD_ID, LED_ID, SENSOR_ID, build_scene, led_placement, mirror_raster
from optics_sim.render.throughput import Throughput
from physics._validate import ParameterError

LOSSLESS = Throughput(dmd=1.0, grating=1.0, lenses=1.0, galvo=1.0)


@pytest.mark.parametrize("layout", ["square", "diamond"])
@pytest.mark.parametrize("fill", [1.0, 0.5, 0.92])
def test_raster_coverage_per_mirror_is_the_fill_factor(layout, fill):
    dmd = DMDConfig(rows=6, cols=5, layout=layout, fill_factor=fill)
    raster = mirror_raster(dmd, 8)
    texel_area = (dmd.pitch_mm / 8) ** 2
    area = np.bincount(raster.index[raster.index >= 0], raster.coverage[raster.index >= 0], minlength=30)
    # Interior mirrors only: edge mirrors of the diamond lattice have no neighbours to share with.
    inner = area.reshape(6, 5)[1:-1, 1:-1] * texel_area / dmd.pitch_mm**2
    # beyond f = 0.5 diamond outlines overlap their row neighbours: enlarged and clipped at them,
    # they still cover their fill (they covered 0.845 for 0.92)
    np.testing.assert_allclose(inner, fill, rtol=2e-3)


@pytest.mark.parametrize(("texels", "rtol"), [(16, 3e-3), (8, 0.025)])
def test_the_dlp4500_raster_gives_each_mirror_its_own_square(texels, rtol):
    """Rows 5.4 um apart: the 7.6 um mirrors tile without overlap, each mirror its fill factor of its cell.

    At 8 texels per pitch the borders between rows cut texels in half, each of which goes
    whole to one mirror: one row gains what the next loses, the mean holds.
    """
    dmd = dmd_preset("dlp4500", rows=8, cols=5)
    raster = mirror_raster(dmd, texels)
    texel_area = (dmd.pitch_mm / texels) ** 2
    area = np.bincount(raster.index[raster.index >= 0], raster.coverage[raster.index >= 0], minlength=40)
    inner = area.reshape(8, 5)[2:-2, 1:-1] * texel_area / (dmd.pitch_mm * dmd.row_pitch_mm)
    np.testing.assert_allclose(inner, dmd.fill_factor, rtol=rtol)
    assert inner.mean() == pytest.approx(dmd.fill_factor, rel=3e-3)


def test_a_lattice_period_that_is_not_whole_texels_is_refused():
    with pytest.raises(ParameterError, match="texels_per_pitch"):
        mirror_raster(DMDConfig(rows=4, cols=4, layout="diamond", row_spacing=0.7), 8)


@pytest.mark.parametrize("dmd", [DMDConfig(rows=4, cols=6, layout="diamond", fill_factor=0.5),
                                 dmd_preset("dlp4500", rows=4, cols=6)], ids=["lattice", "dlp4500"])
def test_raster_index_follows_the_dmd_pixel_centres(dmd):
    raster = mirror_raster(dmd, 8)
    x0, x1, y0, y1 = raster.extent_mm
    rows, cols = raster.index.shape
    x, y = dmd.pixel_centres_mm()
    for m, n in [(0, 0), (1, 0), (3, 5), (2, 3)]:
        c = int((x[m, n] - x0) / (x1 - x0) * cols)
        r = int((y1 - y[m, n]) / (y1 - y0) * rows)
        assert raster.index[r, c] == m * 6 + n
        assert raster.coverage[r, c] == 1.0


def test_pattern_texture_zero_off_the_region():
    dmd = DMDConfig(rows=3, cols=3, layout="square")
    raster = mirror_raster(dmd, 4)
    pattern = np.arange(9, dtype=np.float32).reshape(3, 3) / 8
    tex = raster.pattern_texture(pattern)
    assert tex.shape == (12, 12)
    np.testing.assert_array_equal(tex[::4, ::4], pattern)


def test_scene_dict_has_dmd_led_and_sensor():
    bench = small_bench()
    raster = mirror_raster(bench.dmd, 4)
    lit = build_scene(render_cfg(), bench, raster, "relay-x", LOSSLESS)
    assert {DMD_ID, LED_ID, SENSOR_ID} <= set(lit)
    assert lit[SENSOR_ID]["film"]["width"] == bench.roi_cols
    emissive = build_scene(render_cfg(emissive_dmd=True), bench, raster, "relay-x", LOSSLESS)
    assert LED_ID not in emissive and "emitter" in emissive[DMD_ID]
    assert emissive["integrator"]["max_depth"] == 1 and lit["integrator"]["max_depth"] == 2


def test_forward_scene_has_the_on_mirror_the_led_and_the_forward_integrator():
    from optics_sim.render.plugins import FORWARD_PLUGIN

    bench = small_bench()
    scene = build_scene(render_cfg(engine="mitsuba_forward"), bench, None, "relay-x", LOSSLESS)
    assert scene["integrator"]["type"] == FORWARD_PLUGIN
    assert scene["dmd"]["bsdf"]["type"] == "normalmap" and "emitter" not in scene["dmd"]
    assert "led" in scene
    with pytest.raises(ParameterError, match="raster"):
        build_scene(render_cfg(), bench, None, "relay-x", LOSSLESS)


def test_led_is_at_the_configured_incidence():
    bench = small_bench()
    centre, half = led_placement(bench, render_cfg())
    cos_incidence = centre[2] / np.linalg.norm(centre)
    assert np.degrees(np.arccos(cos_incidence)) == pytest.approx(24.0)
    assert half > 0


def test_an_led_that_would_shadow_the_relay_is_refused():
    bench = small_bench(rows=574, cols=714)
    assert led_placement(bench, render_cfg())[1] > 0  # the default clears it
    with pytest.raises(ParameterError, match=r"render.led_distance_mm=3.0 .*> \d"):
        led_placement(bench, render_cfg(led_distance_mm=3.0))


@pytest.mark.parametrize(
    ("field", "value"),
    [("spp", 0), ("sampler", "sobol"), ("variant", "scalar_rgb"), ("rays_per_mirror", 0), ("mirror_reflectance", 1.5),
     ("max_depth", 0), ("diffraction", "yes")],
)
def test_render_config_rejects_bad_values(field, value):
    with pytest.raises(ParameterError, match=f"render.{field}"):
        RenderConfig(**{field: value})


def test_ldsampler_needs_power_of_two():
    with pytest.raises(ParameterError, match="power of two"):
        RenderConfig(sampler="ldsampler", spp=24)


def test_render_config_round_trips():
    cfg = RenderConfig(engine="mitsuba", spp=32, emissive_dmd=True)
    assert from_dict(RenderConfig, to_dict(cfg)) == cfg


@pytest.mark.parametrize("engine", ["mitsuba_forward", "light_trace"])
def test_an_emissive_dmd_is_a_mode_of_the_backward_engine_only(engine):
    with pytest.raises(ParameterError, match="render.emissive_dmd=True"):
        RenderConfig(engine=engine, emissive_dmd=True)
