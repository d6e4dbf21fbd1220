import numpy as np
import pytest
from recon_cases import setup

import scenes
from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from physics._validate import ParameterError
from reconstruct import reconstruct


def psnr_on(truth, estimate, where):
    err = np.mean((truth[where] - estimate[where]) ** 2)
    return 10 * np.log10(1.0 / max(err, 1e-30))  # inr puts its residual at the samples back: exact there


@pytest.mark.parametrize(
    ("method", "options"),
    [
        ("inr-paper", {"iterations": 400}),
        ("inr-paper", {"setting": "experimental", "iterations": 400, "batch_size": 128}),
        ("inr", {"iterations": 300, "batch_size": 256, "lr": 1e-3, "lr_final": 1e-4}),
    ],
)
def test_overfits_its_samples(method, options):
    video, operator, y = setup("spca", T=4, size=16)
    out = reconstruct(y, operator, method, time_budget_s=None, seed=0, threads=1, progress=False, **options)
    known = operator.expand(y).known
    assert psnr_on(video, out.video, known) > 40
    info = out.info
    assert info["iterations"] == options["iterations"]
    assert info["train_seconds"] > 0 and info["inference_seconds"] > 0
    assert np.isfinite(info["final_loss"])


@pytest.mark.parametrize("kind", ["spca", "random"])
def test_physics_reproduces_the_measurement(kind):
    _, operator, y = setup(kind, T=4, size=16)
    out = reconstruct(
        y,
        operator,
        "inr-physics",
        time_budget_s=None,
        iterations=200,
        lr=1e-3,
        lr_final=1e-5,
        bf16=False,
        seed=0,
        threads=1,
        progress=False,
    )
    relative = np.linalg.norm(operator.forward(out.video) - y) / np.linalg.norm(y)
    assert relative < 1e-3
    assert out.info["relative_residual"] == pytest.approx(relative, rel=1e-3)


@pytest.mark.parametrize("method", ["inr", "inr-physics", "inr-paper", "gaptv"])
def test_seeded_runs_are_identical(method):
    _, operator, y = setup("random", T=4, size=16)
    options = {"iterations": 15, "progress": False}
    if method != "gaptv":
        options.update(time_budget_s=None, seed=3, threads=1)
    a = reconstruct(y, operator, method, **options).video
    b = reconstruct(y, operator, method, **options).video
    assert np.array_equal(a, b)
    if method != "gaptv":
        options["seed"] = 4
        assert not np.array_equal(a, reconstruct(y, operator, method, **options).video)


@pytest.mark.parametrize("method", ["inr", "inr-physics", "gaptv", "motion"])
def test_default_budgets_give_the_same_output_under_a_cpu_hog(method):
    """Defaults stop on steps or convergence, never on the clock: a busy machine changes nothing."""
    import subprocess
    import sys

    _, operator, y = setup("spca", T=4, size=16)
    options = {"iterations": 40} if method.startswith("inr") else {}  # the default stop rule, shorter
    quiet = reconstruct(y, operator, method, **options)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(3)]
    try:
        busy = reconstruct(y, operator, method, **options)
    finally:
        for hog in hogs:
            hog.kill()
    assert np.array_equal(quiet.video, busy.video)
    assert quiet.info.get("stopped_by", "iterations") in ("iterations", "tolerance")


@pytest.mark.parametrize("method", ["inr", "inr-physics"])
def test_frame_gains_follow_a_flashing_scene(method):
    T = 8
    video = scenes.load_scene("photo", size=32, frames=T, image="camera", motion="flash", speed=0.6)
    operator = StreakOperator(make_mask(MaskConfig("spca", T), video.shape[1:]).mask, T)
    y = operator.forward(video)
    options = {"iterations": 400, "batch_size": 256, "lr": 2e-3, "lr_final": 2e-4, "motion": False}
    out = reconstruct(y, operator, method, threads=1, progress=False, frame_gain=True, **options)
    gains = np.array(out.info["frame_gains"])
    brightness = video.mean(axis=(1, 2))
    # the flash spans a factor 4; the gains take it, up to one common factor
    assert np.ptp(brightness) / brightness.min() > 2
    np.testing.assert_allclose(gains / gains.mean(), brightness / brightness.mean(), rtol=0.03)
    plain = reconstruct(y, operator, method, threads=1, progress=False, **options)
    assert "frame_gains" not in plain.info


def test_inference_does_not_depend_on_its_chunk():
    import torch

    from reconstruct.inr.fitting import native_bf16, predict_video
    from reconstruct.inr.siren import SPACE_TIME_MODEL, Siren, grid_coordinates

    torch.manual_seed(0)
    # As the default runs here: emulated bfloat16 rounds differently with the chunk's size.
    net = Siren(**SPACE_TIME_MODEL, bf16=native_bf16(torch.device("cpu")))
    shape = (3, 20, 30)
    inputs = grid_coordinates(shape)
    default, _ = predict_video(net, inputs, shape)
    odd, _ = predict_video(net, inputs, shape, chunk=7)
    assert default.shape == shape and default.dtype == np.float32
    np.testing.assert_allclose(odd, default, rtol=0, atol=1e-6)
    assert np.ptp(default) > 0.01  # a constant field would pass in any order


def test_bf16_auto_follows_the_cpu(monkeypatch):
    import torch

    from reconstruct.inr import fitting

    cpu = torch.device("cpu")
    monkeypatch.setattr(fitting, "_cpu_flags", lambda: frozenset({"avx512f", "amx_bf16"}))
    assert fitting.resolve_bf16("auto", cpu) is True
    monkeypatch.setattr(fitting, "_cpu_flags", lambda: frozenset({"avx512f", "avx2"}))
    assert fitting.resolve_bf16("auto", cpu) is False
    assert fitting.resolve_bf16(True, cpu) is True
    with pytest.raises(ParameterError, match=r"bf16='yes' is not allowed: True, False or 'auto'"):
        fitting.resolve_bf16("yes", cpu)


