"""EXR output of per-step renders: values, header attributes, exposure."""

from __future__ import annotations

import numpy as np
import pytest

from optics_sim.render.engine import RenderResult
from optics_sim.render.outputs import EXPOSURE_NAME, read_steps, write_steps


def _result(steps=3, shape=(4, 5)):
    rng = np.random.default_rng(0)
    t0 = np.arange(steps) * 1e-4
    return RenderResult(
        images=rng.random((steps, *shape)).astype(np.float32), t_start_s=t0, t_end_s=t0 + 1e-4,
        frame=np.arange(steps), galvo_angle_rad=np.stack([t0, t0 + 1e-4], 1) * 2.0, sampling={"spp": 64},
        pixel_pitch_um=5.5, wavelength_band_nm=(500.0, 550.0), wavelength_mean_nm=525.0,
        config_hash="abc123", seconds_per_step=np.zeros(steps),
    )


def test_write_steps_round_trips_with_headers(tmp_path):
    from optics_sim.io import read_exr

    result = _result()
    paths = write_steps(tmp_path, result)
    assert len(paths) == 5
    images, headers = read_steps(tmp_path)
    np.testing.assert_array_equal(images, result.images)
    assert headers[1]["t_start_s"] == pytest.approx(1e-4)
    assert headers[2]["galvo_angle_end_rad"] == pytest.approx(6e-4)
    assert headers[0]["spp"] == 64 and headers[0]["config_hash"] == "abc123"
    assert headers[0]["pixel_pitch_um"] == pytest.approx(5.5)
    assert headers[0]["wavelength_min_nm"] == pytest.approx(500.0)
    channels, header = read_exr(tmp_path / EXPOSURE_NAME)
    np.testing.assert_allclose(channels["Y"], result.images.sum(0) * 1e-4, rtol=1e-5)
    assert header["unit"] == "J/mm^2"


def test_read_steps_needs_an_index(tmp_path):
    with pytest.raises(FileNotFoundError, match="steps.json"):
        read_steps(tmp_path)
