"""The physics layer refuses bad input by name, before it computes anything."""

import dataclasses

import numpy as np
import pytest
import torch

from physics import Geometry, NoiseConfig, SensorGridOperator, StreakOperator, add_noise
from physics._validate import ParameterError
from physics.noise import estimate_noise, frame_model_error, misfit_level
from physics.sensor_grid import open_response

GEOMETRY = Geometry(((1.0, 0.0), (0.0, 1.0)), (0.0, 0.0), (0.0, 1.0))


def refused(name, fn):
    with pytest.raises(ParameterError) as err:
        fn()
    assert err.value.name == name, str(err.value)
    return str(err.value)


def test_a_closed_mask_is_refused_by_both_operators():
    closed = np.zeros((8, 8))
    assert "open pixel" in refused("mask", lambda: StreakOperator(closed, 4))
    assert "open pixel" in refused("mask", lambda: SensorGridOperator(closed, 2, GEOMETRY, (8, 10)))
    refused("mask", lambda: SensorGridOperator(-np.ones((8, 8)), 2, GEOMETRY, (8, 10)))
    # an 8-bit image of the pattern, taken as transmissions, made every measurement 255 times a video's
    assert "divide it by 255" in refused("mask", lambda: StreakOperator(np.full((8, 8), 255, np.uint8), 4))


def test_the_sensor_grid_refuses_a_negative_gain_and_a_geometry_that_misses_the_sensor():
    refused("gain", lambda: SensorGridOperator(np.ones((8, 8)), 2, GEOMETRY, (8, 10), gain=-np.ones((8, 10))))
    away = Geometry(((1.0, 0.0), (0.0, 1.0)), (100.0, 100.0), (0.0, 1.0))
    assert "no open mirror" in refused("geometry", lambda: SensorGridOperator(np.ones((8, 8)), 2, away, (8, 10)))
    refused("geometry.offset", lambda: Geometry(((1.0, 0.0), (0.0, 1.0)), (np.nan, 0.0), (0.0, 1.0)))


@pytest.mark.parametrize("field, value", [
    ("diamond", "no"), ("psf_sigma_px", -2.0), ("psf_sigma_field_px", ((-2.0, 1.0),)),
    ("psf_sigma_field_px", (2.0, 1.0)), ("matrix", ((1.0,),)), ("matrix", "ab"), ("offset", (0.0, 0.0, 5.0)),
    ("distortion_poly", ((1.0, 2.0, 3.0),)), ("distortion_scale_px", 0.0), ("footprint", (0.0, 0.0))])
def test_a_geometry_refuses_fields_of_the_wrong_shape_sign_or_type(field, value):
    """'no' was a diamond layout, a negative blur none, a 1-D blur field an IndexError and a
    third offset ignored."""
    assert refused(f"geometry.{field}", lambda: dataclasses.replace(GEOMETRY, **{field: value}))


def test_the_sensor_grid_names_a_geometry_or_sensor_shape_that_is_not_one():
    mask = np.ones((4, 5))
    for bad in (None, {}):
        refused("geometry", lambda bad=bad: SensorGridOperator(mask, 3, bad, (12, 16)))
    for bad in ((12, 16, 3), 12, "12x16"):
        refused("sensor_shape", lambda bad=bad: SensorGridOperator(mask, 3, GEOMETRY, bad))
        refused("sensor_shape", lambda bad=bad: open_response(GEOMETRY, (4, 5), bad))


def test_the_misfit_of_a_few_lit_spots_is_not_zero():
    """Too few lit Laplacians for the white-divided estimate: it fell back to every pixel, read
    the zeros beyond the spots and gave 0 (the expansion undamped); a where of another shape
    was an IndexError."""
    mask = np.zeros((32, 32), np.float32)
    mask[::8, ::8] = 1
    A = SensorGridOperator(mask, 2, Geometry(((1.0, 0), (0, 1.0)), (2.5, 2.5), (0.0, 0.0)), (36, 36))
    rng = np.random.default_rng(0)
    y = A.forward(np.full(A.video_shape, 0.5, np.float32)) + 0.02 * rng.standard_normal((36, 36)).astype(np.float32)
    assert A.misfit_level(y) > 0.005
    refused("where", lambda: misfit_level(y, where=np.ones((36, 37), bool), response=np.ones((36, 36))))


