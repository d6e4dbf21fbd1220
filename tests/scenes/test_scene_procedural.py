"""Procedural scenes: deterministic, in range, dynamic, any size."""

from __future__ import annotations

import numpy as np
import pytest

from scenes import SCENES, SceneError, procedural

DYNAMIC = [name for name in SCENES if name != "static_blocks"]


@pytest.mark.parametrize("name", list(SCENES))
@pytest.mark.parametrize("size", [(17, 23), (24, 9), (1, 1)])
def test_shape_dtype_range(name, size):
    video = SCENES[name](size, 3, seed=1)
    assert video.shape == (3, *size) and video.dtype == np.float32
    assert np.all(np.isfinite(video)) and video.min() >= 0.0 and video.max() <= 1.0


@pytest.mark.parametrize("name", list(SCENES))
def test_deterministic_and_seeded(name):
    first, again = SCENES[name]((21, 27), 4, seed=5), SCENES[name]((21, 27), 4, seed=5)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, SCENES[name]((21, 27), 4, seed=6))


@pytest.mark.parametrize("name", DYNAMIC)
def test_frames_differ(name):
    video = SCENES[name]((32, 40), 8, seed=0)
    # Lightning grows over the first 3/4 of the video by default, so look at those frames.
    change = np.abs(np.diff(video[:6], axis=0)).max(axis=(1, 2))
    assert np.all(change > 0.05), f"{name}: largest change per frame {change}"


@pytest.mark.parametrize("name", ["fan", "spinner", "moving_disc"])
def test_edges_are_anti_aliased(name):
    video = SCENES[name]((48, 48), 2, seed=0)
    hard = SCENES[name]((48, 48), 2, seed=0, supersample=1)
    # Supersampling creates intermediate grey levels along edges that point sampling lacks.
    assert len(np.unique(video)) > len(np.unique(hard))


def test_static_blocks_is_static_and_piecewise_constant():
    video = procedural.static_blocks((20, 30), 4, seed=2, block_px=5, levels=4)
    assert np.all(video == video[0])
    blocks = video[0].reshape(4, 5, 6, 5)
    assert np.all(blocks == blocks[:, :1, :, :1])
    np.testing.assert_allclose(np.unique(video), 0.1 + 0.8 * np.arange(4) / 3, atol=1e-6)


def test_bars_move_by_the_speed_smoothly_below_a_pixel():
    """Sampled 4 x 4 per pixel they moved in quarter-pixel steps: at 0.1 px/frame frame 1 was frame 0."""
    video = procedural.bars((4, 64), 3, period_px=16, speed_px_per_frame=2)
    np.testing.assert_array_equal(np.roll(video[0], 2, axis=1)[:, 2:], video[1][:, 2:])
    slow = procedural.bars((1, 64), 6, period_px=16, speed_px_per_frame=0.1)[:, 0]
    spectrum = np.fft.rfft(slow - slow.mean(axis=1, keepdims=True), axis=1)[:, 4]  # the bars' harmonic
    shifts = -np.angle(spectrum[1:] / spectrum[0]) / (2 * np.pi * 4 / 64)
    np.testing.assert_allclose(shifts, 0.1 * np.arange(1, 6), atol=0.01)
    assert 0.1 < np.median(np.unique(slow)) < 0.9 and len(np.unique(slow[0])) > 2  # edges blended


def test_lightning_grows_monotonically_without_fade():
    video = procedural.lightning((40, 40), 8, seed=3)
    lit = [(frame > 0.6).sum() for frame in video]
    assert lit[0] < lit[-1] and all(a <= b for a, b in zip(lit, lit[1:], strict=False))


def test_spinner_spins_down():
    video = procedural.spinner((40, 40), 8, seed=0, spin_down_per_frame=0.3)
    change = [np.abs(video[k + 1] - video[k]).mean() for k in range(7)]
    assert change[-1] < change[0]


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: procedural.fan((8, 8), 0), "frames=0"),
        (lambda: procedural.fan((8, 8), 2, blades=0), "blades"),
        (lambda: procedural.spinner((8, 8), 2, lobes=9), "lobes=9"),
        (lambda: procedural.lightning((8, 8), 2, growth_fraction=0), "growth_fraction"),
        (lambda: procedural.bars((8, 8), 2, duty=2), "duty"),
        (lambda: procedural.moving_disc((8, 8), 2, velocity_per_frame=3), "velocity_per_frame"),
        (lambda: procedural.static_blocks("8y8", 2), "size"),
        (lambda: procedural.fan((8, 8), 2, supersample=0), "supersample"),
    ],
)
def test_bad_parameters_name_themselves(call, match):
    with pytest.raises(SceneError, match=match):
        call()


@pytest.mark.parametrize("motion", ["pan", "rotate", "zoom", "deform", "flash", "occlusion"])
def test_photo_motions_move_and_stay_in_range(motion):
    from scenes.photo import photo

    speed = {"pan": 2.0, "rotate": 3.0, "zoom": 0.03, "deform": 3.0, "flash": 0.5, "occlusion": 6.0}[motion]
    video = photo((40, 48), 6, image="camera", motion=motion, speed=speed)
    assert video.shape == (6, 40, 48) and video.dtype == np.float32
    assert 0.0 <= video.min() and video.max() <= 1.0
    assert np.abs(np.diff(video, axis=0)).mean() > 1e-3  # something changes from frame to frame
    still = photo((40, 48), 2, image="camera", motion=motion, speed=0.0)
    np.testing.assert_allclose(still[1], still[0], atol=1e-6)


