import numpy as np
import pytest
from recon_cases import setup

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import ForwardOperator as ForwardOperatorBase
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
    """The measurement is what does not fit the operator: the error named the mask."""
    _, _, y = setup(T=4, size=16)
    other = StreakOperator(make_mask(MaskConfig("spca", 4), (12, 16)).mask, 4)
    fails_naming("y", lambda: get_method(method)(y, other))


@pytest.mark.parametrize("method", ITERATIVE)
def test_T_too_large(method):
    _, _, y = setup(T=4, size=16)
    bigger = StreakOperator(make_mask(MaskConfig("spca", 8), (16, 16)).mask, 8)
    fails_naming("y", lambda: get_method(method)(y, bigger))
    with pytest.raises(ParameterError, match="T=8 frames .* or T is too large"):
        get_method(method)(y, bigger)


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


BAD_VALUES = {
    "auto": {"candidates": "gaptv", "holdout": 1.5, "seed": -1, "time_budget_s": 0.0, "progress": "no"},
    "gaptv": {"iterations": 0, "tol": -1.0, "time_budget_s": 0.0, "tv_weight": -1.0, "anchor_weight": -1.0,
              "anchor": "bogus", "init": "bogus", "tv_iterations": 0, "temporal_weight": -1.0, "solver": "bogus",
              "step": 3.0, "progress": "no"},
    "inr": {"iterations": 0, "time_budget_s": -1.0, "time_scale": -1.0, "motion_passes": 0, "batch_size": 0,
            "lr": -1.0, "lr_final": -1.0, "bf16": "maybe", "seed": -1, "threads": 0, "device": "tpu",
            "progress": "no"},
    "inr-paper": {"setting": "bogus", "iterations": 0, "time_budget_s": -1.0, "batch_size": 0, "seed": -1,
                  "threads": 0, "device": "tpu", "progress": "no"},
    "inr-physics": {"iterations": 0, "time_budget_s": -1.0, "batch_size": 0, "lr": -1.0, "lr_final": -1.0,
                    "warm_start": 2.0, "physics_lr": -1.0, "stall_sweeps": -1, "time_scale": -1.0,
                    "motion_passes": 0, "bf16": "maybe", "seed": -1, "threads": 0, "device": "tpu",
                    "progress": "no"},
    "motion": {"passes": 0, "block": 0, "max_speed": -1.0, "step": 0.0, "reach": 0, "window": -1, "sigma": -1.0},
}
BAD_CASES = [(method, option, value) for method, options in BAD_VALUES.items() for option, value in options.items()]


def test_the_bad_value_table_covers_every_option_that_is_not_a_switch():
    from reconstruct import method_names, method_options

    for method in method_names():
        valued = {k for k, v in method_options(method).items() if not isinstance(v, bool)}
        assert valued == set(BAD_VALUES.get(method, {})), method


@pytest.mark.parametrize(("method", "option", "value"), BAD_CASES)
def test_a_bad_option_value_is_refused_by_name_before_any_data(method, option, value):
    """check_options (a run's configuration, a study's points) refuses it without a measurement or operator."""
    from reconstruct import check_options

    fails_naming(f"recon.options.{option}", lambda: check_options(method, {option: value}, prefix="recon.options"))


@pytest.mark.parametrize(("method", "option", "value"), BAD_CASES)
def test_a_bad_option_value_is_refused_by_its_own_name_in_a_direct_call(method, option, value):
    _, operator, y = setup(T=4, size=16)
    fails_naming(option, lambda: get_method(method)(y, operator, **{option: value}))


def test_a_method_of_ones_own_is_not_run_to_check_its_options():
    from reconstruct import METHODS, check_options, register_method

    calls = []

    @register_method("test_own")
    def own(y, operator, *, strength: float = 1.0):
        calls.append(strength)
        raise RuntimeError("ran")

    try:
        assert check_options("test_own", {"strength": -1.0}) == {"strength": -1.0} and not calls
        fails_naming("options.other", lambda: check_options("test_own", {"other": 1}))
    finally:
        del METHODS["test_own"]


def test_video_metrics_refuse_a_range_that_is_not_positive():
    from reconstruct import video_metrics

    video = np.full((2, 16, 16), 0.5)
    for bad in (0.0, -1.0, float("nan")):
        fails_naming("data_range", lambda bad=bad: video_metrics(video, video, data_range=bad))


def test_video_metrics_are_finite_for_exact_frames_and_refuse_a_truth_out_of_range():
    import json

    from reconstruct import video_metrics
    from reconstruct.metrics import PSNR_CAP_DB

    video = np.random.default_rng(0).random((4, 16, 16))
    estimate = np.concatenate([video[:3], 0.9 * video[3:]])
    scores = video_metrics(video, estimate)
    assert scores["psnr_per_frame"][:3] == [PSNR_CAP_DB] * 3 and scores["psnr_per_frame"][3] < 30
    assert np.isfinite(scores["psnr_db"]) and json.dumps(scores, allow_nan=False)
    # the exact frames hold the mean per frame up; over the whole video the error is one frame's in four
    whole = 10 * np.log10(1.0 / np.mean((video - np.clip(estimate, 0, 1)) ** 2))
    assert scores["psnr_video_db"] == pytest.approx(whole) and scores["psnr_video_db"] < 40 < scores["psnr_db"]
    fails_naming("truth", lambda: video_metrics(255 * video, 255 * video))  # 0-255 without data_range
    assert video_metrics(255 * video, 255 * video, data_range=255)["psnr_db"] == PSNR_CAP_DB


