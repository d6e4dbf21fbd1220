"""Physics-aware INR: a SIREN fitted through the forward model to the measurement itself.

The loss compares ``operator.forward(video)`` with ``y`` (relative squared error), so
nothing is lost to the expansion: multiplexed masks (several samples per sensor pixel),
sub-pixel shears and blur are explained by the operator, whichever it is (the ideal
:class:`~optics_sim.streak.StreakOperator` or a calibrated sensor-grid model), through
its public ``forward`` on torch tensors only.

Only the voxels that reach the sensor, ``adjoint(1) > 0`` (exact for an operator with
non-negative entries, as every optical one is), enter the loss. Each step evaluates
the network on a minibatch of them and keeps the others at their latest values (a
cache refreshed as the minibatches sweep the support), so a step costs one minibatch
through the network plus one application of the operator and its adjoint.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from optics_sim._validate import check_positive

from .inr import Minibatches, Siren, axis_coordinates, decay_lr, predict_video, resolve_device, seeded_generator
from .inr_fast import MODEL
from .progress import Iterations, check_budget, check_measurement, torch_threads
from .registry import Reconstruction, register_method


def _support(operator) -> np.ndarray:
    """Flat indices of the voxels that contribute to the measurement."""
    ones = np.ones(operator.measurement_shape, np.float32)
    return np.flatnonzero(np.asarray(operator.adjoint(ones)).ravel() > 0)


def _coordinates(flat: np.ndarray, shape) -> torch.Tensor:
    idx = np.unravel_index(flat, shape)
    axes = [axis_coordinates(n) for n in shape]
    return torch.stack([a[torch.from_numpy(i)] for a, i in zip(axes, idx, strict=True)], dim=-1)


@register_method("inr-physics")
def inr_physics(
    y,
    operator,
    *,
    time_budget_s: float | None = 30.0,
    iterations: int = 100_000,
    batch_size: int = 2048,
    lr: float = 5e-4,
    lr_final: float = 5e-5,
    bf16: bool = True,
    seed: int = 0,
    threads: int | None = None,
    device: str = "cpu",
    progress: bool | None = None,
) -> Reconstruction:
    """Reconstruct by fitting the space-time SIREN of ``'inr'`` through ``operator.forward``.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``video_shape``, ``measurement_shape``, ``forward`` (torch,
        differentiable) and ``adjoint``.
    time_budget_s : float or None
        Training budget in seconds (> 0); ``None``: run ``iterations`` steps (only then
        do seeded runs repeat bit for bit).
    iterations : int
        Maximum number of Adam steps.
    batch_size : int
        Support voxels evaluated with gradients per step.
    lr, lr_final : float
        Initial and final learning rate (geometric decay over the run).
    bf16 : bool
        bfloat16 autocast on the hidden layers.
    seed : int
    threads : int or None
        Torch CPU threads (``None``: as set).
    device : {'auto', 'cpu', 'cuda'}
        Where the network runs; the operator is applied on the same device.
    progress : bool or None

    Returns
    -------
    Reconstruction
        ``info``: ``final_loss`` (relative squared residual of the last step),
        ``relative_residual`` (``||A x - y|| / ||y||`` of the returned video),
        ``iterations``, ``train_seconds``, ``inference_seconds``, ``seconds``, ``support``.
    """
    start = time.perf_counter()
    y = check_measurement(y, operator)
    iterations, time_budget_s = check_budget(iterations, time_budget_s)
    lr, lr_final = check_positive("lr", lr), check_positive("lr_final", lr_final)
    dev = resolve_device(device)
    shape = tuple(operator.video_shape)
    flat = _support(operator)
    if flat.size == 0:
        raise ValueError("the operator maps every voxel to zero: nothing to fit")
    with torch_threads(threads):
        generator = seeded_generator(seed)
        net = Siren(**MODEL, bf16=bf16).to(dev)
        coords = _coordinates(flat, shape).to(dev)
        target = torch.from_numpy(y).to(dev)
        scale = float((target * target).sum()) or 1.0
        flat_t = torch.from_numpy(flat).to(dev)
        n = flat.size
        with torch.no_grad():
            cache = torch.cat([net(coords[i : i + 65536]).squeeze(-1) for i in range(0, n, 65536)])
        optimiser = torch.optim.Adam(net.parameters(), lr=lr)
        batches = Minibatches(n, batch_size, generator, dev)
        loop = Iterations(iterations, time_budget_s, progress=progress, desc="inr-physics")
        for i in loop:
            decay_lr(optimiser, lr, lr_final, loop.fraction_done(i))
            idx = batches.next()
            optimiser.zero_grad(set_to_none=True)
            pred = net(coords[idx]).squeeze(-1)
            values = cache.index_put((idx,), pred)
            video = torch.zeros(int(np.prod(shape)), device=dev).index_put((flat_t,), values).reshape(shape)
            residual = operator.forward(video) - target
            value = (residual * residual).sum() / scale
            value.backward()
            optimiser.step()
            cache[idx] = pred.detach()
            loop.report(value.item())
        net.eval()
        video, inference_seconds = predict_video(net, shape)
    residual = np.asarray(operator.forward(video)) - y
    info = {
        "final_loss": loop.loss,
        "relative_residual": float(np.linalg.norm(residual) / (np.linalg.norm(y) or 1.0)),
        "iterations": loop.count,
        "train_seconds": loop.seconds,
        "inference_seconds": inference_seconds,
        "seconds": time.perf_counter() - start,
        "support": int(n),
    }
    return Reconstruction(video, info)