@pytest.mark.parametrize("method", ["inr", "inr-physics"])
def test_bf16_choice_is_reported(method, monkeypatch):
    from reconstruct.inr import fitting

    monkeypatch.setattr(fitting, "_cpu_flags", lambda: frozenset())
    _, operator, y = setup("random", T=4, size=16)
    options = {"iterations": 4, "batch_size": 64, "threads": 1, "progress": False, "motion": False}
    assert reconstruct(y, operator, method, device="cpu", **options).info["bf16"] is False
    assert reconstruct(y, operator, method, device="cpu", bf16=True, **options).info["bf16"] is True
    with pytest.raises(ParameterError, match="bf16"):
        reconstruct(y, operator, method, bf16="fast", **options)


@pytest.mark.parametrize("iterations", [1, 2, 5])
def test_inr_physics_takes_exactly_its_iterations(iterations):
    """Warm start and measurement fit share the steps; one step is the fit alone."""
    _, operator, y = setup(T=4, size=16)
    info = reconstruct(y, operator, "inr-physics", iterations=iterations, stall_sweeps=0, progress=False).info
    assert info["iterations"] == iterations
    assert info["warm_start_iterations"] == (0 if iterations == 1 else max(1, iterations // 2))


@pytest.mark.parametrize("method", ["inr", "inr-physics", "motion"])
def test_a_callers_torch_settings_neither_break_a_method_nor_change(method):
    """A float64 default dtype or torch.no_grad() around the call made the fits fail."""
    import torch

    _, operator, y = setup(T=4, size=16)
    options = {} if method == "motion" else {"iterations": 3, "progress": False}
    expected = reconstruct(y, operator, method, **options).video
    torch.set_default_dtype(torch.float64)
    try:
        with torch.no_grad():
            video = reconstruct(y, operator, method, **options).video
            assert not torch.is_grad_enabled()
        assert torch.get_default_dtype() == torch.float64
    finally:
        torch.set_default_dtype(torch.float32)
    np.testing.assert_array_equal(video, expected)


@pytest.mark.parametrize("method, options, name", [
    ("inr", {"lr": 1e12}, "lr"),
    ("inr-physics", {"lr": 1e12, "warm_start": 0.0, "stall_sweeps": 0}, "lr"),
    ("inr-physics", {"physics_lr": 1e3, "stall_sweeps": 0}, "physics_lr"),
    ("inr", {"lr": 0.1, "batch_size": 256}, "lr"),
    ("inr-physics", {"lr": 1.0, "batch_size": 256}, "lr"),
])
def test_a_diverging_fit_is_an_error_naming_its_rate(method, options, name):
    """Its NaN (or worse than black) video was returned as a result, and written as one; a
    finite blow-up of the sample fit (values of -9 to 9) or of inr-physics's warm start (a
    residual 38 times a black video's) came back as results too."""
    _, operator, y = setup(T=4, size=16)
    with pytest.raises(ParameterError) as info:
        reconstruct(y, operator, method, iterations=40, progress=False, **options)
    assert info.value.name == name and "diverge" in str(info.value)


def test_a_low_rate_needs_no_final_rate_and_big_integers_are_refused_by_name():
    """lr = 1e-5 failed on lr_final, which was not set; seed = 2**64 and threads = 10**12 overflowed torch."""
    from reconstruct.registry import check_options

    _, operator, y = setup(T=4, size=16)
    assert check_options("inr", {"lr": 1e-5}) == {"lr": 1e-5}
    assert np.isfinite(reconstruct(y, operator, "inr", lr=1e-5, iterations=2, progress=False).video).all()
    for options, name in (({"seed": 2**64}, "seed"), ({"threads": 10**12}, "threads")):
        with pytest.raises(ParameterError, match=name):
            check_options("inr", options)


def test_masks_the_interpolating_steps_cannot_use_are_refused_by_option_before_training():
    """One open row: inr trained, then its residual step failed, advising nni; an operator that
    sees nothing failed inr-paper on its learning rate."""
    from physics import StreakOperator

    _, operator, y = setup(T=4, size=16)
    row = np.zeros(operator.mask.shape, np.float32)
    row[3] = 1
    line = StreakOperator(row, 4)
    video = np.full(line.video_shape, 0.5, np.float32)
    for options, name in (({"motion": False}, "residual"), ({"residual": False}, "motion")):
        with pytest.raises(ParameterError, match=rf"^{name}=True .*on one line") as info:
            reconstruct(line.forward(video), line, "inr", **options)
        assert info.value.name == name
    assert reconstruct(line.forward(video), line, "inr", iterations=5, motion=False, residual=False).video.shape
    blind = StreakOperator(operator.mask, 4, pixel_weight=np.zeros(operator.measurement_shape, np.float32))
    with pytest.raises(ParameterError, match="^operator=.*nothing to fit"):
        reconstruct(y, blind, "inr-paper", iterations=5)


def test_a_short_fit_of_a_black_scene_is_a_result_not_a_divergence():
    """Its residual above a black video's (a fit of 1-2 steps, a measurement of zeros) was refused as diverged."""
    from physics import NoiseConfig, add_noise

    _, operator, y = setup(T=8, size=24)
    black = operator.forward(np.zeros(operator.video_shape, np.float32))
    for measurement in (black, add_noise(black, NoiseConfig(sigma=0.01), np.random.default_rng(0))):
        for iterations in (1, 2):
            video = reconstruct(measurement, operator, "inr-physics", iterations=iterations, progress=False).video
            assert np.isfinite(video).all()