def test_auto_refuses_candidate_options_that_are_not_a_table_and_a_name_is_registered_once():
    from reconstruct import register_method

    _, operator, y = setup(T=4, size=16)
    fails_naming("candidates", lambda: reconstruct(y, operator, "auto", candidates=5))
    fails_naming("candidates[0].options",
                 lambda: reconstruct(y, operator, "auto", candidates=[{"method": "gaptv", "options": [1, 2]}]))
    with pytest.raises(ParameterError, match="name='nni'.*replace=True"):
        register_method("nni")
    fails_naming("step", lambda: reconstruct(y, operator, "gaptv", solver="gap", step=2.0))


def test_a_measurement_in_other_units_than_the_scenes_is_refused():
    """Scaled by 1000 (DN, photoelectrons) the methods gave flat videos or diverged silently."""
    video, operator, y = setup("spca", T=4, size=16)
    with pytest.raises(ParameterError, match=r"y=.*times what a white scene gives.*scene units"):
        reconstruct(1000 * y, operator, "nni")
    assert reconstruct(y, operator, "nni").video.shape == video.shape
    assert reconstruct(y / 1000, operator, "nni").video.shape == video.shape  # a dark scene is a scene
    from physics import NoiseConfig, add_noise

    # Poisson noise of 0.1 photons per unit: single pixels read ten times a white scene's
    shot = add_noise(y, NoiseConfig(photons=0.1), np.random.default_rng(0))
    assert reconstruct(shot, operator, "nni").video.shape == video.shape
    # A sign error gave a negative video without a word; a black scene's noise is a scene.
    with pytest.raises(ParameterError, match=r"y=.*times what a white scene gives.*sign error"):
        reconstruct(-y, operator, "gaptv")
    black = add_noise(0 * y, NoiseConfig(sigma=0.02), np.random.default_rng(0))
    assert reconstruct(black, operator, "nni").video.shape == video.shape


def test_a_dim_measurement_gives_the_same_video_at_any_dimness():
    """GAP-TV's TV weight is absolute: at 0.1 % of white it over-smoothed (-9.6 dB on a 128 x 128 drop40);
    a measurement below DIM_LEVEL is reconstructed at that level and scaled back."""
    from reconstruct.registry import DIM_LEVEL, scene_level

    video, operator, y = setup("spca", T=4, size=16)
    options = dict(iterations=10, progress=False)
    bright = reconstruct(y, operator, "gaptv", **options)
    assert bright.info["scene_scale"] == 1.0
    np.testing.assert_array_equal(bright.video, get_method("gaptv")(y, operator, **options).video)
    dim = {c: reconstruct(c * y, operator, "gaptv", **options) for c in (0.1, 1e-3)}
    peak = scene_level(y, operator)[1]
    for c, out in dim.items():
        assert out.info["scene_scale"] == pytest.approx(DIM_LEVEL / (c * peak), rel=1e-5)
    np.testing.assert_allclose(dim[0.1].video / 0.1, dim[1e-3].video / 1e-3, rtol=1e-3, atol=1e-4)
    # unscaled, the dimmer one is smoothed flat
    flat = get_method("gaptv")(1e-3 * y, operator, **options).video / 1e-3
    assert np.abs(flat - video).mean() > 1.5 * np.abs(dim[1e-3].video / 1e-3 - video).mean()


def test_samples_on_one_line_and_an_operator_without_its_adjoint_are_named():
    mask = np.zeros((16, 16), np.float32)
    mask[5, :] = 1
    operator = StreakOperator(mask, 4)
    y = operator.forward(np.full((4, 16, 16), 0.5, np.float32))
    with pytest.raises(ParameterError, match="mask=.*on one line"):
        reconstruct(y, operator, "linear")
    assert reconstruct(y, operator, "nni").video.shape == (4, 16, 16)

    class NoAdjoint(StreakOperator):
        _adjoint = ForwardOperatorBase._adjoint

    with pytest.raises(NotImplementedError, match="NoAdjoint must implement _adjoint"):
        NoAdjoint(np.ones((8, 8), np.float32), 2).adjoint(np.zeros((8, 9), np.float32))


def test_a_measurement_one_column_short_is_named_alike_by_every_method():
    """nni named the shape and the others a too large T (the measurement, cropped, was wrong as
    often); and holdout's two refusals named two intervals."""
    _, operator, y = setup("spca", T=4, size=16)
    for method in ("nni", "gaptv"):
        with pytest.raises(ParameterError, match=r"y='shape \(16, 18\)' is not allowed: 19 columns, .*T=4 .*"
                                                 r"cropped, or T is too large"):
            reconstruct(y[:, :-1], operator, method)
    for fraction in (0, 0.9):
        with pytest.raises(ParameterError, match=r"holdout=.* must be in \(0, 0.5\]"):
            reconstruct(y, operator, "auto", holdout=fraction)


