"""GAP-TV: the measurement's projection step and a total-variation prior, as a convergent method.

The estimate minimises the convex objective

    F(x) = 1/2 |y - A x|^2_{D^-1}  +  anchor_weight / 2 |x - c|^2  +  tv_weight TV(x)

with ``D = A A^T 1`` (:meth:`physics.ForwardOperator.row_sums_AAt`: the diagonal of
``A A^T`` for eq. 1, a majorising diagonal for blurred or resampled models, so the data
term's gradient ``A^T D^-1 (A x - y)`` is 1-Lipschitz), TV the isotropic total variation
(2-D per frame or space-time, :mod:`reconstruct.tv`) and ``c`` an interpolation of the
expanded samples (cubic by default; ``anchor_weight = 0`` leaves TV alone). Its unique
minimiser does not depend on the start. The solver is FISTA (Beck & Teboulle, 2009) kept
monotone: a gradient step, which for ``anchor_weight = 0`` and step 1 is GAP's projection
``x + A^T D^-1 (y - A x)``, the TV denoiser as proximal step (Chambolle's iteration, its
dual variable carried from step to step so that a few iterations per step suffice), and
momentum, restarted whenever a step would raise ``F`` (that step is rejected). It stops
when two iterations in a row lower ``F`` by less than ``tol`` (relative) or after
``iterations``. TV alone converges to a poor video here (about 27 dB on drop40 at T = 16
against 33 for cubic interpolation, measured; docs/reconstruction.md): the
interpolation's smoothness between the samples is the prior the anchor keeps.

``solver = 'gap'`` runs the published accelerated GAP-TV instead (Yuan, 2016; the
PnP-SCI code): ``y1 += y - A x``, ``x = TV(x + A^T D^-1 (y1 - A x))`` from ``init`` for a
fixed number of iterations. It does not converge (from the expansion 50 iterations gave
4.1 dB on drop40 at T = 16) and its results depend on the start and on early stopping.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from physics._validate import ParameterError, check_choice, check_int, check_positive, check_range, keyword_options

from .interpolation import nearest_fill, scattered_interpolation
from .motion import motion_compensated_interpolation
from .progress import Iterations
from .registry import Reconstruction
from .tv import denoise_tv, tv_dual, tv_norm

INITS = ("expand", "nni", "linear", "cubic", "motion")
SOLVERS = ("fista", "gap")


def initial_estimate(y: np.ndarray, operator, init: str) -> np.ndarray:
    """A video (T, H, W) from the samples: the expansion (eq. 6) or one of its interpolations
    (:func:`estimate_from_samples` of ``operator.expand(y)``).

    The expansion without its frame-to-frame prior (:meth:`physics.ForwardOperator.expand`'s
    ``temporal``), also for the interpolations that ask for it when they are the method:
    F's minimiser keeps its anchor along the directions the measurement leaves open, which
    are those frame-to-frame changes, and an anchor smoothed across frames cost GAP-TV
    0.12 dB (median Gaussian) and 0.20 dB (measured kernels) in the mean of eight unseen
    bench scenes at T = 16, and 0.5-0.7 dB on the rotating fan at T = 31
    (docs/benchmarks.md).
    """
    check_choice("init", init, INITS)
    return estimate_from_samples(operator.expand(y), init)


def estimate_from_samples(samples, init: str) -> np.ndarray:
    """The video (T, H, W) that ``init`` (one of :data:`INITS`) makes of expanded ``samples``."""
    check_choice("init", init, INITS)
    if init == "expand":
        return samples.values.astype(np.float32)
    if init == "nni":
        return nearest_fill(samples)
    if init == "motion":
        return motion_compensated_interpolation(samples)[0]
    return scattered_interpolation(samples, init)


MAX_TV_ITERATIONS = 1000
"""The most Chambolle steps per TV denoise (5 by default; 1e12 ran on for hours)."""


def gaptv(
    y,
    operator,
    *,
    iterations: int = 50,
    tol: float = 1e-4,
    time_budget_s: float | None = None,
    tv_weight: float = 0.01,
    anchor_weight: float = 0.1,
    anchor: str = "cubic",
    init: str | None = None,
    tv_iterations: int = 5,
    space_time: bool = True,
    temporal_weight: float = 1.0,
    solver: str = "fista",
    accelerate: bool = True,
    step: float = 1.0,
    progress: bool | None = None,
) -> Reconstruction:
    """Reconstruct with GAP-TV (module docstring).

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator : physics.ForwardOperator
        Forward model (non-negative entries).
    iterations : int
        Most iterations (``'fista'``: it usually stops on ``tol`` first; ``'gap'``: exactly these).
    tol : float
        ``'fista'`` stops once two accepted steps in a row (refused ones between them not
        counted) lower ``F`` by less than ``tol`` times ``F``, or :data:`MAX_REJECTED` steps
        in a row are refused, >= 0; 0: run ``iterations``.
    time_budget_s : float or None
        Stop after this many seconds of iterating (> 0); None: no wall-clock budget, so
        the result does not depend on the machine's load.
    tv_weight : float
        Weight of TV in ``F`` (video values in [0, 1]).
    anchor_weight : float
        Weight of the distance to the anchor video in ``F`` (>= 0; ``'fista'`` only).
    anchor : {'cubic', 'expand', 'nni', 'linear', 'motion'}
        The anchor ``c`` (:func:`initial_estimate`).
    init : str or None
        Start (same choices); None: the anchor (``'fista'``) or ``'cubic'`` (``'gap'``).
    tv_iterations : int
        Chambolle iterations of each TV proximal step.
    space_time : bool
        3-D TV (with the difference between frames) instead of 2-D TV per frame.
    temporal_weight : float
        Weight of the temporal difference in the space-time TV.
    solver : {'fista', 'gap'}
        Monotone FISTA on ``F`` (the default), or the published accelerated GAP.
    accelerate : bool
        ``'gap'`` only: residual fed back into the target.
    step : float
        ``'gap'`` only: relaxation of the projection, in (0, 2).
    progress : bool or None
        tqdm bar; ``None``: when stderr is a terminal.

    Returns
    -------
    Reconstruction
        ``video`` (T, H, W); ``info``: ``final_loss`` (relative data residual
        ``||y - A x|| / ||y||`` of the returned video), ``residual_history`` and, for
        ``'fista'``, ``objective_history`` (``F`` after each iteration, non-increasing),
        ``iterations``, ``stopped_by`` (``'tolerance'``, ``'iterations'`` or
        ``'time_budget'``), ``init_seconds`` (anchor and start), ``train_seconds``,
        ``inference_seconds`` (0: the estimate is the video), ``seconds``.
    """
    start = time.perf_counter()
    y = operator.check_measurement(y)
    tv_weight = check_positive("tv_weight", tv_weight)
    anchor_weight = check_positive("anchor_weight", anchor_weight, allow_zero=True)
    tol = check_positive("tol", tol, allow_zero=True)
    solver = check_choice("solver", solver, SOLVERS)
    # the other solver's options were ignored without a word
    defaults = keyword_options(gaptv)
    given = {"anchor_weight": anchor_weight, "anchor": anchor, "accelerate": accelerate, "step": step}
    for name in (("anchor_weight", "anchor") if solver == "gap" else ("accelerate", "step")):
        if given[name] != defaults[name]:
            other = "fista" if solver == "gap" else "gap"
            raise ParameterError(name, given[name], f"its default {defaults[name]!r} with solver = {solver!r}: "
                                 f"only solver = {other!r} uses it")
    step = check_range("step", step)
    if not 0.0 < step < 2.0:
        raise ParameterError("step", step, "a relaxation in (0, 2)")
    loop = Iterations(iterations, time_budget_s, progress=progress, desc="gaptv")
    check_choice("anchor", anchor, INITS)
    init = (anchor if solver == "fista" else "cubic") if init is None else check_choice("init", init, INITS)
    tv = {"n_iter": check_int("tv_iterations", tv_iterations, low=1, high=MAX_TV_ITERATIONS), "space_time": space_time,
          "temporal_weight": check_positive("temporal_weight", temporal_weight)}
    centre, samples = None, operator.expand(y)  # one expansion for the anchor and the start
    if solver == "fista" and anchor_weight > 0:
        centre = torch.from_numpy(np.ascontiguousarray(estimate_from_samples(samples, anchor)))
    x = centre.clone() if centre is not None and init == anchor else torch.from_numpy(
        np.ascontiguousarray(estimate_from_samples(samples, init)))
    init_seconds = time.perf_counter() - start
    target = torch.from_numpy(y)
    diag = operator.row_sums_AAt(target)
    inverse = torch.where(diag > 0, 1.0 / diag.clamp_min(1e-12), torch.zeros_like(diag))
    norm_y = float(torch.linalg.vector_norm(target)) or 1.0
    with torch.no_grad():
        if solver == "fista":
            x, residuals, objectives, stopped = _fista(x, operator, target, inverse, centre, anchor_weight,
                                                       tv_weight, tv, tol, loop)
        else:
            x, residuals, stopped = _gap(x, operator, target, inverse, tv_weight, tv, accelerate, step, loop)
            objectives = None
    info = {
        "final_loss": residuals[-1] / norm_y if residuals else float("nan"),
        "residual_history": [r / norm_y for r in residuals],
        "iterations": loop.count,
        "stopped_by": stopped,
        "train_seconds": loop.seconds,
        "init_seconds": init_seconds,
        "inference_seconds": 0.0,
        "seconds": time.perf_counter() - start,
    }
    if objectives is not None:
        info["objective_history"] = objectives
    return Reconstruction(x.numpy().astype(np.float32), info)


#: Steps in a row that F refuses before the fit counts as converged (:func:`_fista`).
MAX_REJECTED = 4


def _fista(x, operator, target, inverse, centre, anchor_weight, tv_weight, tv, tol, loop):
    """Monotone FISTA on F; returns the minimiser found, the residual norms, F after each iteration, the stop."""
    lipschitz = 1.0 + anchor_weight

    def objective(v, Av, tv_of_v):
        r = target - Av
        value = 0.5 * float((r * r * inverse).sum()) + tv_weight * tv_of_v
        if centre is not None:
            value += 0.5 * anchor_weight * float(torch.sub(v, centre, out=difference).pow_(2).sum())
        return value, float(torch.linalg.vector_norm(r))

    # In-place arithmetic on two scratch videos: a fresh (T, H, W) tensor per operation
    # cost a page fault per 4 KiB, a fifth of a 714 x 574 x 31 fit.
    difference, step = (None if centre is None else torch.empty_like(x)), torch.empty_like(x)
    Ax = operator.forward(x)
    best, _ = objective(x, Ax, tv_norm(x, space_time=tv["space_time"], temporal_weight=tv["temporal_weight"]))
    t, v, Av = 1.0, x, Ax
    dual = tv_dual(x, space_time=tv["space_time"])
    residuals, objectives, converged, small, rejected = [], [], False, 0, 0
    for _ in loop:
        gradient = operator.adjoint((Av - target) * inverse)
        if centre is None:
            torch.div(gradient, lipschitz, out=step)
        else:
            torch.sub(v, centre, out=step).mul_(anchor_weight).add_(gradient).div_(lipschitz)
        # with a dual, the denoise returns a new tensor: step is free again
        z, tv_of_z = denoise_tv(torch.sub(v, step, out=step), tv_weight / lipschitz, dual=dual, return_tv=True, **tv)
        Az = operator.forward(z)
        value, residual = objective(z, Az, tv_of_z)
        previous = best
        if value <= best:
            t_next = 0.5 * (1.0 + (1.0 + 4.0 * t * t) ** 0.5)
            v = torch.sub(z, x).mul_((t - 1.0) / t_next).add_(z)
            Av = Az + ((t - 1.0) / t_next) * (Az - Ax)
            x, Ax, t, best = z, Az, t_next, value
            small, rejected = (small + 1 if previous - best < tol * abs(previous) else 0), 0
        else:  # monotone: keep x and restart the momentum from it (O'Donoghue & Candes, 2015)
            t, v, Av = 1.0, x, Ax
            residual = float(torch.linalg.vector_norm(target - Ax))
            rejected += 1
        residuals.append(residual)
        objectives.append(best)
        loop.report(best)
        # Converged to the accuracy of the TV step: two accepted steps in a row that lower F by
        # less than tol, or MAX_REJECTED steps in a row that do not lower it (the TV step's warm
        # dual sharpens from one to the next). Rejected steps counted as no progress stopped a
        # fit at F = 5.55 that went on to 4.88.
        if tol > 0 and (small == 2 or rejected == MAX_REJECTED):
            converged = True
            break
    return x, residuals, objectives, "tolerance" if converged else loop.stopped_by


def _gap(x, operator, target, inverse, tv_weight, tv, accelerate, step, loop):
    """The published accelerated GAP-TV; returns the last estimate, the residual norms, the stop."""
    y1 = torch.zeros_like(target)
    residuals = []
    residual = target - operator.forward(x)
    for _ in loop:
        if accelerate:
            y1 = y1 + residual
            residual = y1 - (target - residual)
        x = x + step * operator.adjoint(residual * inverse)
        x = denoise_tv(x, tv_weight, **tv)
        residual = target - operator.forward(x)  # also the next iteration's
        residuals.append(float(torch.linalg.vector_norm(residual)))
        loop.report(residuals[-1])
    return x, residuals, loop.stopped_by