def test_forward_and_adjoint_take_real_arrays_only():
    """A list was an AttributeError; a complex video lost its imaginary part with a warning."""
    op = StreakOperator(np.ones((4, 5)), 3)
    refused("x", lambda: op.forward(np.zeros((3, 4, 5)).tolist()))
    refused("x", lambda: op.forward(np.zeros((3, 4, 5), complex)))
    refused("y", lambda: op.adjoint(torch.zeros((4, 7), dtype=torch.complex64)))
    assert op.forward(np.zeros((3, 4, 5), bool)).dtype == np.float32

    class Own(torch.Tensor):
        pass

    assert isinstance(op.forward(torch.zeros(3, 4, 5).as_subclass(Own)), torch.Tensor)  # a tensor subclass is one


def test_noise_settings_are_numbers_and_add_noise_checks_its_inputs():
    for bad in ("0.1", True):
        refused("noise.sigma", lambda bad=bad: NoiseConfig(sigma=bad))
    assert type(NoiseConfig(sigma=np.float32(0.5)).sigma) is float
    y = np.ones((4, 6), np.float32)
    refused("rng", lambda: add_noise(y, NoiseConfig(sigma=0.1), 0))
    refused("config", lambda: add_noise(y, {"sigma": 0.1}, np.random.default_rng(0)))
    refused("y", lambda: add_noise(np.full((4, 6), np.nan), NoiseConfig(photons=10.0), np.random.default_rng(0)))
    refused("y", lambda: estimate_noise(np.ones((2, 2))))
    refused("y", lambda: estimate_noise(np.ones(5)))
    # numpy's own "lam value too large"; a NaN model error named the damping; a negative variance counted
    refused("noise.photons", lambda: add_noise(np.full((4, 6), 1e8), NoiseConfig(photons=1e12),
                                               np.random.default_rng(0)))
    refused("model_error", lambda: misfit_level(y, float("nan")))
    refused("frame", lambda: frame_model_error(np.full((4, 6), np.nan), y))
    refused("variance", lambda: frame_model_error(y, y, -1.0))


def test_the_misfit_is_estimated_where_the_scene_lights_the_sensor():
    """A dark border holds only the read noise: counted, it pulled the expansion's damping down
    (a 32 x 32 bench shot lost 9.5 dB between borders of 0 and 14 px)."""
    rng = np.random.default_rng(0)
    mask, video = np.ones((24, 24), np.float32), np.full((4, 24, 24), 0.5, np.float32)  # smooth: only noise is fine
    levels, everywhere = [], []
    for border in (0, 20):
        geometry = Geometry(matrix=((1.3, 0), (0, 1.3)), offset=(2.0 + border, 2.0 + border),
                            shear_per_frame=(0, 1.3), footprint=(0.96, 0.96), psf_sigma_px=1.0)
        operator = SensorGridOperator(mask, 4, geometry, (36 + 2 * border, 40 + 2 * border))
        y = operator.forward(video)
        lit = y > 0.05 * y.max()
        noisy = np.where(lit, y + rng.normal(0, 0.02, y.shape), y).astype(np.float32)
        levels.append(operator.misfit_level(noisy))
        everywhere.append(estimate_noise(noisy))
    assert levels[1] == pytest.approx(levels[0], rel=0.15) and 0.018 < min(levels) <= max(levels) < 0.03
    assert everywhere[1] < 0.5 * everywhere[0]  # what the border did to an estimate over every pixel
    with pytest.raises(ParameterError, match="where"):
        estimate_noise(np.zeros((8, 8)), where=np.ones((8, 9), bool))
