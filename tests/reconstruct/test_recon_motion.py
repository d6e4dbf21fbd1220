import numpy as np
import pytest
from scipy import ndimage

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import Samples, StreakOperator
from reconstruct import reconstruct, video_metrics
from reconstruct.inr.coordinates import motion_coordinates
from reconstruct.interpolation import scattered_interpolation
from reconstruct.motion import (
    compensated_frames,
    dense_velocity,
    estimate_motion,
    motion_compensated_interpolation,
    trajectories,
)
from reconstruct.motion.compensation import held_out_errors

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


def test_refinement_over_distant_frames_finds_velocities_between_candidates():
    true = np.array([0.75, -1.25])  # halfway between the candidates of a 0.5 px/frame grid
    video = texture_video(24, 64, true, seed=2)
    _, _, samples = spca_case(video)
    cubic = scattered_interpolation(samples, "cubic")

    def error(**options):
        velocity = estimate_motion(samples, cubic, window=5, **options)[4:-4]  # frames with 4 neighbours each side
        return np.median(np.abs(velocity - true))

    assert error() >= 0.2  # on the grid, every velocity is at least 0.25 px/frame off on each axis
    assert error(refine_reach=8, subpixel=True) < 0.1


def test_the_costs_do_not_depend_on_the_chunks_of_samples(monkeypatch):
    """The matching costs are summed over chunks of samples (a large frame's tensors stay small);
    chunks of a few samples, splitting blocks and the refinement's candidate lists, give the
    same velocities bit for bit."""
    import reconstruct.motion.matching as matching

    video = texture_video(12, 48, (0.75, -1.25), seed=3)
    _, _, samples = spca_case(video)
    cubic = scattered_interpolation(samples, "cubic")
    options = {"block": 8, "refine_reach": 6, "subpixel": True}
    whole = estimate_motion(samples, cubic, **options)
    monkeypatch.setattr(matching, "CHUNK_ENTRIES", 7 * 289)  # 7 samples per chunk
    np.testing.assert_array_equal(estimate_motion(samples, cubic, **options), whole)
    assert np.abs(whole).max() > 0.5


def test_static_content_stays_static_with_subpixel_refinement():
    video = np.repeat(texture_video(1, 48, (0.0, 0.0)), 8, axis=0)
    _, _, samples = spca_case(video)
    velocity = estimate_motion(samples, scattered_interpolation(samples, "cubic"), refine_reach=5, subpixel=True)
    assert np.all(velocity == 0)


def test_gaptv_anchored_on_the_motion_estimate_fits_the_data_better():
    video = texture_video(10, 48, VELOCITY, seed=1)
    operator, y, samples = spca_case(video)
    start, _ = motion_compensated_interpolation(samples)
    # a fine texture: little TV, so that the data term, not the prior, moves the anchor
    out = reconstruct(y, operator, "gaptv", anchor="motion", tv_weight=0.002, progress=False).video
    residual = np.linalg.norm(operator.forward(out) - y)
    assert residual < 0.5 * np.linalg.norm(operator.forward(start) - y)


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


def test_inr_on_motion_compensated_coordinates_beats_the_voxel_grid():
    video = texture_video(16, 48, VELOCITY)
    operator, y, _ = spca_case(video)
    options = {"time_budget_s": None, "iterations": 300, "batch_size": 1024, "seed": 0, "threads": 1, "progress": False}
    moving = reconstruct(y, operator, "inr", **options)
    grid = reconstruct(y, operator, "inr", motion=False, **options)
    assert moving.info["coordinate_seconds"] > 0 and grid.info["coordinate_seconds"] == 0
    psnr = {name: video_metrics(video, r.video)["psnr_db"] for name, r in (("moving", moving), ("grid", grid))}
    cubic = video_metrics(video, reconstruct(y, operator, "cubic").video)["psnr_db"]
    assert psnr["moving"] > max(psnr["grid"], cubic) + 3.0


