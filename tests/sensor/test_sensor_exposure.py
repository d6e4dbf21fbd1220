"""The exposure timeline: DMD frames, sub-steps, dark margins, bad exposures."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from optics_sim.config import from_dict, to_dict
from optics_sim.exposure import DARK_FRAME, ExposureConfig, build_timeline, substeps_for_shear
from physics._validate import ParameterError


@pytest.mark.parametrize(
    "shear, expected", [(0.0, 1), (0.25, 1), (0.26, 2), (1.0, 4), (1.31, 6), (-1.31, 6), (3.0, 12)]
)
def test_auto_substeps_keep_motion_below_a_quarter_pixel(shear, expected):
    assert substeps_for_shear(shear, 0.25) == expected


@given(st.floats(0.0, 50.0), st.floats(0.05, 2.0))
def test_auto_substeps_are_the_fewest_that_bound_the_motion(shear, max_step):
    n = substeps_for_shear(shear, max_step)
    assert shear / n <= max_step * (1 + 1e-6)
    assert n == 1 or shear / (n - 1) > max_step * (1 - 1e-6)


def test_default_exposure_is_exactly_the_animation():
    cfg = ExposureConfig(n_frames=5, substeps="auto")
    timeline = build_timeline(cfg, shear_px_per_frame=1.31)
    assert timeline.substeps == 6 and len(timeline) == 5 * 6
    assert np.all(timeline.lit)
    per_frame = np.bincount(timeline.frame, weights=timeline.weight)
    np.testing.assert_allclose(per_frame, np.ones(5))
    assert timeline.t_start_s[0] == 0.0 and timeline.t_end_s[-1] == pytest.approx(5e-4)
    np.testing.assert_allclose(timeline.t_end_s - timeline.t_start_s, timeline.weight * cfg.frame_period_s)


def test_exposure_may_start_before_and_end_after_the_animation():
    cfg = ExposureConfig(n_frames=3, exposure_start_s=-0.5e-4, exposure_end_s=3.25e-4, substeps=2)
    timeline = build_timeline(cfg)
    assert timeline.frame[0] == DARK_FRAME and timeline.frame[-1] == DARK_FRAME
    assert timeline.weight[0] == pytest.approx(0.5) and timeline.weight[-1] == pytest.approx(0.25)
    np.testing.assert_allclose(timeline.t_end_s[:-1], timeline.t_start_s[1:])
    assert timeline.weight.sum() * cfg.frame_period_s == pytest.approx(cfg.exposure_s)
    assert list(timeline.frame[1:-1]) == [0, 0, 1, 1, 2, 2]


def test_a_partly_exposed_frame_gets_proportionally_fewer_substeps():
    cfg = ExposureConfig(n_frames=4, exposure_start_s=0.5e-4, exposure_end_s=2.2e-4, substeps=8)
    timeline = build_timeline(cfg)
    counts = np.bincount(timeline.frame)
    assert list(counts) == [4, 8, math.ceil(8 * 0.2)]
    np.testing.assert_allclose(np.bincount(timeline.frame, weights=timeline.weight), [0.5, 1.0, 0.2])
    mids = timeline.t_mid_s
    assert np.all((mids > timeline.t_start_s) & (mids < timeline.t_end_s))


def test_explicit_substeps_do_not_need_the_shear():
    timeline = build_timeline(ExposureConfig(n_frames=2, substeps=3), shear_px_per_frame=100.0)
    assert timeline.substeps == 3 and len(timeline) == 6


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (
            {"exposure_start_s": 1e-4, "exposure_end_s": 0.5e-4},
            "exposure_end_s",
        ),  # negative duration
        ({"exposure_start_s": 1e-4, "exposure_end_s": 1e-4}, "exposure_end_s"),  # zero duration
        ({"exposure_start_s": -3e-4, "exposure_end_s": -1e-4}, "exposure_start_s"),  # all before
        ({"exposure_start_s": 2e-3, "exposure_end_s": 3e-3}, "exposure_start_s"),  # all after
        ({"substeps": 0}, "substeps"),
        ({"frame_rate_hz": -10.0}, "frame_rate_hz"),
    ],
)
def test_bad_exposures_name_the_parameter(kwargs, name):
    with pytest.raises(ParameterError) as err:
        ExposureConfig(n_frames=16, **kwargs)
    assert err.value.name == name


def test_auto_substeps_need_the_shear():
    with pytest.raises(ParameterError, match="shear_px_per_frame"):
        build_timeline(ExposureConfig(n_frames=4, substeps="auto"))


def test_one_step_per_frame_by_default_and_the_frames_must_be_known():
    timeline = build_timeline(ExposureConfig(n_frames=3))
    assert timeline.substeps == 1 and list(timeline.frame) == [0, 1, 2]
    with pytest.raises(ParameterError, match="exposure.n_frames"):
        build_timeline(ExposureConfig())


def test_config_round_trips_with_auto_and_integer_substeps():
    for substeps in ("auto", 4):
        cfg = ExposureConfig(substeps=substeps, exposure_start_s=-1e-5)
        assert from_dict(ExposureConfig, to_dict(cfg)) == cfg
