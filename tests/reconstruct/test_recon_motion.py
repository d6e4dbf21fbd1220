import numpy as np
import pytest
from scipy import ndimage

from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.streak import Samples, StreakOperator
from reconstruct import reconstruct, video_metrics
from reconstruct.interpolation import scattered_interpolation
from reconstruct.motion import compensated_frames, estimate_motion, motion_compensated_interpolation

VELOCITY = (1.0, -1.5)  # px/frame, (rows, columns)


def texture_video(T: int, size: int, velocity, seed: int = 0) -> np.ndarray:
    """A smooth random texture translating at ``velocity`` px/frame, values in [0, 1]; (T, size, size)."""
    pad = int(np.ceil(np.abs(velocity).max() * T)) + 8
    rng = np.random.default_rng(seed)
    big = ndimage.gaussian_filter(rng.random((size + 2 * pad, size + 2 * pad)), 2.0)
    big = (big - big.min()) / (big.max() - big.min())
    frames = [ndimage.shift(big, np.multiply(velocity, k), order=3, mode="reflect") for k in range(T)]
    return np.stack([f[pad : pad + size, pad : pad + size] for f in frames]).astype(np.float32)


def spca_case(video):
    T = video.shape[0]
    operator = StreakOperator(make_mask(MaskConfig("spca", T), video.shape[1:]).mask, T)
    y = operator.forward(video)
    return operator, y, operator.expand(y)


def test_recovers_a_translation_and_beats_per_frame_interpolation():
    video = texture_video(24, 64, VELOCITY)  # sparse: 1 pixel in 24 per frame
    operator, y, samples = spca_case(video)
    velocity = estimate_motion(samples, scattered_interpolation(samples, "cubic"), block=16)
    interior = velocity[2:-2]  # the first and last frames see neighbours on one side only
    assert np.allclose(np.median(interior.reshape(-1, 2), axis=0), VELOCITY)
    close = np.abs(interior - np.array(VELOCITY)).max(axis=-1) <= 0.5
    assert close.mean() > 0.6
    moving = video_metrics(video, reconstruct(y, operator, "motion").video)["psnr_db"]
    cubic = video_metrics(video, reconstruct(y, operator, "cubic").video)["psnr_db"]
    assert moving > cubic + 1.0


def test_static_content_is_found_static():
    video = np.repeat(texture_video(1, 48, (0.0, 0.0)), 8, axis=0)
    _, _, samples = spca_case(video)
    velocity = estimate_motion(samples, scattered_interpolation(samples, "cubic"))
    assert np.all(velocity == 0)


def test_gaptv_from_the_motion_estimate_improves_on_it():
    video = texture_video(10, 48, VELOCITY, seed=1)
    operator, y, samples = spca_case(video)
    start, _ = motion_compensated_interpolation(samples)
    out = reconstruct(y, operator, "gaptv", init="motion", progress=False).video
    residual = np.linalg.norm(operator.forward(out) - y)
    assert residual < np.linalg.norm(operator.forward(start) - y)


def test_blocks_follow_the_block_size_when_it_does_not_divide_the_image():
    # 40 rows in blocks of 16: block rows 0-15, 16-31, 32-39; row 14 is in block row 0.
    T, H, W = 3, 40, 40
    known = np.zeros((T, H, W), bool)
    known[:, 14, 10] = True
    values = np.where(known, np.array([5.0, 1.0, 3.0])[:, None, None], 0.0).astype(np.float32)
    velocity = np.zeros((T, 3, 3, 2), np.float32)
    velocity[:, 0, :, 1] = 2.0  # block row 0 moves 2 px/frame to the right
    samples, nothing = Samples(values, known), np.zeros((T, H, W))
    out = compensated_frames(samples, velocity, nothing, block=16, reach=1, sigma=0.5, support=1e-4)
    # frame 0's sample lands 2 px right of the sampled pixel in frame 1, frame 2's 2 px left
    assert out[1, 14, 12] == pytest.approx(5.0, abs=0.05)
    assert out[1, 14, 8] == pytest.approx(3.0, abs=0.05)
    with pytest.raises(ValueError, match="blocks of 8 px"):
        compensated_frames(samples, velocity, nothing, block=8)


def test_bad_input_names_the_parameter():
    video = texture_video(6, 32, VELOCITY)
    _, _, samples = spca_case(video)
    estimate = scattered_interpolation(samples, "cubic")
    with pytest.raises(ValueError, match="estimate"):
        estimate_motion(samples, estimate[:-1])
    with pytest.raises(ValueError, match="reach"):
        estimate_motion(samples, estimate, reach=0)
    with pytest.raises(ValueError, match="max_speed"):
        estimate_motion(samples, estimate, max_speed=-1.0)
    velocity = estimate_motion(samples, estimate)
    with pytest.raises(ValueError, match="velocity"):
        compensated_frames(samples, velocity[:-1], estimate)
    with pytest.raises(ValueError, match="sigma"):
        compensated_frames(samples, velocity, estimate, sigma=0.0)
    with pytest.raises(ValueError, match="fallback"):
        compensated_frames(samples, velocity, estimate[:, :-1])
    with pytest.raises(ValueError, match="passes"):
        motion_compensated_interpolation(samples, passes=0)
