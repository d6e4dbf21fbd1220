"""Shared pieces of the implicit neural representations: SIREN, coordinates, fitting, inference.

A video ``(T, H, W)`` is a function ``f(t, r, c)`` of coordinates normalised to
[-1, 1] on each axis (eq. 7 of the paper: voxel centres from -1 to 1), evaluated by a
SIREN (Sitzmann et al., 2020): sine activations, ``omega_0 = 30`` on the first layer,
the uniform initialisation of the SIREN paper. Training uses Adam on minibatches of
known samples drawn with a seeded generator, so seeded runs on a fixed thread count
repeat exactly.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from optics_sim._validate import check_choice, check_int, check_positive
from optics_sim.streak import Samples

from .progress import Iterations, check_budget, check_measurement, torch_threads
from .registry import Reconstruction

LOSSES = ("l1", "l2")


class Siren(nn.Module):
    """Sine-activated MLP ``R^in -> R^out``.

    Parameters
    ----------
    in_features : int
        Coordinate dimensions (3 for ``(t, r, c)``).
    hidden : int
        Width of the hidden layers.
    layers : int
        Number of hidden layers (>= 1).
    out_features : int
        Output channels.
    omega_0 : float
        Frequency of the first layer.
    omega_hidden : float
        Frequency of the hidden layers.
    bf16 : bool
        Run the hidden layers under bfloat16 autocast (CPU; about 1.7x faster than
        float32 here at the same quality); the first and last layers stay float32.
    """

    def __init__(
        self,
        in_features: int = 3,
        hidden: int = 256,
        layers: int = 4,
        out_features: int = 1,
        omega_0: float = 30.0,
        omega_hidden: float = 30.0,
        bf16: bool = False,
    ):
        super().__init__()
        check_int("layers", layers, low=1)
        check_int("hidden", hidden, low=1)
        self.omega_0, self.omega_hidden, self.bf16 = float(omega_0), float(omega_hidden), bool(bf16)
        self.first = nn.Linear(in_features, hidden)
        self.hidden = nn.ModuleList(nn.Linear(hidden, hidden) for _ in range(layers - 1))
        self.last = nn.Linear(hidden, out_features)
        with torch.no_grad():
            self.first.weight.uniform_(-1.0 / in_features, 1.0 / in_features)
            bound = math.sqrt(6.0 / hidden) / self.omega_hidden
            for layer in [*self.hidden, self.last]:
                layer.weight.uniform_(-bound, bound)

    def forward(self, coords: torch.Tensor) -> torch.Tensor:
        h = torch.sin(self.omega_0 * self.first(coords))
        with torch.autocast(coords.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            for layer in self.hidden:
                h = torch.sin(self.omega_hidden * layer(h))
        return self.last(h.float())


def axis_coordinates(n: int) -> torch.Tensor:
    """Voxel centres of an axis of ``n`` voxels mapped to [-1, 1] (0 when ``n == 1``)."""
    return torch.linspace(-1.0, 1.0, n) if n > 1 else torch.zeros(1)


def grid_coordinates(shape: tuple[int, ...]) -> torch.Tensor:
    """Coordinates of every voxel of ``shape`` (T, H, W), shape (T * H * W, 3), C order."""
    axes = [axis_coordinates(n) for n in shape]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, len(shape))


def sample_coordinates(known: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
    """Coordinates (N, 3) of the known voxels of a (T, H, W) boolean array, and their flat indices."""
    flat = np.flatnonzero(known.ravel())
    idx = np.unravel_index(flat, known.shape)
    axes = [axis_coordinates(n) for n in known.shape]
    coords = torch.stack([a[torch.from_numpy(i)] for a, i in zip(axes, idx, strict=True)], dim=-1)
    return coords, flat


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
    return loop


@torch.no_grad()
def predict_video(
    model: nn.Module, shape: tuple[int, int, int], *, coords: torch.Tensor | None = None, chunk: int = 65536
) -> tuple[np.ndarray, float]:
    """Evaluate ``model`` on every voxel of ``shape`` (T, H, W).

    Parameters
    ----------
    model : nn.Module
    shape : (T, H, W)
    coords : (T * H * W, 3) tensor or None
        The network's input for every voxel, C order; ``None``: :func:`grid_coordinates`.
    chunk : int
        Voxels per evaluation.

    Returns
    -------
    video : (T, H, W) ndarray of float32
    seconds : float
        Wall time of the evaluation (the paper's inference time).
    """
    start = time.perf_counter()
    coords = grid_coordinates(shape) if coords is None else coords
    device = next(model.parameters()).device
    parts = [model(coords[i : i + chunk].to(device)).squeeze(-1).cpu() for i in range(0, coords.shape[0], chunk)]
    return torch.cat(parts).reshape(shape).numpy().astype(np.float32), time.perf_counter() - start


def timed_coordinates(
    coordinates: Callable[[Samples], torch.Tensor] | None, samples: Samples
) -> tuple[torch.Tensor | None, float]:
    """``coordinates(samples)``, the network's input for every voxel, and the seconds it took.

    ``(None, 0.0)`` without a callable (the voxel grid).
    """
    if coordinates is None:
        return None, 0.0
    start = time.perf_counter()
    voxels = coordinates(samples)
    return voxels, time.perf_counter() - start


def seeded_generator(seed: int) -> torch.Generator:
    """Seed torch's global state (weight initialisation) and return a minibatch generator."""
    seed = check_int("seed", seed, low=0)
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def resolve_device(device: str) -> torch.device:
    """``'auto'`` (CUDA when present, else CPU), ``'cpu'`` or ``'cuda'``."""
    check_choice("device", device, ("auto", "cpu", "cuda"))
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(device)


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
) -> Reconstruction:
    """Fit a SIREN to the expanded samples (eq. 6) of ``y`` and evaluate it on every voxel.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``video_shape``, ``measurement_shape`` and ``expand``.
    model : dict
        Keyword arguments of :class:`Siren`.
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
        :mod:`reconstruct.inr_fast`); ``None``: the voxel grid (:func:`grid_coordinates`).

    Returns
    -------
    Reconstruction
        ``info``: ``final_loss`` (last minibatch loss), ``sample_loss`` (the loss over
        all samples after training), ``iterations``, ``train_seconds``,
        ``coordinate_seconds`` (computing ``coordinates``), ``inference_seconds``,
        ``seconds``, ``parameters``, ``samples``.
    """
    start = time.perf_counter()
    y = check_measurement(y, operator)
    check_budget(iterations, time_budget_s)
    dev = resolve_device(device)
    samples = operator.expand(y)
    with torch_threads(threads):
        voxels, coordinate_seconds = timed_coordinates(coordinates, samples)
        generator = seeded_generator(seed)
        net = Siren(**model).to(dev)
        coords, flat = sample_coordinates(samples.known)
        if voxels is not None:
            coords = voxels[torch.from_numpy(flat)]
        values = torch.from_numpy(samples.values.ravel()[flat].astype(np.float32))
        coords, values = coords.to(dev), values.to(dev)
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
        video, inference_seconds = predict_video(net, tuple(operator.video_shape), coords=voxels)
        sample_loss = float(loss_fn(loss)(torch.from_numpy(video.ravel()[flat]), values.cpu()))
    info = {
        "final_loss": loop.loss,
        "sample_loss": sample_loss,
        "iterations": loop.count,
        "train_seconds": loop.seconds,
        "coordinate_seconds": coordinate_seconds,
        "inference_seconds": inference_seconds,
        "seconds": time.perf_counter() - start,
        "parameters": sum(p.numel() for p in net.parameters()),
        "samples": int(flat.size),
    }
    return Reconstruction(video, info)
