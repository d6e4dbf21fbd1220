"""Physics-aware INR: a SIREN fitted to the measurement itself through the forward model.

Nothing is lost to the expansion: multiplexed masks (several samples per sensor pixel),
sub-pixel shears and blur are explained by the operator, whichever it is (the ideal
:class:`~physics.StreakOperator` or a calibrated :class:`~physics.SensorGridOperator`),
through the operator contract (:class:`~physics.ForwardOperator`) only.

The network and its input are those of ``'inr'`` (motion-compensated coordinates from
the expanded samples, :func:`reconstruct.inr.coordinates.motion_coordinates`). It is first
fitted to the expanded samples (a warm start, as ``'inr'``), then
to the measurement by alternating projection: once per sweep over the support (the
voxels with ``adjoint(1) > 0``), the current values ``x`` are moved by the GAP step
``x + A^T D^-1 (y - A x)`` (``D = A A^T 1``, :meth:`~physics.ForwardOperator.row_sums_AAt`), and the
network is fitted (mean squared error, minibatches) to these targets for the next
sweep; the network's smoothness across space and time is the prior that GAP-TV takes
from TV. This replaced fitting ``|A x - y|^2`` by autograd through ``forward``, which
needed the whole support in every step to stay stable through a blurred model
(minibatches with stale values for the other voxels fell from 21.9 to 12.8 dB on a
bench shot) and so made only a few dozen steps at 256 x 256; the measurements are in
``docs/reconstruction.md``.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from physics._validate import ParameterError, check_int, check_positive, check_range

from ..progress import Iterations, check_budget, torch_session
from ..registry import DivergedError, Reconstruction
from .coordinates import motion_input
from .fitting import (
    DIVERGED_GROWTH,
    Minibatches,
    check_finite_loss,
    check_training,
    decay_lr,
    evaluate,
    final_rate,
    fit_samples,
    predict_video,
    resolve_bf16,
    resolve_device,
    seeded_generator,
    timed_coordinates,
)
from .siren import SPACE_TIME_MODEL, network_input, space_time_network

STALL_TOLERANCE = 1e-3
"""The relative fall of the residual that counts as progress for ``stall_sweeps``."""


def inr_physics(
    y,
    operator,
    *,
    iterations: int = 2800,
    time_budget_s: float | None = None,
    batch_size: int = 2048,
    lr: float = 5e-4,
    lr_final: float | None = None,
    warm_start: float = 0.5,
    physics_lr: float = 1e-4,
    stall_sweeps: int = 5,
    motion: bool = True,
    time_scale: float = 0.1,
    motion_passes: int = 2,
    frame_gain: bool = False,
    bf16: bool | str = "auto",
    seed: int = 0,
    threads: int | None = None,
    device: str = "cpu",
    progress: bool | None = None,
) -> Reconstruction:
    """Reconstruct by fitting the space-time SIREN of ``'inr'`` to the measurement (module docstring).

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``video_shape``, ``measurement_shape``, ``forward`` and
        ``adjoint`` on torch tensors (non-negative entries), and ``expand``.
    iterations : int
        Adam steps, warm start and measurement fit together (one step: the fit alone;
        the default 2800: what a 30 s budget bought on an idle 2-core CPU at
        256 x 256 x 31, 2465-2890 measured).
    time_budget_s : float or None
        Optional wall-clock budget in seconds (> 0; ``inf``: none), shared as
        ``warm_start`` says; the result then depends on the machine's load
        (``info['stopped_by']``). None (default): the steps alone, so seeded runs repeat
        bit for bit.
    batch_size : int
        Samples (warm start) or support voxels (measurement fit) per step.
    lr : float
        Initial learning rate of the warm start.
    lr_final : float or None
        Final learning rate of the warm start (geometric decay over it);
        ``lr_final`` None: 5e-5, or ``lr`` where that is lower
        (:func:`~reconstruct.inr.fitting.final_rate`).
    warm_start : float
        Share of the budget (time or iterations) spent first fitting the expanded
        samples (eq. 6), as ``'inr'`` does, in [0, 0.99]. Through a blurred sensor-grid
        model a fit from scratch drifted into the operator's near-null space (on a
        bench shot: 13 dB, below NNI's 20.8); started from the sample fit it only
        corrects what the expansion got wrong. 0: fit the measurement from the start.
    physics_lr : float
        Learning rate of the measurement fit after a warm start (decaying to a
        tenth of it); without a warm start ``lr`` decays to ``lr_final``.
    stall_sweeps : int
        Stop the measurement fit once its relative residual (at each sweep's projection)
        has fallen by less than :data:`STALL_TOLERANCE` of itself from one sweep to the
        next this many sweeps in a row (0: fit for all the steps); ``info['stopped_by']``
        is then ``'residual'``. A residual that no longer falls is at the noise and the
        model's error, where further steps move the video along what the operator does
        not see: on bench shots (calibrated sensor-grid operator) the measurement fit lost
        up to 2 dB over its steps while its residual stayed within 1 % of where it began;
        on the ideal model, noisy or not, the residual keeps falling and the rule had not
        stopped a fit on the shared videos or the suite (docs/benchmarks.md; it did stop a
        small scene's, docs/reconstruction.md).
    motion : bool
        The network's input, as for ``'inr'``: motion-compensated coordinates from the
        expanded samples where the motion helps them predict each other
        (:func:`reconstruct.inr.coordinates.motion_coordinates`), or the voxel grid when
        ``motion`` is False.
    time_scale : float
        As for ``'inr'``.
    motion_passes : int
        As for ``'inr'``.
    frame_gain : bool
        A learned gain per frame times the network, as for ``'inr'``.
    bf16 : bool or 'auto'
        As for ``'inr'``: bfloat16 autocast on the hidden layers where the device
        computes it natively (``'auto'``, default).
    seed : int
    threads : int or None
        Torch CPU threads (``None``: as set).
    device : {'cpu', 'auto', 'cuda'}
        Where the network runs; the operator is applied on the same device. ``'cpu'`` by
        default, unlike ``'inr'``'s ``'auto'``: the operator's products on a GPU (its
        sparse matrix, its blur) have not been measured, and an operator written for
        numpy goes through the CPU at every step.
    progress : bool or None

    Returns
    -------
    Reconstruction
        ``info``: ``final_loss`` (relative residual ``||A x - y|| / ||y||`` at the last
        projection),
        ``relative_residual`` (``||A x - y|| / ||y||`` of the returned video),
        ``iterations``, ``stopped_by`` (``'iterations'``, ``'time_budget'`` or
        ``'residual'``), ``train_seconds``, ``coordinate_seconds`` (the motion estimate),
        ``motion_coordinates`` (whether it gave the input), ``inference_seconds``,
        ``seconds``, ``support``, ``bf16``.
    """
    start = time.perf_counter()
    y = operator.check_measurement(y)
    iterations, time_budget_s = check_budget(iterations, time_budget_s)
    lr_final = final_rate(lr, lr_final)
    check_training(lr=lr, lr_final=lr_final, batch_size=batch_size, seed=seed, threads=threads,
                   progress=progress)
    physics_lr = check_positive("physics_lr", physics_lr)
    warm_start = check_range("warm_start", warm_start, 0.0, 0.99)
    stall_sweeps = check_int("stall_sweeps", stall_sweeps, low=0)
    coordinates = motion_input(motion, time_scale, motion_passes)
    dev = resolve_device(device)
    bf16 = resolve_bf16(bf16, dev)
    shape = tuple(operator.video_shape)
    flat = operator.support()
    if flat.size == 0:
        raise ParameterError("operator", "every voxel mapped to zero", "an operator that sees some voxel (nothing "
                             "to fit)")
    with torch_session(threads):
        samples = operator.expand(y) if coordinates or warm_start > 0 else None
        voxels, coordinate_seconds = timed_coordinates(coordinates, samples)
        generator = seeded_generator(seed)
        net = space_time_network({**SPACE_TIME_MODEL, "bf16": bf16}, shape[0], frame_gain).to(dev)
        inputs = network_input(voxels, shape, frame_gain)
        coords = inputs[torch.from_numpy(flat)].to(dev)
        target = torch.from_numpy(y).to(dev)
        norm_y = float(torch.linalg.vector_norm(target)) or 1.0
        flat_t = torch.from_numpy(flat).to(dev)
        n = flat.size
        warm = None
        warm_steps = min(max(1, int(warm_start * iterations)), iterations - 1) if warm_start > 0 else 0

        def misfit(values):
            """The measurement's residual for the support values, and its norm relative to ``y``'s."""
            video = torch.zeros(int(np.prod(shape)), device=dev).index_put((flat_t,), values).reshape(shape)
            residual = target - operator.forward(video)
            return residual, float(torch.linalg.vector_norm(residual)) / norm_y

        untrained = misfit(evaluate(net, coords))[1] if warm_steps else None
        if warm_steps:
            s_flat = np.flatnonzero(samples.known.ravel())
            s_coords = inputs[torch.from_numpy(s_flat)]
            s_values = torch.from_numpy(samples.values.ravel()[s_flat].astype(np.float32)).to(dev)
            warm = fit_samples(
                net,
                s_coords.to(dev),
                s_values,
                lr=lr,
                lr_final=lr_final,
                loss="l1",
                iterations=warm_steps,
                time_budget_s=None if time_budget_s is None else warm_start * time_budget_s,
                batch_size=batch_size,
                generator=generator,
                progress=progress,
                desc="inr-physics warm start",
            )
            warm_lr, lr = lr, physics_lr
            iterations = max(1, iterations - warm.count)
            time_budget_s = None if time_budget_s is None else (1.0 - warm_start) * time_budget_s
        cache = evaluate(net, coords)
        inverse = 1.0 / operator.row_sums_AAt(target).clamp_min(1e-12)

        def project(values):
            """GAP step of the support values towards the measurement, and the relative residual."""
            residual, relative = misfit(values)
            return values + operator.adjoint(residual * inverse).reshape(-1)[flat_t], relative

        rate = "physics_lr" if warm else "lr"  # the rate of this phase, which an error names
        optimiser = torch.optim.Adam(net.parameters(), lr=lr)
        batches = Minibatches(n, batch_size, generator, dev)
        sweep = max(1, n // batches.batch)
        lr_end = 0.1 * lr if warm else lr_final
        loop = Iterations(iterations, time_budget_s, progress=progress, desc="inr-physics")
        goal, residual_norm = project(cache)
        previous, stalled, stopped_by, first = residual_norm, 0, None, residual_norm
        if warm and np.any(y) and (not np.isfinite(first) or first > max(1.0, DIVERGED_GROWTH * untrained)):
            raise DivergedError("lr", warm_lr, f"a learning rate the warm start does not diverge at: it took the "
                                f"residual from {untrained:.3g} to {first:.3g} of the measurement's norm (a black "
                                "video's: 1); lower it")
        for i in loop:
            decay_lr(optimiser, lr, lr_end, loop.fraction_done(i))
            if i and i % sweep == 0:
                goal, residual_norm = project(cache)
                check_finite_loss(rate, lr, residual_norm, i)
                stalled = stalled + 1 if residual_norm >= (1.0 - STALL_TOLERANCE) * previous else 0
                previous = residual_norm
                if stall_sweeps and stalled >= stall_sweeps:
                    stopped_by = "residual"
                    break
            idx = batches.next()
            optimiser.zero_grad(set_to_none=True)
            pred = net(coords[idx]).squeeze(-1)
            nn.functional.mse_loss(pred, goal[idx]).backward()
            optimiser.step()
            cache[idx] = pred.detach()
            loop.report(residual_norm)
        net.eval()
        video, inference_seconds = predict_video(net, inputs, shape)
    residual = np.asarray(operator.forward(video)) - y
    relative = float(np.linalg.norm(residual) / (np.linalg.norm(y) or 1.0))
    # diverged: worse than a black video (residual 1) and than where the fit started; a short
    # fit that has not yet got below 1 is a poor result, not a divergence
    if not np.isfinite(relative) or (np.any(y) and relative > max(1.0, DIVERGED_GROWTH * first)):
        raise DivergedError(rate, lr, f"a learning rate the fit does not diverge at: its residual grew from "
                            f"{first:.3g} to {relative:.3g} of the measurement's norm (a black video's: 1); "
                            "lower it")
    info = {
        "final_loss": loop.loss,
        "relative_residual": relative,
        "iterations": loop.count + (warm.count if warm else 0),
        "stopped_by": stopped_by or loop.stopped_by,
        "warm_start_iterations": warm.count if warm else 0,
        "train_seconds": loop.seconds + (warm.seconds if warm else 0.0),
        "coordinate_seconds": coordinate_seconds,
        "motion_coordinates": voxels is not None,
        "inference_seconds": inference_seconds,
        "seconds": time.perf_counter() - start,
        "support": int(n),
        "bf16": bf16,
        "device": dev.type,
    }
    if frame_gain:
        info["frame_gains"] = net.gains().detach().tolist()
    return Reconstruction(video, info)
