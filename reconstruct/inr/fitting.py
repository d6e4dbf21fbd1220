"""Fitting a SIREN (:mod:`reconstruct.inr.siren`): losses, minibatches, the Adam loop, inference.

Training uses Adam on minibatches of known samples drawn with a seeded generator, so
seeded runs on a fixed thread count repeat exactly (with an iteration budget: a
wall-clock budget makes the step count, and the learning-rate schedule, depend on
the machine's load).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from physics import Samples
from physics._validate import ParameterError, check_choice, check_int, check_positive

from ..interpolation import interpolation_needs
from ..progress import SEED_MAX, THREADS_MAX, Iterations, check_budget, check_progress, torch_session
from ..registry import DivergedError, Reconstruction
from .residual import add_residual
from .siren import network_input, space_time_network

LOSSES = ("l1", "l2")


def loss_fn(name: str):
    """``'l1'`` (the paper's eq. 8) or ``'l2'`` mean loss between two tensors."""
    check_choice("loss", name, LOSSES)
    return nn.functional.l1_loss if name == "l1" else nn.functional.mse_loss


class Minibatches:
    """Seeded random minibatches of ``range(n)``; every index once per sweep.

    Parameters
    ----------
    n : int
        Number of samples.
    batch_size : int or None
        Indices per batch; ``None`` or >= n: all of them.
    generator : torch.Generator
    device : torch.device
        Where the index tensors live.
    """

    def __init__(self, n: int, batch_size: int | None, generator: torch.Generator, device):
        self.n = n
        self.batch = n if batch_size is None else min(check_int("batch_size", batch_size, low=1), n)
        self.generator, self.device = generator, device
        self._perm, self._pos = self._shuffle(), 0

    def _shuffle(self) -> torch.Tensor:
        return torch.randperm(self.n, generator=self.generator).to(self.device)

    def next(self) -> torch.Tensor:
        """The next batch of indices, (batch,) int64."""
        if self._pos + self.batch > self.n:
            self._perm, self._pos = self._shuffle(), 0
        self._pos += self.batch
        return self._perm[self._pos - self.batch : self._pos]


def decay_lr(optimiser: torch.optim.Optimizer, lr: float, lr_final: float, fraction: float) -> None:
    """Set the learning rate to ``lr (lr_final / lr) ** fraction`` (geometric decay, fraction in [0, 1])."""
    for group in optimiser.param_groups:
        group["lr"] = lr * (lr_final / lr) ** fraction


def fit_samples(
    model: nn.Module,
    coords: torch.Tensor,
    values: torch.Tensor,
    *,
    lr: float,
    iterations: int,
    batch_size: int | None,
    time_budget_s: float | None,
    loss: str = "l1",
    generator: torch.Generator,
    progress: bool | None = None,
    desc: str = "inr",
    lr_final: float | None = None,
) -> Iterations:
    """Fit ``model(coords) ~ values`` with Adam on random minibatches.

    Parameters
    ----------
    model : nn.Module
        Maps (B, 3) coordinates to (B, 1) values.
    coords, values : (N, 3), (N,) tensors
        Training samples.
    lr : float
        Adam learning rate (> 0).
    iterations, time_budget_s
        Stop rule (see :class:`reconstruct.progress.Iterations`).
    batch_size : int or None
        Samples per step; ``None`` or >= N: full batch.
    loss : {'l1', 'l2'}
    generator : torch.Generator
        Source of the minibatches.
    lr_final : float or None
        Decay the learning rate geometrically to this value over the run (by the
        elapsed share of the iterations or of the time budget, the larger).

    Returns
    -------
    Iterations
        ``count``, ``seconds`` and the last minibatch ``loss``.
    """
    lr = check_positive("lr", lr)
    criterion = loss_fn(loss)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    batches = Minibatches(coords.shape[0], batch_size, generator, coords.device)
    loop = Iterations(iterations, time_budget_s, progress=progress, desc=desc)
    for i in loop:
        if lr_final is not None:
            decay_lr(optimiser, lr, lr_final, loop.fraction_done(i))
        idx = batches.next()
        optimiser.zero_grad(set_to_none=True)
        value = criterion(model(coords[idx]).squeeze(-1), values[idx])
        value.backward()
        optimiser.step()
        loop.report(value.item())
        check_finite_loss("lr", lr, loop.loss, i)
    return loop


def check_finite_loss(name: str, lr: float, loss: float, step: int) -> None:
    """Stop a fit whose loss is no longer finite: it diverged at learning rate ``lr`` (a NaN
    video was returned as a result, and written as one)."""
    if not math.isfinite(loss):
        raise DivergedError(name, lr, f"a learning rate the fit does not diverge at: its loss was {loss} at step "
                             f"{step}; lower it")


INFERENCE_CHUNK = {"cpu": 8192, "cuda": 65536}
"""Voxels per evaluation by device type. On the CPU a chunk of 8192 keeps the 256-wide
activations in cache: 2.1-3.3 s for a 256 x 256 x 31 video against 7.0-7.7 s with
65536 (a fresh process, 2 cores), and 46 MB of working memory against 146 MB; the
values are the same (the scene suite's PSNRs to every digit)."""


@torch.no_grad()
def evaluate(model: nn.Module, inputs: torch.Tensor, *, chunk: int | None = None) -> torch.Tensor:
    """``model`` on the rows of ``inputs`` (N, k), in chunks, without gradients: (N,) on the model's device.

    ``chunk``: rows per evaluation; None: :data:`INFERENCE_CHUNK` of the model's device.
    """
    device = next(model.parameters()).device
    chunk = INFERENCE_CHUNK.get(device.type, INFERENCE_CHUNK["cuda"]) if chunk is None else chunk
    # One output buffer: small per-chunk outputs kept between the freed activations
    # fragment the heap (a bench run's INR peaked at 1.53 GB with them, 0.79 GB without).
    out = torch.empty(inputs.shape[0], device=device)
    for i in range(0, inputs.shape[0], chunk):
        out[i : i + chunk] = model(inputs[i : i + chunk].to(device)).squeeze(-1)
    return out


def predict_video(
    model: nn.Module, inputs: torch.Tensor, shape: tuple[int, int, int], *, chunk: int | None = None
) -> tuple[np.ndarray, float]:
    """Evaluate ``model`` on every voxel of ``shape`` (T, H, W).

    Parameters
    ----------
    model : nn.Module
    inputs : (T * H * W, k) tensor
        The network's input for every voxel, C order
        (:func:`reconstruct.inr.siren.network_input`).
    shape : (T, H, W)
    chunk : int or None
        Voxels per evaluation (:func:`evaluate`).

    Returns
    -------
    video : (T, H, W) ndarray of float32
    seconds : float
        Wall time of the evaluation (the paper's inference time).
    """
    start = time.perf_counter()
    video = evaluate(model, inputs, chunk=chunk).cpu().reshape(shape).numpy().astype(np.float32)
    return video, time.perf_counter() - start


def timed_coordinates(
    coordinates: Callable[[Samples], torch.Tensor] | None, samples: Samples
) -> tuple[torch.Tensor | None, float]:
    """``coordinates(samples)``, the network's input for every voxel, and the seconds it took.

    ``(None, 0.0)`` without a callable (the voxel grid); the callable too may return ``None``.
    """
    if coordinates is None:
        return None, 0.0
    interpolation_needs("motion", samples, "the motion estimate starts from their cubic interpolation")
    start = time.perf_counter()
    voxels = coordinates(samples)
    return voxels, time.perf_counter() - start


DIVERGED_GROWTH = 2.0
"""How many times where it started a fit may end before it counts as diverged: its loss over
the samples against the untrained network's and a black video's, the larger (the sample
fits); its residual against a black video's and the start's (``inr-physics``)."""

LR_FINAL = 5e-5
"""The learning rate the INRs' decay ends at by default (:func:`final_rate`)."""


def final_rate(lr: float, lr_final: float | None) -> float:
    """``lr_final``, by default :data:`LR_FINAL` or ``lr`` where that is lower (no decay): a rate
    set below the default's end failed on an option that was not set."""
    return lr_final if lr_final is not None else min(LR_FINAL, check_positive("lr", lr))


def check_training(*, lr: float, lr_final: float | None, batch_size: int | None, seed: int,
                   threads: int | None, progress: bool | None) -> None:
    """Refuse a bad training option by its name before any data is computed (each is used later)."""
    check_progress(progress)
    check_positive("lr", lr)
    if lr_final is not None:
        check_positive("lr_final", lr_final)
        if lr_final > lr:  # the decay became a 2000-fold increase, silently
            raise ParameterError("lr_final", lr_final, f"at most lr = {lr:g}: the rate decays to it")
    if batch_size is not None:
        check_int("batch_size", batch_size, low=1)
    check_int("seed", seed, low=0, high=SEED_MAX)
    if threads is not None:
        check_int("threads", threads, low=1, high=THREADS_MAX)


def seeded_generator(seed: int) -> torch.Generator:
    """Seed torch's global state (weight initialisation) and return a minibatch generator."""
    seed = check_int("seed", seed, low=0, high=SEED_MAX)
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def resolve_device(device: str) -> torch.device:
    """``'auto'`` (CUDA when present, else CPU), ``'cpu'`` or ``'cuda'``."""
    check_choice("device", device, ("auto", "cpu", "cuda"))
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    elif device == "cuda" and not torch.cuda.is_available():
        raise ParameterError("device", device, "'cpu' or 'auto': torch sees no CUDA device here")
    return torch.device(device)


BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")
"""CPU flags (Linux ``/proc/cpuinfo``) of native bfloat16 matrix products. Without them
bfloat16 autocast is emulated and slower than float32: 2.1x slower per training step of
the space-time SIREN on an AVX-512 Xeon without them (72 against 35 ms, 2048 samples),
1.7x faster than float32 on a CPU with them (``docs/reconstruction.md``)."""


@functools.cache
def _cpu_flags() -> frozenset[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return frozenset()
    return frozenset(word for line in text.splitlines() if line.startswith("flags") for word in line.split())


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bfloat16 matrix products natively.

    CUDA: as torch says; CPU: one of :data:`BF16_CPU_FLAGS` (none known off Linux: False).
    """
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return not _cpu_flags().isdisjoint(BF16_CPU_FLAGS)


def resolve_bf16(bf16: bool | str, device: torch.device) -> bool:
    """``bf16`` as a bool: ``'auto'`` is :func:`native_bf16` of ``device``."""
    if bf16 == "auto":
        return native_bf16(device)
    if not isinstance(bf16, bool):
        raise ParameterError("bf16", bf16, "True, False or 'auto'")
    return bf16


def reconstruct_from_samples(
    y,
    operator,
    *,
    model: dict,
    lr: float,
    iterations: int,
    time_budget_s: float | None,
    batch_size: int | None,
    loss: str = "l1",
    lr_final: float | None = None,
    seed: int = 0,
    threads: int | None = None,
    device: str = "auto",
    progress: bool | None = None,
    desc: str = "inr",
    coordinates: Callable[[Samples], torch.Tensor] | None = None,
    frame_gain: bool = False,
    residual: bool = False,
) -> Reconstruction:
    """Fit a SIREN to the expanded samples (eq. 6) of ``y`` and evaluate it on every voxel.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``video_shape``, ``measurement_shape`` and ``expand``.
    model : dict
        Keyword arguments of :class:`Siren`; its ``bf16`` may be ``'auto'`` (:func:`resolve_bf16`).
    lr, iterations, time_budget_s, batch_size, loss, lr_final
        See :func:`fit_samples`.
    seed : int
        Seeds the initialisation and the minibatches.
    threads : int or None
        Torch CPU threads for the run (``None``: as set).
    device : {'auto', 'cpu', 'cuda'}
    progress : bool or None
        tqdm bar; ``None``: when stderr is a terminal.
    coordinates : callable or None
        Maps the expanded samples to the network's input for every voxel, a
        (T * H * W, 3) tensor in C order (e.g. motion-compensated positions, see
        :func:`reconstruct.inr.coordinates.motion_coordinates`); ``None``: the voxel grid
        (:func:`reconstruct.inr.siren.grid_coordinates`).
    frame_gain : bool
        Multiply the SIREN by a learned gain per frame (:class:`reconstruct.inr.siren.FrameGain`).
    residual : bool
        Add the network's residual at the samples back, interpolated and weighted
        (:func:`reconstruct.inr.residual.add_residual`, seeded by ``seed``).

    Returns
    -------
    Reconstruction
        ``info``: ``final_loss`` (last minibatch loss), ``sample_loss`` (the loss over
        all samples after training), ``iterations``, ``stopped_by``, ``train_seconds``,
        ``coordinate_seconds`` (computing ``coordinates``), ``motion_coordinates`` (whether
        they gave the network's input, or it fell back to the voxel grid),
        ``inference_seconds``, ``seconds``, ``parameters``, ``samples``, ``bf16``
        (whether the hidden layers ran in bfloat16); with
        ``frame_gain`` the learned ``frame_gains`` (T floats), and with ``residual``
        ``residual_weight`` (the weight given to the residual) and ``residual_seconds``.
    """
    start = time.perf_counter()
    y = operator.check_measurement(y)
    check_budget(iterations, time_budget_s)
    check_training(lr=lr, lr_final=lr_final, batch_size=batch_size, seed=seed, threads=threads,
                   progress=progress)
    dev = resolve_device(device)
    model = {**model, "bf16": resolve_bf16(model.get("bf16", False), dev)}
    samples = operator.expand(y)
    if not samples.known.any():
        raise ParameterError("operator", "every voxel mapped to zero", "an operator that sees some voxel (nothing "
                             "to fit)")
    if residual:
        interpolation_needs("residual", samples, "the network's residual is interpolated linearly")
    with torch_session(threads):
        voxels, coordinate_seconds = timed_coordinates(coordinates, samples)
        generator = seeded_generator(seed)
        shape = tuple(operator.video_shape)
        net = space_time_network(model, shape[0], frame_gain).to(dev)
        inputs = network_input(voxels, shape, frame_gain)
        flat = np.flatnonzero(samples.known.ravel())
        coords = inputs[torch.from_numpy(flat)]
        values = torch.from_numpy(samples.values.ravel()[flat].astype(np.float32))
        coords, values = coords.to(dev), values.to(dev)
        criterion = loss_fn(loss)
        start_loss = max(float(criterion(evaluate(net, coords), values)), float(criterion(torch.zeros_like(values),
                                                                                           values)))
        loop = fit_samples(
            net,
            coords,
            values,
            lr=lr,
            iterations=iterations,
            batch_size=batch_size,
            time_budget_s=time_budget_s,
            loss=loss,
            generator=generator,
            progress=progress,
            desc=desc,
            lr_final=lr_final,
        )
        net.eval()
        video, inference_seconds = predict_video(net, inputs, shape)
        sample_loss = float(criterion(torch.from_numpy(video.ravel()[flat]), values.cpu()))
    # diverged: further from the samples than both a black video and the untrained network, by a
    # margin (a short fit of a dark scene may not yet have got below either)
    if np.any(y) and not sample_loss <= DIVERGED_GROWTH * start_loss:
        raise DivergedError("lr", lr, f"a learning rate the fit does not diverge at: its loss over the samples "
                            f"grew to {sample_loss:.3g} from {start_loss:.3g} (a black video's or the untrained "
                            "network's, the larger); lower it")
    residual_info = {}
    if residual:
        tic = time.perf_counter()
        video, weight = add_residual(video, samples, motion_input=voxels is not None, seed=seed)
        residual_info = {"residual_weight": weight, "residual_seconds": time.perf_counter() - tic}
    info = {
        "final_loss": loop.loss,
        "sample_loss": sample_loss,
        "iterations": loop.count,
        "stopped_by": loop.stopped_by,
        "train_seconds": loop.seconds,
        "coordinate_seconds": coordinate_seconds,
        "motion_coordinates": voxels is not None,
        "inference_seconds": inference_seconds,
        "seconds": time.perf_counter() - start,
        "parameters": sum(p.numel() for p in net.parameters()),
        "bf16": model["bf16"],
        "device": dev.type,
        "samples": int(flat.size),
        **residual_info,
    }
    if frame_gain:
        info["frame_gains"] = net.gains().detach().tolist()
    return Reconstruction(video, info)
