"""GAP-TV: generalised alternating projection with a total-variation prior (Yuan, 2016).

Each iteration projects the estimate onto the measurement with the row sums of
``A A^T`` (:meth:`physics.ForwardOperator.row_sums_AAt`: its diagonal, the exact
projection, for the shear operator of eq. 1; a majorising diagonal, so a convergent
step, for blurred or resampled models), then
denoises it with TV (:func:`reconstruct.tv.denoise_tv`, 2-D per frame or space-time),
for all frames at once. The accelerated variant adds the measurement residual back
into the target (``y1 += y - A x``). Works for any operator that offers ``forward``
and ``adjoint`` on torch tensors (non-negative operators).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from physics._validate import check_choice, check_positive

from .interpolation import nni, scattered_interpolation
from .motion import motion_compensated_interpolation
from .progress import Iterations
from .registry import Reconstruction
from .tv import denoise_tv

INITS = ("expand", "nni", "linear", "cubic", "motion")


def initial_estimate(y: np.ndarray, operator, init: str) -> np.ndarray:
    """Starting video (T, H, W): the expansion (eq. 6) or one of the interpolations of it."""
    check_choice("init", init, INITS)
    if init == "nni":
        return nni(y, operator).video
    samples = operator.expand(y)
    if init == "expand":
        return samples.values.astype(np.float32)
    if init == "motion":
        return motion_compensated_interpolation(samples)[0]
    return scattered_interpolation(samples, init)


def gaptv(
    y,
    operator,
    *,
    iterations: int = 8,
    time_budget_s: float | None = None,
    tv_weight: float = 0.01,
    tv_iterations: int = 5,
    space_time: bool = True,
    temporal_weight: float = 1.0,
    accelerate: bool = True,
    step: float = 1.0,
    init: str = "cubic",
    progress: bool | None = None,
) -> Reconstruction:
    """Reconstruct with GAP-TV.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model (``forward``/``adjoint`` on torch tensors, ``expand``).
    iterations : int
        Maximum number of GAP iterations.
    time_budget_s : float or None
        Stop after this many seconds of iterating (> 0).
    tv_weight : float
        TV weight of the denoising step (video values in [0, 1]).
    tv_iterations : int
        Chambolle iterations per denoising step.
    space_time : bool
        3-D TV (with the difference between frames) instead of 2-D TV per frame.
    temporal_weight : float
        Weight of the temporal difference in the space-time TV.
    accelerate : bool
        Accelerated GAP (residual fed back into the target).
    step : float
        Relaxation of the projection step, in (0, 2).
    init : {'expand', 'nni', 'linear', 'cubic', 'motion'}
        Starting estimate ('motion': :func:`reconstruct.motion.motion_compensated_interpolation`).
    progress : bool or None
        tqdm bar; ``None``: when stderr is a terminal.

    Returns
    -------
    Reconstruction
        ``video`` (T, H, W); ``info``: ``final_loss`` (relative data residual
        ``||y - A x|| / ||y||`` of the returned estimate), ``residual_history`` (after each iteration),
        ``iterations``, ``train_seconds``, ``init_seconds``, ``inference_seconds`` (0: the
        estimate is the video), ``seconds``.
    """
    start = time.perf_counter()
    y = operator.check_measurement(y)
    tv_weight = check_positive("tv_weight", tv_weight)
    step = check_positive("step", step)
    loop = Iterations(iterations, time_budget_s, progress=progress, desc="gaptv")
    x = torch.from_numpy(np.ascontiguousarray(initial_estimate(y, operator, init)))
    init_seconds = time.perf_counter() - start
    target = torch.from_numpy(y)
    diag = operator.row_sums_AAt(target)
    inverse = torch.where(diag > 0, 1.0 / diag.clamp_min(1e-12), torch.zeros_like(diag))
    y1 = torch.zeros_like(target)
    norm_y = float(torch.linalg.vector_norm(target)) or 1.0
    history = []
    with torch.no_grad():
        residual = target - operator.forward(x)
        for _ in loop:
            if accelerate:
                y1 = y1 + residual
                residual = y1 - (target - residual)
            x = x + step * operator.adjoint(residual * inverse)
            x = denoise_tv(x, tv_weight, n_iter=tv_iterations, space_time=space_time, temporal_weight=temporal_weight)
            residual = target - operator.forward(x)  # also the next iteration's
            history.append(float(torch.linalg.vector_norm(residual)) / norm_y)
            loop.report(history[-1])
    info = {
        "final_loss": history[-1] if history else float("nan"),
        "residual_history": history,
        "iterations": loop.count,
        "train_seconds": loop.seconds,
        "init_seconds": init_seconds,
        "inference_seconds": 0.0,
        "seconds": time.perf_counter() - start,
    }
    return Reconstruction(x.numpy().astype(np.float32), info)
