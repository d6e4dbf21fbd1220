"""Round trips and error cases of scenes.load_video for every supported input."""

from __future__ import annotations

import warnings
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import OpenEXR
import pytest
import scipy.io
import tifffile

from scenes import SceneError, fit_size, load_video, loaders


@pytest.fixture
def video_u8() -> np.ndarray:
    """A (T, H, W) uint8 video with distinct frames."""
    rng = np.random.default_rng(3)
    return rng.integers(0, 256, (5, 12, 14), dtype=np.uint8)


def write_exr(path: Path, channels: dict[str, np.ndarray]) -> None:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    data = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    with OpenEXR.File(header, data) as exr:
        exr.write(str(path))


def test_mat_round_trip(tmp_path, video_u8):
    path = tmp_path / "v.mat"
    scipy.io.savemat(path, {"orig": np.moveaxis(video_u8, 0, -1), "mask": np.ones((2, 2))})
    video = load_video(path)
    assert video.dtype == np.float32 and video.shape == video_u8.shape
    np.testing.assert_allclose(video, video_u8 / 255.0, atol=1e-6)


def test_plain_integer_arrays_are_scaled_by_the_bits_they_fill_and_said_so(tmp_path, video_u8):
    """np.save of plain integers writes int64: divided by its dtype's maximum, 0-255 came out black."""
    path = tmp_path / "v.npy"
    np.save(path, video_u8.astype(np.int64))
    with pytest.warns(UserWarning, match="int64 data .* divided by 255"):
        np.testing.assert_allclose(load_video(path), video_u8 / 255.0, atol=1e-6)
    np.save(path, video_u8.astype(np.int32) * 16)
    with pytest.warns(UserWarning, match="divided by 65535"):
        np.testing.assert_allclose(load_video(path), video_u8.astype(np.int32) * 16 / 65535.0, atol=1e-6)
    np.save(path, video_u8.astype(np.int16) - 100)
    with pytest.raises(SceneError, match="int16 values down to -100.*integers >= 0"):
        load_video(path)


def test_mat_without_orig_takes_its_only_video_or_the_named_one(tmp_path, video_u8):
    path = tmp_path / "v.mat"
    hwt = np.moveaxis(video_u8, 0, -1)
    scipy.io.savemat(path, {"frames": hwt, "mask": np.ones((2, 2))})
    np.testing.assert_allclose(load_video(path), video_u8 / 255.0, atol=1e-6)
    scipy.io.savemat(path, {"frames": hwt, "other": hwt[::-1]})
    with pytest.raises(SceneError, match="'orig'.*variable.*frames .*other"):
        load_video(path)
    np.testing.assert_allclose(load_video(path, variable="other"), video_u8[:, ::-1] / 255.0, atol=1e-6)
    with pytest.raises(SceneError, match="variable='missing'.*frames"):
        load_video(path, variable="missing")
    with pytest.raises(SceneError, match="variable=.*only .mat"):
        load_video(tmp_path / "v.npy", variable="frames")


