"""The DLP4500's native diamond array: rows half a pitch apart, through the optics, render, calibration and operator."""

import math

import numpy as np
import pytest

from optics_sim.bench import BenchSetup, effective_setup, take_shot
from optics_sim.bench.camera import BenchCamera
from optics_sim.cli import _run_config, build_parser
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.optics.bench import BenchConfig
from optics_sim.optics.dmd import DMDConfig, dmd_preset, footprint_samples
from optics_sim.optics.grating import coverage
from optics_sim.render.config import RenderConfig
from physics._validate import ParameterError
from scenes import load_scene


def test_the_preset_is_the_datasheet_lattice():
    dmd = dmd_preset("dlp4500", rows=8, cols=8)
    x, y = dmd.pixel_centres_mm()
    assert (y[0, 0] - y[1, 0]) * 1e3 == pytest.approx(5.4) and (x[1, 0] - x[0, 0]) * 1e3 == pytest.approx(5.4)
    assert (x[0, 1] - x[0, 0]) * 1e3 == pytest.approx(10.8)
    outline = dmd.mirror_outline_mm()
    # 7.0 um mirrors (7.6 um pitch on the 45-degree grid, 0.6 um gap), turned by 45 degrees.
    assert np.linalg.norm(outline[1] - outline[0]) * 1e3 == pytest.approx(7.0, abs=1e-3)
    # They do not overlap: the whole mirror reflects, its coverage is the fill factor.
    assert coverage(dmd) == pytest.approx(dmd.fill_factor, rel=1e-9)
    assert len(footprint_samples(dmd, per_pitch=64)) / 64**2 == pytest.approx(dmd.fill_factor, abs=0.01)
    np.testing.assert_allclose(dmd.lattice_vectors_mm() * 1e3, [[10.8, 0.0], [5.4, -5.4]])
    with pytest.raises(ParameterError, match="row_spacing"):
        DMDConfig(layout="square", row_spacing=0.5)


def test_a_shot_calibrates_rows_at_half_the_column_scale_and_renders_the_mirror_area():
    T, shape = 4, (48, 24)
    video = load_scene("moving_disc", size=shape, frames=T)
    mask = make_mask(MaskConfig("spca", T), shape).mask
    setups = {name: BenchSetup(bench=BenchConfig(dmd=dmd), render=RenderConfig(rays_per_mirror=512))
              for name, dmd in (("lattice", DMDConfig()), ("dlp4500", dmd_preset("dlp4500")))}
    errors = {}
    for name, setup in setups.items():
        shot = take_shot(setup, video, mask, seed=2, log=lambda *_: None)
        samples = shot.operator.expand(shot.measurement)
        errors[name] = float(np.sqrt(np.mean((samples.values[samples.known] - video[samples.known]) ** 2)))
    A = np.asarray(shot.calibration.geometry.matrix)
    assert A[0, 0] == pytest.approx(0.5 * A[1, 1], rel=0.01)
    assert shot.calibration.residual_px < 0.1
    # Two mirror rows share about 1.3 sensor rows, and the expansion still recovers the samples
    # (at this size as well as on the lattice of whole-pitch rows; 1.5-2 dB less at 256 x 256).
    assert errors["dlp4500"] < 1.25 * errors["lattice"]
    # An open DMD reflects in proportion to the mirrors' area: 0.840 x 10.8 x 5.4 um^2 against the
    # lattice's 0.92 x 10.8^2, each through its own grating share (the mirrors' shapes differ)
    power = {}
    for name, setup in setups.items():
        camera = BenchCamera(effective_setup(setup, shape, T))
        image = camera.exposure_image(np.ones(shape, np.float32), 0.0, 1e-4, seed=1)
        power[name] = image.sum() / camera.engine.throughput.grating
    dlp, lattice = dmd_preset("dlp4500", rows=8, cols=8), DMDConfig(rows=8, cols=8)
    expected = coverage(dlp) * dlp.row_pitch_mm / (coverage(lattice) * lattice.pitch_mm)
    assert power["dlp4500"] / power["lattice"] == pytest.approx(expected, rel=0.02)


def test_the_backward_engine_renders_it_as_the_forward_one_and_the_cli_sets_it():
    shape, T = (16, 12), 4
    grid = np.zeros(shape, np.float32)
    grid[::4], grid[:, ::3] = 1.0, 1.0
    image = {}
    for engine in ("mitsuba", "light_trace"):
        setup = BenchSetup(bench=BenchConfig(dmd=dmd_preset("dlp4500")),
                           render=RenderConfig(engine=engine, spp=64, rays_per_mirror=1024))
        camera = BenchCamera(effective_setup(setup, shape, T))
        image[engine] = camera.exposure_image(grid, 0.0, 1e-4, seed=1)
    backward, forward = image["mitsuba"], image["light_trace"]
    assert backward.sum() == pytest.approx(forward.sum(), rel=0.02)
    # Monte-Carlo noise of the two leaves 0.18; mirrors in the wrong rows (the texture of
    # whole-pitch rows) left 0.60.
    assert np.linalg.norm(backward - forward) / np.linalg.norm(forward) < 0.3
    skewed = BenchSetup(bench=BenchConfig(dmd=DMDConfig(row_spacing=0.7)), render=RenderConfig(engine="mitsuba"))
    with pytest.raises(ParameterError, match="render.texels_per_pitch"):
        effective_setup(skewed, shape, T, validate_only=True)
    config = _run_config(build_parser().parse_args(["run", "--dmd", "dlp4500"]))
    assert config.bench.dmd.row_spacing == 0.5 and math.isclose(config.bench.dmd.fill_factor, 0.8402)
