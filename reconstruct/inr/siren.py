"""The network of the implicit neural representations and the coordinates it takes.

A video ``(T, H, W)`` is a function ``f(t, r, c)`` of coordinates normalised to
[-1, 1] on each axis (eq. 7 of the paper: voxel centres from -1 to 1), evaluated by a
SIREN (Sitzmann et al., 2020): sine activations, ``omega_0 = 30`` on the first layer,
the uniform initialisation of the SIREN paper. The space-time INRs can multiply it by a
learned gain per frame (:class:`FrameGain`), which takes a fourth input column, the
frame index (:func:`with_frame_index`).
"""

from __future__ import annotations

import math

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
        Run the hidden layers under bfloat16 autocast; the first and last layers stay
        float32. Same quality; faster only where the device computes bfloat16 natively
        (:func:`reconstruct.inr.fitting.native_bf16`).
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


GAIN_RATE = 10.0
"""Scale of :class:`FrameGain`'s parameters: Adam moves each by about the learning rate per
step, and the network's 2400 steps at 5e-4 decaying to 5e-5 would otherwise move a log
gain by 0.5 at most, less than a flash of a factor 4 needs (1.4); 3, 10 and 30 gave the
same PSNR within 0.03 dB on a flashing photograph and 0.11 dB on a lightning scene."""


class FrameGain(nn.Module):
    """A model of ``(t, r, c)`` times a learned positive gain per frame, ``exp(g_t) f(t, r, c)``.

    The gain takes what changes the whole frame at once (a flashing source, exposure,
    a sky lit by lightning), so the field itself stays smooth in time where the scene's
    structure does. The gains start at 1.

    Parameters
    ----------
    model : nn.Module
        Maps (B, 3) coordinates to (B, 1) values.
    frames : int
        Number of frames T.
    """

    def __init__(self, model: nn.Module, frames: int):
        super().__init__()
        self.model = model
        self.log_gain = nn.Parameter(torch.zeros(check_int("frames", frames, low=1)))

    def gains(self) -> torch.Tensor:
        """The gain of each frame, (T,)."""
        return torch.exp(GAIN_RATE * self.log_gain)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """(B, 4) inputs, the coordinates and the frame index (a float column), to (B, 1) values."""
        frame = inputs[:, 3].long()
        return self.model(inputs[:, :3]) * self.gains()[frame].unsqueeze(-1)


def space_time_network(model: dict, frames: int, frame_gain: bool) -> nn.Module:
    """A :class:`Siren` of the keyword arguments ``model``, in a :class:`FrameGain` of ``frames`` if ``frame_gain``."""
    net = Siren(**model)
    return FrameGain(net, frames) if frame_gain else net


def network_input(voxels: torch.Tensor | None, shape: tuple[int, int, int], frame_gain: bool) -> torch.Tensor:
    """The network's input for every voxel of ``shape`` (T, H, W), C order.

    ``voxels`` (T * H * W, 3), or the voxel grid (:func:`grid_coordinates`) when None, with
    the frame index appended as a fourth column if ``frame_gain`` (:func:`with_frame_index`).
    """
    coords = grid_coordinates(shape) if voxels is None else voxels
    return with_frame_index(coords, shape) if frame_gain else coords


def with_frame_index(coords: torch.Tensor, shape: tuple[int, int, int]) -> torch.Tensor:
    """Every voxel's coordinates (T * H * W, k), C order, with its frame index as a last column."""
    T, H, W = shape
    frame = torch.arange(T, dtype=coords.dtype).repeat_interleave(H * W)
    return torch.cat([coords, frame.unsqueeze(-1)], dim=-1)


def axis_coordinates(n: int) -> torch.Tensor:
    """Voxel centres of an axis of ``n`` voxels mapped to [-1, 1] (0 when ``n == 1``)."""
    return torch.linspace(-1.0, 1.0, n) if n > 1 else torch.zeros(1)


def grid_coordinates(shape: tuple[int, ...]) -> torch.Tensor:
    """Coordinates of every voxel of ``shape`` (T, H, W), shape (T * H * W, 3), C order."""
    axes = [axis_coordinates(n) for n in shape]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, len(shape))