def test_mat_rgb_video_is_reduced_to_luminance(tmp_path, video_u8):
    rgb = np.stack([video_u8, video_u8 // 2, video_u8 // 4], axis=-1)  # (T, H, W, 3)
    scipy.io.savemat(tmp_path / "v.mat", {"orig": np.moveaxis(rgb, 0, -1)})  # (H, W, 3, T)
    expected = (rgb / 255.0) @ np.asarray(loaders.LUMA_WEIGHTS)
    np.testing.assert_allclose(load_video(tmp_path / "v.mat"), expected, atol=1e-6)


def test_mat_with_2d_orig_is_rejected(tmp_path):
    path = tmp_path / "v.mat"
    scipy.io.savemat(path, {"orig": np.zeros((4, 4))})
    with pytest.raises(SceneError, match=r"\(H, W, T\) or \(H, W, 3, T\)"):
        load_video(path)


def test_float_video_on_another_scale_is_refused_and_white_level_states_it(tmp_path, video_u8):
    """A MATLAB double video of 0-255 was clipped to a white video that scored 100 dB."""
    np.save(tmp_path / "v.npy", video_u8.astype(np.float64))
    with pytest.raises(SceneError, match="float values up to 2.*white_level"):
        load_video(tmp_path / "v.npy")
    np.testing.assert_allclose(load_video(tmp_path / "v.npy", white_level=255), video_u8 / 255.0, atol=1e-6)
    with pytest.raises(SceneError, match="white_level=0"):
        load_video(tmp_path / "v.npy", white_level=0)


def test_twelve_bit_data_in_uint16_warns_and_white_level_scales_it(tmp_path, video_u8):
    data = video_u8.astype(np.uint16) * 16  # up to 4080: 12-bit
    np.save(tmp_path / "v.npy", data)
    with pytest.warns(UserWarning, match="fits in 12 bits.*white_level = 4095"):
        load_video(tmp_path / "v.npy")
    np.testing.assert_allclose(load_video(tmp_path / "v.npy", white_level=4095), data / 4095.0, atol=1e-6)
    np.save(tmp_path / "v.npy", data * 16)  # 16-bit data: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_video(tmp_path / "v.npy")


def test_multi_page_tiff_is_a_video_and_one_image_is_refused(tmp_path, video_u8):
    tifffile.imwrite(tmp_path / "v.tif", video_u8)
    np.testing.assert_allclose(load_video(tmp_path / "v.tif"), video_u8 / 255.0, atol=1e-6)
    tifffile.imwrite(tmp_path / "one.tif", video_u8[0])
    with pytest.raises(SceneError, match="multi-page TIFF.*'photo'"):
        load_video(tmp_path / "one.tif")
    iio.imwrite(tmp_path / "one.png", video_u8[0])
    with pytest.raises(SceneError, match="not one image.*'photo'"):
        load_video(tmp_path / "one.png")


def test_an_empty_name_is_refused(tmp_path, monkeypatch):
    """Path("") is the working folder: a stray image there was read as a video."""
    monkeypatch.chdir(tmp_path)
    iio.imwrite(tmp_path / "stray.png", np.zeros((4, 4), np.uint8))
    with pytest.raises(SceneError, match="path=''.*empty"):
        load_video("")


def test_npy_round_trip_uint16_and_rgb(tmp_path, video_u8):
    path = tmp_path / "v.npy"
    np.save(path, video_u8.astype(np.uint16) * 257)
    np.testing.assert_allclose(load_video(path), video_u8 / 255.0, atol=1e-6)
    rgb = np.stack([video_u8, np.zeros_like(video_u8), video_u8], axis=-1)
    np.save(path, rgb)
    expected = (0.2126 + 0.0722) * video_u8 / 255.0
    np.testing.assert_allclose(load_video(path), expected, atol=1e-6)


def test_npy_float_is_clipped_with_a_warning(tmp_path):
    data = np.linspace(-0.5, 1.5, 2 * 3 * 4).reshape(2, 3, 4)
    np.save(tmp_path / "v.npy", data)
    with pytest.warns(UserWarning, match="clipped"):
        video = load_video(tmp_path / "v.npy")
    np.testing.assert_allclose(video, np.clip(data, 0, 1), atol=1e-6)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_npy_nan_or_inf_is_rejected(tmp_path, bad):
    data = np.zeros((2, 3, 4), np.float32)
    data[1, 2, 3] = bad
    np.save(tmp_path / "v.npy", data)
    with pytest.raises(SceneError, match="NaN or Inf"):
        load_video(tmp_path / "v.npy")


@pytest.mark.parametrize("shape", [(4, 5), (2, 3, 4, 5, 6), (2, 3, 4, 2)])
def test_npy_wrong_dimensionality_is_rejected(tmp_path, shape):
    np.save(tmp_path / "v.npy", np.zeros(shape))
    with pytest.raises(SceneError, match="dimensions|channels|shape"):
        load_video(tmp_path / "v.npy")


def test_png_folder_in_natural_order(tmp_path, video_u8):
    for k, frame in enumerate(video_u8):
        iio.imwrite(tmp_path / f"frame{k * 5}.png", frame)  # frame0, frame5, frame10, ...
    (tmp_path / "notes.txt").write_text("ignored")
    np.testing.assert_allclose(load_video(tmp_path), video_u8 / 255.0, atol=1e-6)


def test_tiff_folder_uint16(tmp_path, video_u8):
    for k, frame in enumerate(video_u8):
        iio.imwrite(tmp_path / f"{k:03d}.tif", frame.astype(np.uint16) * 257)
    np.testing.assert_allclose(load_video(tmp_path), video_u8 / 255.0, atol=1e-6)


def test_exr_folder_y_and_rgb(tmp_path, video_u8):
    frames = video_u8 / 255.0
    write_exr(tmp_path / "a0.exr", {"Y": frames[0]})
    write_exr(tmp_path / "a1.exr", {"R": frames[1], "G": frames[1], "B": frames[1]})
    video = load_video(tmp_path)
    np.testing.assert_allclose(video, frames[:2], atol=1e-6)


def test_folder_with_mixed_sizes_is_rejected(tmp_path):
    iio.imwrite(tmp_path / "0.png", np.zeros((4, 4), np.uint8))
    iio.imwrite(tmp_path / "1.png", np.zeros((4, 5), np.uint8))
    with pytest.raises(SceneError, match="one size"):
        load_video(tmp_path)


def test_empty_folder_is_rejected(tmp_path):
    with pytest.raises(SceneError, match="no .png"):
        load_video(tmp_path)


def test_gif_round_trip(tmp_path, video_u8):
    path = tmp_path / "v.gif"
    iio.imwrite(path, video_u8, duration=100, loop=0)
    np.testing.assert_allclose(
        load_video(path, frames=3, start=1), video_u8[1:4] / 255.0, atol=1e-6
    )


def test_mp4_without_backend_says_what_to_install(tmp_path, monkeypatch):
    path = tmp_path / "v.mp4"
    path.write_bytes(b"\x00" * 64)
    monkeypatch.setattr(loaders, "_video_backend_available", lambda: False)
    with pytest.raises(SceneError, match="pip install imageio-ffmpeg"):
        load_video(path)


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="nope.mat.*existing video"):
        load_video(tmp_path / "nope.mat")


@pytest.mark.parametrize("name", ["v.mat", "v.npy", "v.gif"])
def test_unreadable_file(tmp_path, name):
    (tmp_path / name).write_bytes(b"this is not a video")
    with pytest.raises(SceneError, match="could not be read"):
        load_video(tmp_path / name)


def test_unsupported_suffix(tmp_path):
    (tmp_path / "v.xyz").write_text("x")
    with pytest.raises(SceneError, match="unsupported file type"):
        load_video(tmp_path / "v.xyz")


def test_too_few_frames(tmp_path, video_u8):
    np.save(tmp_path / "v.npy", video_u8)
    with pytest.raises(SceneError, match="too few frames.*has 5"):
        load_video(tmp_path / "v.npy", frames=4, start=2)
    with pytest.raises(SceneError, match="too few frames"):
        load_video(tmp_path / "v.npy", start=5)
    assert load_video(tmp_path / "v.npy", frames=3, start=2).shape == (3, 12, 14)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"frames": 0}, "frames=0"),
        ({"start": -1}, "start=-1"),
        ({"size": (0, 4)}, "size"),
        ({"size": "axb"}, "HxW"),
    ],
)
def test_bad_arguments(tmp_path, video_u8, kwargs, match):
    np.save(tmp_path / "v.npy", video_u8)
    with pytest.raises(SceneError, match=match):
        load_video(tmp_path / "v.npy", **kwargs)


