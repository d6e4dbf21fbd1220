"""Held-out validation and the auto method."""

import numpy as np
import pytest
from operator_cases import BlurredStreak
from recon_cases import setup

from physics import ParameterError
from reconstruct import check_options, reconstruct
from reconstruct.holdout import holdout_error, split


def test_the_split_is_seeded_and_holds_out_scene_pixels_in_every_frame():
    _, operator, y = setup("spca", T=4, size=24)
    keep, scored = split(operator, 0.2, seed=1)
    lit = np.asarray(operator.row_sums_AAt()) > 0
    assert 0.12 < scored[lit].mean() < 0.28 and keep[~lit].all() and not (keep & scored).any()
    np.testing.assert_array_equal(keep, split(operator, 0.2, seed=1)[0])
    assert not np.array_equal(keep, split(operator, 0.2, seed=2)[0])
    # No frame's sample of a held-out scene pixel is left to the method (eq. 1: one sample per pixel).
    training = operator.subset(keep).expand(y * keep).known
    held_scene = operator.known().any(axis=0) & ~training.any(axis=0)
    assert held_scene.any()
    assert np.array_equal(operator.forward(np.broadcast_to(held_scene, training.shape).astype(np.float32)) > 0, scored)
    with pytest.raises(ParameterError, match="holdout"):
        split(operator, 0.9, seed=0)


def test_held_out_pixels_are_unseen_and_predicted():
    """An SPCA pixel holds one sample: the held-out error of interpolation is its error at unseen samples."""
    video, operator, y = setup("spca", T=4, size=24)
    nni = holdout_error(y, operator, "nni", fraction=0.2, seed=0)
    cubic = holdout_error(y, operator, "cubic", fraction=0.2, seed=0)
    assert nni["holdout_pixels"] > 0 and 0 < cubic["holdout_rmse"] < nni["holdout_rmse"]
    # the true errors rank the same way
    true = {m: np.abs(reconstruct(y, operator, m).video - video).mean() for m in ("nni", "cubic")}
    assert true["cubic"] < true["nni"]
    # nothing leaks: the held-out values do not change the training reconstruction
    keep, _ = split(operator, 0.2, seed=0)
    tampered = np.where(keep, y, 123.0).astype(np.float32)
    assert holdout_error(tampered, operator, "cubic", fraction=0.2, seed=0)["holdout_rmse"] > 10


def test_a_blurred_operator_is_validated_through_its_generic_subset():
    video, streak, _ = setup("spca", T=4, size=16)
    operator = BlurredStreak(streak)
    y = operator.forward(video)
    score = holdout_error(y, operator, "gaptv", fraction=0.15, seed=0, progress=False)
    assert np.isfinite(score["holdout_rmse"]) and score["holdout_rmse"] < 0.2


def test_auto_chooses_the_smallest_held_out_error_and_refits_it():
    video, operator, y = setup("spca", T=4, size=24)
    out = reconstruct(y, operator, "auto", candidates=["nni", "cubic", {"method": "gaptv", "options": {"tol": 0}}],
                      blend=False)
    scores = {s["method"]: s["holdout_rmse"] for s in out.info["holdout"]}
    assert out.info["choice"]["method"] == min(scores, key=scores.get)
    refit = reconstruct(y, operator, out.info["choice"]["method"], **out.info["choice"]["options"])
    np.testing.assert_array_equal(out.video, refit.video)


def test_auto_refuses_a_seed_its_candidates_cannot_take_before_scoring_any():
    """seed = 2**64 passed auto's checks; cubic and gaptv were scored before inr refused it."""
    with pytest.raises(ParameterError, match=r"^options.seed=18446744073709551616"):
        check_options("auto", {"seed": 2**64})


def test_a_candidate_that_diverges_loses_and_auto_goes_on():
    """Its divergence error stopped the whole selection."""
    from reconstruct.registry import DivergedError

    _, operator, y = setup("spca", T=4, size=16)
    wild = {"method": "inr", "options": {"lr": 1e12, "iterations": 20}}
    out = reconstruct(y, operator, "auto", candidates=["cubic", wild])
    assert out.info["choice"]["method"] == "cubic"
    lost = out.info["holdout"][1]
    assert lost["holdout_rmse"] == np.inf and "lr=1000000000000.0" in lost["error"]
    with pytest.raises(DivergedError, match="lr="):  # none left to choose
        reconstruct(y, operator, "auto", candidates=[wild])


def test_auto_scores_candidates_in_order_until_its_time_budget_is_spent():
    _, operator, y = setup("spca", T=4, size=24)
    pool = ["nni", "cubic", "gaptv"]
    full = reconstruct(y, operator, "auto", candidates=pool, time_budget_s=float("inf"))
    assert [s["method"] for s in full.info["holdout"]] == pool and full.info["skipped"] == []
    short = reconstruct(y, operator, "auto", candidates=pool, time_budget_s=1e-9)
    assert [s["method"] for s in short.info["holdout"]] == ["nni"]
    assert [s["method"] for s in short.info["skipped"]] == ["cubic", "gaptv"]
    assert short.info["choice"]["method"] == "nni"
    np.testing.assert_array_equal(short.video, reconstruct(y, operator, "nni").video)
    with pytest.raises(ParameterError, match="time_budget_s=0"):
        reconstruct(y, operator, "auto", candidates=pool, time_budget_s=0)