def test_long_videos_are_chained_in_segments_with_the_same_time_step():
    T, size = 40, 32
    _, _, samples = spca_case(texture_video(T, size, VELOCITY))
    coords = motion_coordinates(samples, span=20).reshape(T, size, size, 3).numpy()
    grid = np.linspace(-1.0, 1.0, size)
    for reference in (10, 30):  # the middle frames of the segments 0-19 and 20-39
        np.testing.assert_allclose(coords[reference, :, :, 1], grid[:, None] + 0 * grid, atol=1e-6)
        np.testing.assert_allclose(coords[reference, :, :, 2], grid[None, :] + 0 * grid[:, None], atol=1e-6)
    assert not np.allclose(coords[0, :, :, 1:], coords[10, :, :, 1:], atol=0.1)  # moved along the motion
    # a segment of 20 frames spans +-0.1 in time; the whole video keeps that step per frame
    np.testing.assert_allclose(np.diff(coords[:, 0, 0, 0]), 0.2 / 19, rtol=1e-5)


def test_dense_velocity_interpolates_between_block_centres():
    velocity = np.zeros((1, 1, 2, 2), np.float32)
    velocity[0, 0, 1, 1] = 4.0  # column velocity 0 in the left block, 4 in the right (centres at 1.5, 5.5)
    dense = dense_velocity(velocity, (4, 8), block=4)[0, 1, 0].numpy()
    np.testing.assert_allclose(dense, [0, 0, 0.5, 1.5, 2.5, 3.5, 4, 4], atol=1e-6)


def test_trajectories_chain_the_frames_velocities():
    T, H, W = 7, 32, 32
    steps = np.array([[0.5 * t, -1.0] for t in range(T)], np.float32)  # accelerating along rows
    velocity = np.broadcast_to(steps[:, None, None, :], (T, 2, 2, 2))
    positions = trajectories(velocity, (H, W), block=16, reference=2)
    pixels = np.stack(np.mgrid[0:H, 0:W], axis=-1)
    for t in range(T):
        # content at p in frame t was at p - v_t in frame t - 1, and at p + v_{t+1} in t + 1
        moved = -steps[3 : t + 1].sum(axis=0) if t > 2 else steps[t + 1 : 3].sum(axis=0)
        np.testing.assert_allclose(positions[t], pixels + moved, atol=1e-4)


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
    with pytest.raises(ValueError, match="refine_reach"):
        estimate_motion(samples, estimate, reach=3, refine_reach=2)
    velocity = estimate_motion(samples, estimate)
    with pytest.raises(ValueError, match="velocity"):
        compensated_frames(samples, velocity[:-1], estimate)
    with pytest.raises(ValueError, match="sigma"):
        compensated_frames(samples, velocity, estimate, sigma=0.0)
    with pytest.raises(ValueError, match="fallback"):
        compensated_frames(samples, velocity, estimate[:, :-1])
    with pytest.raises(ValueError, match="passes"):
        motion_compensated_interpolation(samples, passes=0)


def test_motion_that_does_not_help_the_samples_leaves_the_inr_on_the_voxel_grid():
    """A static texture flashing in brightness: the matched "motion" predicts held-out samples worse than
    cubic interpolation, so the INR's input falls back to the voxel grid; a translating one keeps it."""
    T, size = 16, 48
    still = texture_video(T, size, (0.0, 0.0))
    flashing = still * (1.0 + 0.6 * np.sin(2 * np.pi * np.arange(T) / 8))[:, None, None] / 1.6
    _, _, samples = spca_case(flashing)
    velocity = estimate_motion(samples, scattered_interpolation(samples, "cubic"))
    errors = held_out_errors(samples, velocity)
    assert errors["held_out"] > 0 and errors["motion"] > errors["cubic"]
    assert motion_coordinates(samples) is None
    assert motion_coordinates(samples, check=False) is not None
    _, _, moving = spca_case(texture_video(T, size, VELOCITY))
    assert motion_coordinates(moving) is not None
    operator, y, _ = spca_case(flashing)
    options = {"iterations": 50, "batch_size": 512, "threads": 1, "progress": False}
    assert reconstruct(y, operator, "inr", **options).info["motion_coordinates"] is False
