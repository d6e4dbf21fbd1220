import numpy as np
import pytest
from recon_cases import setup

from reconstruct import reconstruct
from reconstruct.gaptv import initial_estimate
from reconstruct.tv import tv_norm


@pytest.mark.parametrize("kind", ["spca", "random"])
@pytest.mark.parametrize("space_time", [False, True])
def test_decreases_residual_and_tv(kind, space_time):
    """From the raw expansion, GAP-TV lowers both the data residual and the TV of the estimate."""
    video, operator, y = setup(kind, T=8, size=32)
    start = initial_estimate(y, operator, "expand")
    out = reconstruct(
        y, operator, "gaptv", init="expand", iterations=30, tv_weight=0.02, space_time=space_time, progress=False
    )
    history = out.info["residual_history"]
    assert len(history) == out.info["iterations"] == 30
    assert history[-1] < 0.5 * history[0]
    assert tv_norm(out.video, space_time=space_time) < tv_norm(start, space_time=space_time)
    assert np.abs(out.video - video).mean() < np.abs(start - video).mean()


def test_plain_and_accelerated_both_converge():
    _, operator, y = setup("random", T=8, size=32)
    for accelerate in (False, True):
        info = reconstruct(
            y, operator, "gaptv", init="expand", iterations=20, accelerate=accelerate, progress=False
        ).info
        assert info["final_loss"] < info["residual_history"][0]


def test_time_budget_stops_early():
    _, operator, y = setup("spca", T=8, size=32)
    info = reconstruct(y, operator, "gaptv", iterations=10**6, time_budget_s=0.3, progress=False).info
    assert 0 < info["iterations"] < 10**6