def test_a_videos_stored_shape_and_what_fitting_does_to_it(tmp_path, video_u8):
    np.save(tmp_path / "v.npy", video_u8)
    scipy.io.savemat(tmp_path / "v.mat", {"orig": np.moveaxis(video_u8, 0, -1)})
    tifffile.imwrite(tmp_path / "v.tif", video_u8)
    (tmp_path / "frames").mkdir()
    for k, frame in enumerate(video_u8):
        iio.imwrite(tmp_path / "frames" / f"f{k}.png", frame)
    for name in ("v.npy", "v.mat", "v.tif", "frames"):
        assert loaders.video_shape(tmp_path / name) == (5, 12, 14), name
    assert loaders.describe_fit((12, 14), (12, 14)) == "as stored"
    assert loaders.describe_fit((12, 14), (12, 12)) == "centre crop to 12x12"
    assert loaders.describe_fit((12, 14), (6, 6)) == "centre crop to 12x12, shrunk to 6x6 (bilinear)"
    assert loaders.describe_fit((12, 14), (24, 28)) == "enlarged to 24x28 (bilinear)"


def test_fit_size_is_an_exact_centre_crop_when_possible():
    video = np.random.default_rng(0).random((2, 10, 20))
    np.testing.assert_array_equal(fit_size(video, (10, 8)), video[:, :, 6:14].astype(np.float32))
    np.testing.assert_array_equal(fit_size(video, (6, 20)), video[:, 2:8, :].astype(np.float32))


def test_fit_size_resizes_after_cropping_to_the_aspect_ratio():
    # A horizontal ramp: cropping the centre then resizing keeps a centred, monotone ramp.
    ramp = np.broadcast_to(np.linspace(0, 1, 40), (3, 20, 40))
    out = fit_size(ramp, (7, 7))
    assert out.shape == (3, 7, 7) and out.dtype == np.float32
    assert np.all(np.diff(out[0, 3]) > 0)
    assert out[0, 3, 3] == pytest.approx(0.5, abs=0.02)
    assert out[0, 3, 0] > 0.2 and out[0, 3, -1] < 0.8  # the sides were cropped away


def test_cacti_benchmark_video(cacti_dir):
    path = cacti_dir / "drop40.mat"
    video = load_video(path, frames=8, start=4)
    raw = scipy.io.loadmat(path)["orig"]
    np.testing.assert_allclose(video, np.moveaxis(raw[:, :, 4:12], -1, 0) / 255.0, atol=1e-6)
    assert load_video(path, size=(64, 96), frames=2).shape == (2, 64, 96)


def test_white_level_scales_colour_videos_and_frame_folders_once(tmp_path):
    """Their integer data was scaled by its dtype as the luma or the stack was formed, then by
    white_level again: 12-bit frames of 4095 loaded at 1.5e-5. Without it a 12-bit folder warns."""
    frames = np.full((3, 8, 10), 4095, np.uint16)
    (tmp_path / "folder").mkdir()
    for k, frame in enumerate(frames):
        iio.imwrite(tmp_path / "folder" / f"f{k}.png", frame)
    np.save(tmp_path / "rgb.npy", np.repeat(frames[..., None], 3, axis=-1))
    for name in ("folder", "rgb.npy"):
        np.testing.assert_allclose(load_video(tmp_path / name, white_level=4095), 1.0, atol=1e-6)
        with pytest.warns(UserWarning, match="fits in 12 bits.*white_level = 4095"):
            assert load_video(tmp_path / name).max() == pytest.approx(4095 / 65535, rel=1e-5)