def test_a_measurement_beyond_float32_is_named_and_one_near_its_smallest_rescaled_exactly():
    """1e-40 of a measurement (float32 subnormals, or float64) overflowed its rescale and was
    refused as NaN; 1e39 in float64 became inf and was refused as NaN too."""
    _, operator, y = setup("spca", T=4, size=16)
    reference = reconstruct(y, operator, "nni").video
    for dim in ((y.astype(np.float64) * 1e-40).astype(np.float32), y.astype(np.float64) * 1e-40):
        video = reconstruct(dim, operator, "nni").video.astype(np.float64) * 1e40
        np.testing.assert_allclose(video, reference, rtol=1e-3, atol=1e-4)
    with pytest.raises(ParameterError, match=r"^y=.* within float32's range"):
        reconstruct(y.astype(np.float64) * 1e39, operator, "nni")


def test_a_still_photograph_scores_perfectly_on_a_still_scene_only():
    from reconstruct import still_metrics

    still = np.full((4, 16, 16), 0.3, np.float32)
    still[:, 4:9, 4:9] = 0.8
    still[0, 0, 0] = 0.31  # not a perfect still (the PSNR would be infinite)
    assert still_metrics(still)["ssim"] == pytest.approx(1.0, abs=1e-3)
    moving = np.stack([np.roll(still[1], 2 * k, axis=1) for k in range(4)])
    scores = still_metrics(moving)
    assert scores["psnr_db"] < 25 and scores["ssim"] < 0.95
    # a reconstruction that resolved the motion beats it
    from reconstruct import video_metrics

    assert video_metrics(moving, moving + 0.01)["psnr_db"] > scores["psnr_db"]


def test_auto_passes_its_seed_and_progress_to_the_candidates_that_take_them():
    """Its seed chose only the held-out pixels (the INRs always ran with seed 0), and it took no progress."""
    from reconstruct.holdout import score_split, split

    _, operator, y = setup("spca", T=4, size=16)
    pool = ["cubic", {"method": "inr", "options": {"iterations": 5, "seed": 3}},
            {"method": "inr-physics", "options": {"iterations": 5}}]
    scores = {}
    for seed in (0, 2):
        out = reconstruct(y, operator, "auto", candidates=pool, seed=seed, progress=False)
        scores[seed] = {h["method"]: h["holdout_rmse"] for h in out.info["holdout"]}
        # the options as given, which the info records
        assert [h["options"] for h in out.info["holdout"]] == [{}, {"iterations": 5, "seed": 3}, {"iterations": 5}]
    held = {seed: split(operator, 0.1, seed) for seed in (0, 2)}
    for seed, method, options in ((2, "inr", {"seed": 3}), (2, "inr-physics", {"seed": 2}),
                                  (0, "inr-physics", {"seed": 0})):
        alone = score_split(y, operator, method, held[seed], iterations=5, progress=False, **options)
        assert alone["holdout_rmse"] == scores[seed][method], (seed, method)
    fails_naming("progress", lambda: reconstruct(y, operator, "auto", progress="yes"))


def test_reconstruct_names_a_non_operator_and_takes_a_tensor_that_requires_grad():
    import torch

    video, operator, y = setup(T=4, size=16)
    fails_naming("operator", lambda: reconstruct(y, "op", "nni"))
    fails_naming("operator", lambda: reconstruct(y, None, "nni"))
    tensor = torch.from_numpy(np.asarray(y)).requires_grad_()
    np.testing.assert_array_equal(reconstruct(tensor, operator, "nni").video, reconstruct(y, operator, "nni").video)


@pytest.mark.parametrize("method", ["linear", "cubic", "gaptv"])
def test_a_mask_too_sparse_to_triangulate_is_named(method):
    mask = np.zeros((16, 16), np.float32)
    mask[3, 5] = mask[9, 11] = 1
    operator = StreakOperator(mask, 4)
    y = operator.forward(np.full(operator.video_shape, 0.5, np.float32))
    fails_naming("operator", lambda: reconstruct(y, operator, method))


def test_options_and_measurements_found_by_a_reconstruction_probe_are_refused_by_name():
    """A velocity grid of 128 TB, a learning rate that grew 2000-fold, a complex y that lost its
    imaginary part: each ran (or failed inside torch) instead."""
    _, operator, y = setup(T=4, size=16)
    fails_naming("max_speed", lambda: reconstruct(y, operator, "motion", max_speed=1e6))
    fails_naming("lr_final", lambda: reconstruct(y, operator, "inr", lr_final=1.0))
    fails_naming("y", lambda: reconstruct(y.astype(np.complex64), operator, "nni"))
    fails_naming("y", lambda: reconstruct(y.T.copy(), operator, "gaptv", progress=False))
