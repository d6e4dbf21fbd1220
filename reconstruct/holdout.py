"""Held-out validation: how well a method predicts measurement pixels it did not see.

A seeded fraction of the *scene's* pixels is held out: every measurement pixel that
takes :data:`SCORED_SHARE` or more of its light from them, in any frame, is scored, and
every pixel that takes more than :data:`TRACE_SHARE` is withheld from the method too.
The method reconstructs the video from the others through ``operator.subset(keep)``
(:meth:`physics.ForwardOperator.subset`), and its error is measured on the scored
pixels as ``|A x - y|`` there. With an SPCA on the ideal model the scored pixels are
exactly the samples of the held-out scene pixels, all frames of them, so this is the
error of predicting scene pixels the mask never showed: an estimate of the
reconstruction error that needs no ground truth. Through a blurred operator (the
calibrated sensor-grid model) a pixel mixes several scene pixels, so the shares are a
compromise: on a 48 x 48 bench shot 11 % of the lit pixels are scored, 79 % kept.
(Holding out measurement pixels one by one instead leaves the other frames' samples of
the same scene pixel in the training set, which favours the methods that carry samples
across frames: on a still scene their error there is near zero whatever their true
error.)
"""

from __future__ import annotations

import time

import numpy as np

from physics import Samples
from physics._validate import ParameterError, check_int, check_range

from .registry import reconstruct

SCORED_SHARE = 0.3
"""A measurement pixel is scored when at least this share of its light comes from held-out scene pixels."""
TRACE_SHARE = 0.2
"""A measurement pixel is withheld from the method when more than this share of its light comes from them."""


def held_out_pixels(shape: tuple[int, int], fraction: float, seed: int, salt: int, start: float = 0.0) -> np.ndarray:
    """A seeded share ``fraction`` of the (rows, cols) pixels, a bool array of ``shape``.

    ``salt`` keeps apart the draws of different uses with one ``seed`` (this module's
    measurement split, the motion check, the INR's residual weight); ``start`` takes the
    draw's next band (``start`` to ``start + fraction`` of its uniform values), disjoint
    from the first.
    """
    draw = np.random.default_rng([seed, salt]).random(shape)
    return (draw >= start) & (draw < start + fraction)


def without_pixels(samples: Samples, pixels: np.ndarray) -> Samples:
    """``samples`` less every frame's sample at ``pixels`` ((rows, cols) bool)."""
    known = samples.known & ~pixels
    return Samples(np.where(known, samples.values, 0.0).astype(np.float32), known)


def split(operator, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The measurement pixels to keep and those to score, two (rows, cols) bool arrays (module docstring).

    ``fraction`` is the share of the scene's (rows, cols) pixels held out, in every frame.
    Where the operator sees under half its share of the draw's pixels (a split within a split:
    ``'auto'`` scored by :func:`holdout_error`, which holds out its own), the draw's next
    band is held out instead, so the inner split is disjoint from the outer one.
    """
    if not 0 < check_range("holdout", fraction) <= 0.5:
        raise ParameterError("holdout", fraction, "must be in (0, 0.5]")
    seed = check_int("seed", seed, low=0)
    T, H, W = operator.video_shape
    reach = operator.known().astype(np.float32)
    visible = reach.any(axis=0)
    total = np.asarray(operator.forward(reach))
    for start in np.arange(0.0, 1.0 - fraction / 2, fraction):
        held_out = held_out_pixels((H, W), fraction, seed, 7_919, start)
        if (held_out & visible).sum() < 0.5 * held_out.sum() * visible.mean():  # under half its share
            continue
        share = np.asarray(operator.forward(reach * held_out)) / np.where(total > 0, total, 1.0)
        scored = (total > 0) & (share >= SCORED_SHARE)
        # Through a blur the outer split's pixels stay visible to the inner one, whose measurement
        # pixels it withheld: nothing to score there (auto inside a held-out run failed so).
        if scored.any():
            return ~(share > TRACE_SHARE), scored
    raise ParameterError("holdout", fraction, "a fraction that holds out at least one lit pixel")


def holdout_error(y, operator, method: str, *, fraction: float = 0.1, seed: int = 0, **options) -> dict:
    """Reconstruct from all but a held-out fraction of the pixels and measure the error on that fraction.

    Parameters
    ----------
    y : (rows, cols) array
        Measurement.
    operator : physics.ForwardOperator
    method : str
        A registered method; ``options`` are its options.
    fraction : float
        Share of the scene's pixels held out, in (0, 0.5].
    seed : int
        Seed of the choice of pixels.

    Returns
    -------
    dict
        ``holdout_rmse`` (root mean square of ``A x - y`` on the held-out pixels, in
        measurement units), ``holdout_pixels``, ``seconds``.
    """
    start = time.perf_counter()
    y = operator.check_measurement(y)
    score = score_split(y, operator, method, split(operator, fraction, seed), **options)
    del score["prediction"]
    return {**score, "seconds": time.perf_counter() - start}


def score_split(y, operator, method: str, pixels: tuple[np.ndarray, np.ndarray], **options) -> dict:
    """Reconstruct from the kept pixels of ``pixels`` (:func:`split`'s pair) and score on its scored ones.

    Returns
    -------
    dict
        As :func:`holdout_error`, and ``prediction``: ``A x`` on the scored pixels, in the
        order of ``y[pixels[1]]``.
    """
    start = time.perf_counter()
    keep, held = pixels
    result = reconstruct(y * keep, operator.subset(keep), method, **options)
    predicted = np.asarray(operator.forward(result.video.astype(np.float32)))
    return {"holdout_rmse": float(np.sqrt(np.mean((predicted[held] - y[held]) ** 2))),
            "holdout_pixels": int(held.sum()), "seconds": time.perf_counter() - start,
            "prediction": predicted[held]}
