import numpy as np
import pytest
from operator_cases import BlurredStreak
from recon_cases import setup

from physics import ParameterError
from reconstruct import reconstruct
from reconstruct.gaptv import initial_estimate
from reconstruct.tv import tv_norm


@pytest.mark.parametrize("kind", ["spca", "random"])
@pytest.mark.parametrize("space_time", [False, True])
def test_the_objective_never_increases_and_the_estimate_improves(kind, space_time):
    """From the raw expansion (the worst start) F falls monotonically; residual and TV end far below it."""
    video, operator, y = setup(kind, T=8, size=32)
    start = initial_estimate(y, operator, "expand")
    out = reconstruct(y, operator, "gaptv", init="expand", iterations=60, tol=0, tv_weight=0.02,
                      space_time=space_time, progress=False)
    objective = np.array(out.info["objective_history"])
    assert len(objective) == out.info["iterations"] == 60 and out.info["stopped_by"] == "iterations"
    assert np.all(np.diff(objective) <= 0)
    assert out.info["residual_history"][-1] < 0.5 * out.info["residual_history"][0]
    assert tv_norm(out.video, space_time=space_time) < tv_norm(start, space_time=space_time)
    assert np.abs(out.video - video).mean() < np.abs(start - video).mean()


def test_the_result_does_not_depend_on_the_start():
    """A convex objective: from the expansion, NNI or the cubic anchor the minimiser is the same."""
    video, operator, y = setup("spca", T=8, size=32)
    results = [reconstruct(y, operator, "gaptv", init=init, iterations=400, tol=1e-7, progress=False).video
               for init in ("expand", "nni", "cubic")]
    for other in results[1:]:
        assert np.abs(other - results[0]).max() < 0.02


def test_it_stops_on_its_tolerance_and_more_iterations_change_nothing():
    video, operator, y = setup("spca", T=8, size=32)
    default = reconstruct(y, operator, "gaptv", progress=False)
    assert default.info["stopped_by"] == "tolerance" and default.info["iterations"] < 50
    longer = reconstruct(y, operator, "gaptv", iterations=500, progress=False)
    np.testing.assert_array_equal(longer.video, default.video)


def test_a_blurred_operator_converges_too():
    video, streak, _ = setup("spca", T=4, size=16)
    operator = BlurredStreak(streak)
    y = operator.forward(video)
    out = reconstruct(y, operator, "gaptv", init="expand", iterations=200, tol=0, progress=False)
    assert np.all(np.diff(out.info["objective_history"]) <= 0)
    assert out.info["final_loss"] < 0.05


def test_the_published_gap_solver_runs_its_fixed_iterations():
    _, operator, y = setup("random", T=8, size=32)
    for accelerate in (False, True):
        info = reconstruct(y, operator, "gaptv", solver="gap", iterations=20, accelerate=accelerate,
                           progress=False).info
        assert info["iterations"] == 20 and "objective_history" not in info
        assert info["final_loss"] < 0.2


def test_time_budget_stops_early():
    _, operator, y = setup("spca", T=8, size=32)
    info = reconstruct(y, operator, "gaptv", iterations=10**6, tol=0, time_budget_s=0.3, progress=False).info
    assert 0 < info["iterations"] < 10**6 and info["stopped_by"] == "time_budget"


@pytest.mark.parametrize("options, name", [({"solver": "gap", "anchor_weight": 0.5}, "anchor_weight"),
                                           ({"solver": "gap", "anchor": "nni"}, "anchor"),
                                           ({"accelerate": False}, "accelerate"), ({"step": 1.5}, "step")])
def test_an_option_of_the_other_solver_is_refused_by_name(options, name):
    """The published solver ignored anchor_weight, and FISTA accelerate and step, without a word."""
    from reconstruct import check_options

    with pytest.raises(ParameterError, match=rf"^options.{name}=.*only solver ="):
        check_options("gaptv", options)


def test_the_anchor_and_the_start_share_one_expansion(monkeypatch):
    """From another start than its anchor GAP-TV expanded the measurement twice (eq. 6, the costliest
    part of its start on a bench operator)."""
    video, operator, y = setup("spca", T=8, size=32)
    calls = []
    expand = operator.expand
    monkeypatch.setattr(operator, "expand", lambda *args, **kwargs: calls.append(1) or expand(*args, **kwargs))
    out = reconstruct(y, operator, "gaptv", init="expand", anchor="cubic", iterations=2, progress=False)
    assert len(calls) == 1 and out.info["iterations"] == 2
