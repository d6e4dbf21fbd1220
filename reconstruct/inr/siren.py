"""The network of the implicit neural representations and the coordinates it takes.

A video ``(T, H, W)`` is a function ``f(t, r, c)`` of coordinates normalised to
[-1, 1] on each axis (eq. 7 of the paper: voxel centres from -1 to 1), evaluated by a
SIREN (Sitzmann et al., 2020): sine activations, ``omega_0 = 30`` on the first layer,
the uniform initialisation of the SIREN paper.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from physics._validate import check_int

SPACE_TIME_MODEL = {"hidden": 256, "layers": 4, "omega_0": 20.0, "omega_hidden": 30.0}
"""The SIREN of ``'inr'`` and ``'inr-physics'`` (:mod:`reconstruct.inr.space_time`): the paper's
4 x 256 with a lower first-layer frequency, so the field stays smooth between the samples
of one frame (~sqrt(T) pixels apart)."""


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


def voxel_coordinates(flat: np.ndarray, shape: tuple[int, int, int]) -> torch.Tensor:
    """Coordinates (N, 3) of the voxels at flat (C-order) indices ``flat`` of a video of ``shape``."""
    idx = np.unravel_index(flat, shape)
    axes = [axis_coordinates(n) for n in shape]
    return torch.stack([a[torch.from_numpy(i)] for a, i in zip(axes, idx, strict=True)], dim=-1)


def sample_coordinates(known: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
    """Coordinates (N, 3) of the known voxels of a (T, H, W) boolean array, and their flat indices."""
    flat = np.flatnonzero(known.ravel())
    return voxel_coordinates(flat, known.shape), flat