def test_photo_moves_an_image_file_of_ones_own(tmp_path):
    """One image is not a video: the photo scene moves it (a single .png path was refused)."""
    import imageio.v3 as iio

    from scenes.photo import photo

    image = np.tile(np.linspace(0, 255, 64).astype(np.uint8), (48, 1))
    iio.imwrite(tmp_path / "ramp.png", image)
    video = photo((24, 32), 3, image=str(tmp_path / "ramp.png"), motion="flash", speed=0.0)
    # the ramp's crop to 3:4, box-filtered: dark left, bright right, scaled by the dtype
    assert video.shape == (3, 24, 32) and video[0, :, 0].max() < 0.05 and video[0, :, -1].min() > 0.95
    with pytest.raises(SceneError, match="image=.*missing.png.*existing image file"):
        photo((24, 32), 2, image=str(tmp_path / "missing.png"))
    # 12-bit data in a 16-bit file read dark without a word; white_level scales it as a video's
    iio.imwrite(tmp_path / "ramp12.png", (image.astype(np.uint16) * 16))
    with pytest.warns(UserWarning, match="fits in 12 bits.*white_level = 4095"):
        dark = photo((24, 32), 1, image=str(tmp_path / "ramp12.png"), motion="flash", speed=0.0)
    bright = photo((24, 32), 1, image=str(tmp_path / "ramp12.png"), motion="flash", speed=0.0, white_level=4095)
    assert dark.max() < 0.07 and bright[0, :, -1].min() > 0.9
    # in colour too: its luma was scaled by the dtype and then again by white_level (near black)
    iio.imwrite(tmp_path / "ramp12.tif", np.repeat((image.astype(np.uint16) * 16)[..., None], 3, axis=-1),
                extension=".tiff")
    colour = photo((24, 32), 1, image=str(tmp_path / "ramp12.tif"), motion="flash", speed=0.0, white_level=4095)
    np.testing.assert_allclose(colour, bright, atol=2e-3)
    with pytest.raises(SceneError, match="white_level=4095.*image file of your own"):
        photo((24, 32), 1, white_level=4095)


def test_huge_block_and_supersample_values_are_refused_or_cheap():
    """A block of 1e9 px allocated exabytes; a supersample of 10**6 ran out of memory."""
    assert procedural.static_blocks((16, 16), 1, block_px=10**9).std() < 1e-6  # one block
    with pytest.raises(SceneError, match=r"supersample=1000000.*\[1, 16\]"):
        procedural.fan((16, 16), 1, supersample=10**6)


def test_photo_pan_is_a_translation():
    from scenes.photo import photo

    video = photo((64, 64), 3, image="camera", motion="pan", speed=2.0)
    # 2 px/frame at 30 degrees: frame 2 is frame 0 moved by (2, 3.46) px; compare the interiors
    shift_r, shift_c = 2 * 2 * 0.5, 2 * 2 * np.cos(np.radians(30))
    from scipy import ndimage

    moved = ndimage.shift(video[0], (shift_r, shift_c), order=1)
    inner = (slice(12, -12), slice(12, -12))
    assert np.abs(moved[inner] - video[2][inner]).mean() < 0.35 * np.abs(video[0][inner] - video[2][inner]).mean()


def test_photo_names_its_bad_parameters():
    from scenes.photo import photo

    with pytest.raises(SceneError, match="image"):
        photo(16, 2, image="no_such_image")
    with pytest.raises(SceneError, match="motion"):
        photo(16, 2, motion="wobble")
    with pytest.raises(SceneError, match="speed"):
        photo(16, 2, motion="flash", speed=2.0)
    for speed in (-1.0, -2.0):  # a scale of 1 + speed per frame: the image would vanish, then flip
        with pytest.raises(SceneError, match="speed"):
            photo(16, 3, motion="zoom", speed=speed)
    for image in ("lfw_subset", "download_all", 123):  # not a photograph that scikit-image ships
        with pytest.raises(SceneError, match="image"):
            photo(16, 2, image=image)


def test_every_listed_photograph_loads_without_a_download():
    from scenes.photo import IMAGES, photo

    for image in IMAGES:
        video = photo(8, 1, image=image)
        assert video.shape == (1, 8, 8) and np.all(np.isfinite(video)), image


def test_a_motion_beyond_half_its_pattern_period_per_frame_warns():
    """Bars moving a whole period per frame were static, a spinner turning 2 pi likewise, silently."""
    with pytest.warns(UserWarning, match=r"bars: speed_px_per_frame = 16 .*looks like 0 \(temporal aliasing\)"):
        procedural.bars((8, 32), 3, period_px=16, speed_px_per_frame=16)
    with pytest.warns(UserWarning, match="spinner: speed_rad_per_frame"):
        procedural.spinner((16, 16), 2, speed_rad_per_frame=2 * np.pi)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in DYNAMIC:  # the defaults move plainly
            SCENES[name]((16, 16), 3, seed=0)
