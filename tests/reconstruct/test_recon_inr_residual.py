import numpy as np
import pytest

import scenes
from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import Samples, StreakOperator
from reconstruct import reconstruct
from reconstruct.inr.residual import add_residual, residual_weight


def spca_samples(T=4, size=96, seed=0):
    video = scenes.load_scene("photo", size=size, frames=T, image="camera", motion="pan", speed=1.0, seed=seed)
    operator = StreakOperator(make_mask(MaskConfig("spca", T), video.shape[1:]).mask, T)
    return video, operator.expand(operator.forward(video))


def test_the_weight_is_one_for_a_residual_that_interpolates_exactly_and_near_zero_for_noise():
    _, samples = spca_samples()
    T, H, W = samples.known.shape
    rows, cols = np.mgrid[0:H, 0:W]
    ramp = np.broadcast_to(0.01 * rows + 0.02 * cols, (T, H, W))
    smooth = Samples(np.where(samples.known, ramp, 0).astype(np.float32), samples.known)
    assert residual_weight(smooth) == pytest.approx(1.0, abs=1e-3)
    noise = np.random.default_rng(1).standard_normal((T, H, W))
    white = Samples(np.where(samples.known, noise, 0).astype(np.float32), samples.known)
    assert residual_weight(white) < 0.15
    assert residual_weight(white, seed=2) != residual_weight(white)


def test_on_the_voxel_grid_the_correction_restores_the_samples():
    video, samples = spca_samples()
    trend = np.full_like(video, float(video.mean()))
    corrected, weight = add_residual(trend, samples, motion_input=False)
    assert weight == 1.0 and corrected.dtype == np.float32
    np.testing.assert_allclose(corrected[samples.known], samples.values[samples.known], atol=1e-5)
    # between the samples it is the linear interpolation of the frame: far closer than the trend
    assert np.mean((corrected - video) ** 2) < 0.5 * np.mean((trend - video) ** 2)


def test_with_motion_input_a_residual_of_noise_is_left_out():
    video, samples = spca_samples()
    noisy = Samples(np.where(samples.known, video + 0.05 * np.random.default_rng(3).standard_normal(video.shape),
                             0).astype(np.float32), samples.known)
    corrected, weight = add_residual(video, noisy, motion_input=True)
    assert weight < 0.15
    assert np.mean((corrected - video) ** 2) < 0.05 * 0.05 * 0.15


def test_inr_reports_the_weight_and_residual_false_gives_the_network_alone():
    T = 4
    video = scenes.load_scene("photo", size=24, frames=T, image="camera", motion="flash", speed=0.6)
    operator = StreakOperator(make_mask(MaskConfig("spca", T), video.shape[1:]).mask, T)
    y = operator.forward(video)
    options = {"iterations": 60, "batch_size": 256, "motion": False, "threads": 1, "progress": False}
    corrected = reconstruct(y, operator, "inr", **options)
    plain = reconstruct(y, operator, "inr", residual=False, **options)
    assert corrected.info["residual_weight"] == 1.0 and "residual_weight" not in plain.info
    known = operator.expand(y).known
    assert np.abs(corrected.video - video)[known].max() < 1e-5 < np.abs(plain.video - video)[known].max()
    assert corrected.info["seconds"] >= corrected.info["residual_seconds"] > 0