def test_auto_is_scored_on_held_out_pixels_apart_from_its_own():
    """holdout_error of 'auto' (a run's recon.holdout with method auto): its own split lies
    within the outer one's kept pixels, the draw's next band (it was refused as holding nothing)."""
    _, operator, y = setup("spca", T=4, size=24)
    keep, scored = split(operator, 0.1, seed=0)
    inner_keep, inner_scored = split(operator.subset(keep), 0.1, seed=0)
    assert inner_scored.any() and not (inner_scored & scored).any() and not (inner_scored & ~keep).any()
    score = holdout_error(y, operator, "auto", candidates=["nni", "cubic"], fraction=0.1, seed=0)
    assert score["holdout_pixels"] == scored.sum() and 0 < score["holdout_rmse"] < 0.5


def test_auto_names_bad_candidates():
    _, operator, y = setup("spca", T=4, size=16)
    with pytest.raises(ParameterError, match="candidates"):
        reconstruct(y, operator, "auto", candidates=[])
    with pytest.raises(ParameterError, match=r"candidates='cubic,nni'.*a list of method names"):
        reconstruct(y, operator, "auto", candidates="cubic,nni")  # what --option candidates=cubic,nni passes
    with pytest.raises(ParameterError, match=r"options.candidates\[0\]='nope'.*registered methods"):
        check_options("auto", {"candidates": ["cubic", "nope"][1:]})  # before any data, as a run checks it
    with pytest.raises(ParameterError, match=r"candidates\[0\].options.bogus"):
        reconstruct(y, operator, "auto", candidates=[{"method": "gaptv", "options": {"bogus": 1}}])


def test_the_blend_weight_is_the_least_squares_one_within_zero_and_one():
    from reconstruct.auto import _blend_weight

    rng = np.random.default_rng(0)
    a, b = rng.random(500), rng.random(500)
    w, rmse = _blend_weight(a, b, 0.3 * a + 0.7 * b)
    assert w == pytest.approx(0.3) and rmse == pytest.approx(0.0, abs=1e-12)
    # Beyond either end the weight stops at it.
    assert _blend_weight(a, b, 2 * a - b)[0] == 1.0 and _blend_weight(a, b, 2 * b - a)[0] == 0.0
    assert _blend_weight(a, a, b)[0] == 1.0


def test_a_blend_refits_both_members_and_mixes_them_by_its_weight(monkeypatch):
    import reconstruct.auto as auto_module

    video, operator, y = setup("random", T=4, size=24)
    candidates = ["linear", "cubic", "nni"]
    monkeypatch.setattr(auto_module, "BLEND_GAIN", -1.0)  # any blend of the two best is taken
    out = reconstruct(y, operator, "auto", candidates=candidates)
    choice = out.info["choice"]
    assert choice["method"] == "blend" and [m["method"] for m in choice["members"]] == ["linear", "cubic"]
    weights = [m["weight"] for m in choice["members"]]
    assert sum(weights) == pytest.approx(1.0) and all(0 <= w <= 1 for w in weights)
    expected = sum(np.float32(w) * reconstruct(y, operator, m["method"]).video for w, m in
                   zip(weights, choice["members"], strict=True))
    # The fitted weight can only lower the best member's held-out error (to float32 rounding).
    assert out.info["holdout_rmse"] <= min(s["holdout_rmse"] for s in out.info["holdout"]) * (1 + 1e-6)
    np.testing.assert_allclose(out.video, expected, rtol=1e-6, atol=1e-7)
    # Without blending (or where the blend gains less than BLEND_GAIN) the best one alone.
    single = reconstruct(y, operator, "auto", candidates=candidates, blend=False)
    assert single.info["choice"] == {"method": "linear", "options": {}}


def test_auto_inside_a_held_out_run_through_a_blur_finds_pixels_to_score():
    """Through a blur the outer split's scene pixels stay visible to auto's own split, which took
    them and had no measurement pixel left to score: a bench run with recon.holdout failed so."""
    import dataclasses

    from operator_cases import MISMATCH, _sensor_grid

    from optics_sim.coded_aperture import MaskConfig, make_mask
    from scenes import load_scene

    T = 8
    operator = _sensor_grid(make_mask(MaskConfig("spca", T), (32, 32)).mask, T,
                            dataclasses.replace(MISMATCH, psf_sigma_px=2.0), (48, 60))
    y = np.asarray(operator.forward(load_scene("spinner", size=32, frames=T)))
    held = holdout_error(y, operator, "auto", fraction=0.1, seed=0, candidates=["cubic", "nni"])
    assert held["holdout_pixels"] > 0 and 0 < held["holdout_rmse"] < 0.2
