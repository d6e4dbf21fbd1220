"""The DLP4500's square-pixel mode: pairs of native mirrors as one 10.8 um pixel, through the render,
calibration and operator."""

import numpy as np
import pytest

from optics_sim.bench import BenchSetup, effective_setup, take_shot
from optics_sim.bench.camera import BenchCamera
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.optics.bench import BenchConfig
from optics_sim.optics.dmd import DMDConfig, dmd_preset, footprint_samples
from optics_sim.optics.grating import coverage
from optics_sim.render.config import RenderConfig
from physics._validate import ParameterError
from scenes import load_scene


def test_a_pixel_is_two_native_mirrors():
    square = dmd_preset("dlp4500-square", rows=3, cols=4)
    native = square.native()
    assert (native.layout, native.row_spacing, native.shape) == ("diamond", 0.5, (6, 4))
    pattern = np.arange(12, dtype=np.float32).reshape(3, 4) / 12
    shown = square.to_native(pattern)
    np.testing.assert_array_equal(shown[0::2], pattern)
    np.testing.assert_array_equal(shown[1::2], pattern)
    # A pixel's centre is its two mirrors' centroid; its footprint is both mirrors' area.
    x, y = square.pixel_centres_mm()
    xn, yn = native.pixel_centres_mm()
    np.testing.assert_allclose(x, 0.5 * (xn[0::2] + xn[1::2]), atol=1e-12)
    np.testing.assert_allclose(y, 0.5 * (yn[0::2] + yn[1::2]), atol=1e-12)
    points = footprint_samples(square, per_pitch=64)
    np.testing.assert_allclose(points.mean(axis=0), 0.0, atol=1e-9)
    # A native cell holds 64^2 grid points, a pixel two cells: the fill.
    assert len(points) / (2 * 64**2) == pytest.approx(square.fill_factor, abs=0.01)
    assert coverage(square) == pytest.approx(coverage(native))
    with pytest.raises(ParameterError, match="row_spacing"):
        dmd_preset("dlp4500-square", row_spacing=0.5)


def test_a_shot_calibrates_square_pixels_and_reflects_the_mirrors_area():
    T, shape = 4, (48, 48)
    video = load_scene("moving_disc", size=shape, frames=T)
    mask = make_mask(MaskConfig("spca", T), shape).mask
    render = RenderConfig(rays_per_mirror=512)
    errors, shots = {}, {}
    for name, dmd in (("paired", dmd_preset("dlp4500-square")), ("lattice", DMDConfig())):
        shots[name] = shot = take_shot(BenchSetup(bench=BenchConfig(dmd=dmd), render=render), video, mask, seed=2,
                                       log=lambda *_: None)
        samples = shot.operator.expand(shot.measurement)
        errors[name] = float(np.sqrt(np.mean((samples.values[samples.known] - video[samples.known]) ** 2)))
    calibration = shots["paired"].calibration
    A = np.asarray(calibration.geometry.matrix)
    # Square pixels: rows at the columns' scale (the native array's calibration has them at half).
    assert A[0, 0] == pytest.approx(A[1, 1], rel=0.005)
    assert not calibration.geometry.diamond and calibration.residual_px < 0.1
    # Measured 0.111 against the default lattice's 0.115.
    assert errors["paired"] < 1.1 * errors["lattice"]
    # An open pixel reflects what its two native mirrors do.
    setups = [effective_setup(BenchSetup(bench=BenchConfig(dmd=dmd_preset(name)), render=render), size, T)
              for name, size in (("dlp4500-square", shape), ("dlp4500", (2 * shape[0], shape[1])))]
    power = [BenchCamera(s).exposure_image(np.ones(s.bench.dmd.shape, np.float32), 0.0, 1e-4, seed=1).sum()
             for s in setups]
    assert power[0] == pytest.approx(power[1], rel=0.02)
