"""How the DMD shows grey frames: analogue, halftoned binary frames, or PWM bit-planes in time."""

import numpy as np
import pytest
from scipy.ndimage import uniform_filter

from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.optics.dmd import BitPlaneDisplay, DMDConfig, display_frames, halftone
from physics._validate import ParameterError


def test_halftone_is_binary_and_keeps_the_local_mean():
    rows, cols = np.mgrid[:96, :96]
    ramp = np.stack([cols / 95.0, 0.3 + 0 * cols, rows / 95.0]).astype(np.float32)
    out = halftone(ramp)
    assert set(np.unique(out)) <= {0.0, 1.0}
    local = uniform_filter(out, size=(1, 9, 9))[:, 8:-8, 8:-8]
    target = uniform_filter(ramp, size=(1, 9, 9))[:, 8:-8, 8:-8]
    assert np.abs(local - target).mean() < 0.02
    assert out[1].mean() == pytest.approx(0.3, abs=0.01)


def test_bit_planes_show_each_level_for_its_share_of_the_frame():
    levels = np.array([[[0.0, 1 / 7, 3 / 7, 5 / 7, 1.0]]], np.float32)
    display = BitPlaneDisplay(levels, 3, frame_period_s=1e-4)
    np.testing.assert_allclose(display(0, 0.0, 1e-4), levels[0], atol=1e-6)  # the whole frame
    # Most significant plane first, for 4/7 of the frame; then 2/7; then 1/7.
    np.testing.assert_allclose(display(0, 0.0, 4e-4 / 7), [[0, 0, 0, 1, 1]], atol=1e-9)
    np.testing.assert_allclose(display(0, 4e-4 / 7, 6e-4 / 7), [[0, 0, 1, 0, 1]], atol=1e-9)
    np.testing.assert_allclose(display(0, 6e-4 / 7, 1e-4), [[0, 1, 1, 1, 1]], atol=1e-9)
    np.testing.assert_array_equal(display(0, 0.5e-4, 0.5e-4), [[0, 0, 0, 1, 1]])  # an instant


def test_display_frames_respects_the_code():
    T, shape = 4, (24, 24)
    mask = make_mask(MaskConfig("spca", T), shape).mask
    video = np.random.default_rng(0).random((T, *shape)).astype(np.float32)
    analogue, none = display_frames(video, mask, DMDConfig(bit_depth=0), 1e-4)
    np.testing.assert_array_equal(analogue, video * mask)
    assert none is None
    binary, _ = display_frames(video, mask, DMDConfig(bit_depth=1), 1e-4)
    assert set(np.unique(binary)) <= {0.0, 1.0} and not binary[:, mask == 0].any()
    quantised, shown = display_frames(video, mask, DMDConfig(bit_depth=4), 1e-4)
    np.testing.assert_allclose(shown(2, 2e-4, 3e-4), quantised[2], atol=1e-6)
    assert np.abs(quantised - video * mask).max() <= 0.5 / 15 + 1e-6


@pytest.mark.parametrize("value", [-1, 9, 1.5])
def test_bit_depth_is_checked(value):
    with pytest.raises(ParameterError, match="dmd.bit_depth"):
        DMDConfig(bit_depth=value)
