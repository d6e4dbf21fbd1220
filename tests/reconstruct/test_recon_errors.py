import numpy as np
import pytest
from recon_cases import setup

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from physics._validate import ParameterError
from reconstruct import get_method, reconstruct

ITERATIVE = ["gaptv", "inr-paper", "inr", "inr-physics"]
ALL = ["nni", "linear", "cubic", *ITERATIVE]


def fails_naming(name, fn):
    with pytest.raises(ParameterError) as err:
        fn()
    assert err.value.name == name
    assert name in str(err.value)


@pytest.mark.parametrize("method", ITERATIVE)
def test_mask_rows_must_match(method):
    _, _, y = setup(T=4, size=16)
    other = StreakOperator(make_mask(MaskConfig("spca", 4), (12, 16)).mask, 4)
    fails_naming("mask", lambda: get_method(method)(y, other))


@pytest.mark.parametrize("method", ITERATIVE)
def test_T_too_large(method):
    _, _, y = setup(T=4, size=16)
    bigger = StreakOperator(make_mask(MaskConfig("spca", 8), (16, 16)).mask, 8)
    fails_naming("T", lambda: get_method(method)(y, bigger))


@pytest.mark.parametrize("method", ITERATIVE)
@pytest.mark.parametrize("budget", [0, -1.0, float("nan")])
def test_time_budget_must_be_positive(method, budget):
    _, operator, y = setup(T=4, size=16)
    fails_naming("time_budget_s", lambda: get_method(method)(y, operator, time_budget_s=budget))


@pytest.mark.parametrize("method", ITERATIVE)
def test_nan_in_measurement_direct(method):
    _, operator, y = setup(T=4, size=16)
    y = y.copy()
    y[3, 5] = np.nan
    fails_naming("y", lambda: get_method(method)(y, operator))


@pytest.mark.parametrize("method", ALL)
def test_nan_in_measurement_through_registry(method):
    _, operator, y = setup(T=4, size=16)
    y = y.copy()
    y[0, 0] = np.nan
    with pytest.raises(ValueError, match="y"):
        reconstruct(y, operator, method)


@pytest.mark.parametrize(("option", "value"), [("init", "bogus"), ("tv_weight", 0.0), ("iterations", 0)])
def test_gaptv_options(option, value):
    _, operator, y = setup(T=4, size=16)
    fails_naming(option, lambda: reconstruct(y, operator, "gaptv", **{option: value}))


def test_inr_options():
    _, operator, y = setup(T=4, size=16)
    fails_naming("setting", lambda: reconstruct(y, operator, "inr-paper", setting="gpu"))
    fails_naming("device", lambda: reconstruct(y, operator, "inr", device="tpu"))
    for bad in (-1, 2.5):
        fails_naming("stall_sweeps", lambda bad=bad: reconstruct(y, operator, "inr-physics", stall_sweeps=bad))


@pytest.mark.parametrize("method", ["inr", "inr-physics"])
@pytest.mark.parametrize(("option", "value"), [("time_scale", 0.0), ("time_scale", -1.0), ("motion_passes", 0)])
def test_motion_coordinate_options(method, option, value):
    _, operator, y = setup(T=4, size=16)
    fails_naming(option, lambda: reconstruct(y, operator, method, **{option: value}))


@pytest.mark.parametrize(("method", "option"), [("inr", "residual"), ("inr", "motion"), ("gaptv", "space_time"),
                                                ("auto", "blend")])
@pytest.mark.parametrize("value", ["false", "maybe", 1])
def test_a_switch_takes_a_bool_only(method, option, value):
    _, operator, y = setup(T=4, size=16)
    fails_naming(f"options.{option}", lambda: reconstruct(y, operator, method, **{option: value}))


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="a CUDA device is present")
@pytest.mark.parametrize("method", ["inr-paper", "inr", "inr-physics"])
def test_cuda_without_a_device_is_refused_by_name(method):
    _, operator, y = setup(T=4, size=16)
    fails_naming("device", lambda: get_method(method)(y, operator, device="cuda", iterations=2, progress=False))


def test_metrics_refuse_non_finite_videos():
    from reconstruct import video_metrics

    video = np.full((2, 16, 16), 0.5)
    fails_naming("estimate", lambda: video_metrics(video, np.full_like(video, np.nan)))
    fails_naming("truth", lambda: video_metrics(np.full_like(video, np.inf), video))
