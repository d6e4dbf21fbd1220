"""The operator-based solvers use only the public interface: a blurred model works too."""

import numpy as np
import pytest
from operator_cases import BlurredStreak, NumpyBlurredStreak
from recon_cases import setup

from reconstruct import reconstruct


def test_gaptv_on_a_blurred_operator():
    video, streak, _ = setup("random", T=4, size=16)
    operator = BlurredStreak(streak)
    y = operator.forward(video)
    out = reconstruct(y, operator, "gaptv", init="expand", iterations=30, tol=0, progress=False)
    # it fits the noise-free measurement (the expansion it starts from: 1.9 %; damped as for
    # the old noise estimate over the whole frame, 7.3 %)
    assert out.info["final_loss"] < 0.05
    assert np.all(np.diff(out.info["objective_history"]) <= 0)


def test_physics_inr_on_a_blurred_operator():
    video, streak, _ = setup("random", T=4, size=16)
    operator = BlurredStreak(streak)
    y = operator.forward(video)
    options = dict(time_budget_s=None, iterations=400, lr=1e-3, lr_final=1e-5, bf16=False, seed=0, threads=1,
                   progress=False)
    out = reconstruct(y, operator, "inr-physics", **options)
    # A A^T is not diagonal here, so the GAP steps converge more slowly than for eq. 1,
    # but the fit explains the measurement far better than the sample fit alone.
    samples_only = reconstruct(y, operator, "inr-physics", warm_start=0.99, **options)
    residual = np.linalg.norm(operator.forward(samples_only.video) - y) / np.linalg.norm(y)
    assert out.info["relative_residual"] < 3e-3
    assert out.info["relative_residual"] < 0.25 * residual
    assert np.isfinite(out.video).all()


def test_physics_inr_stops_where_the_residual_stalls():
    """On a noisy measurement the fit's residual reaches the noise and stalls, and the
    stall rule stops it there; on an exact one it keeps falling and the fit goes on."""
    video, streak, _ = setup("random", T=4, size=16)
    operator = BlurredStreak(streak)
    clean = operator.forward(video)
    noisy = clean + 0.05 * np.abs(clean).mean() * np.random.default_rng(1).standard_normal(clean.shape)
    options = dict(time_budget_s=None, iterations=400, lr=1e-3, lr_final=1e-5, bf16=False, seed=0, threads=1,
                   progress=False, stall_sweeps=3)
    stopped = reconstruct(noisy.astype(np.float32), operator, "inr-physics", **options)
    assert stopped.info["stopped_by"] == "residual"
    assert stopped.info["iterations"] < 400
    full = reconstruct(noisy.astype(np.float32), operator, "inr-physics", **{**options, "stall_sweeps": 0})
    assert full.info["stopped_by"] == "iterations"
    # Stopped, it explains the measurement about as well: the rest was fitting the noise.
    assert stopped.info["relative_residual"] < 1.1 * full.info["relative_residual"]
    exact = reconstruct(clean, operator, "inr-physics", **options)
    assert exact.info["iterations"] > stopped.info["iterations"]


def test_an_operator_written_for_numpy_only_serves_the_torch_methods():
    """GAP-TV and ``inr-physics`` work on torch tensors; a numpy-only operator (``backends``)
    reaches them through numpy and gives what the same model written for both gives."""
    video, streak, _ = setup("random", T=4, size=16)
    both, numpy_only = BlurredStreak(streak), NumpyBlurredStreak(streak)
    y = both.forward(video)
    # (the two blurs round differently in float32, which 60 training steps carry to 0.3 %)
    runs = {"gaptv": (dict(init="expand", iterations=20, tol=0, progress=False), 1e-4),
            "inr-physics": (dict(time_budget_s=None, iterations=60, bf16=False, seed=0, threads=1, progress=False),
                            3e-3)}
    for method, (options, tolerance) in runs.items():
        expected = reconstruct(y, both, method, **options).video
        got = reconstruct(y, numpy_only, method, **options).video
        np.testing.assert_allclose(got, expected, atol=tolerance * float(np.abs(expected).max()), err_msg=method)


def test_an_operator_returning_the_wrong_array_type_is_named():
    class Careless(BlurredStreak):
        def _forward(self, x):
            return np.asarray(super()._forward(np.asarray(x)))

    operator = Careless(setup("random", T=4, size=16)[1])
    import torch

    with pytest.raises(TypeError, match=r"Careless\._forward returned a ndarray for a Tensor.*backends"):
        operator.forward(torch.zeros(operator.video_shape))


def test_a_fit_leaves_the_callers_random_state_alone():
    """The fit seeds torch's global generator for its weights; a caller's own training was reseeded by it."""
    import torch

    video, streak, _ = setup("random", T=4, size=16)
    y = streak.forward(video)
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    reconstruct(y, streak, "inr", iterations=5, time_budget_s=None, bf16=False, threads=1, progress=False)
    assert torch.equal(torch.rand(3), expected)
