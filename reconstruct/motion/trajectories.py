"""Trajectories: block velocities interpolated to every pixel and chained across frames."""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from physics._validate import check_int

from .matching import MOTION


def dense_velocity(velocity: np.ndarray, shape: tuple[int, int], *, block: int = MOTION["block"]) -> torch.Tensor:
    """Block velocities interpolated bilinearly between the block centres to every pixel.

    Parameters
    ----------
    velocity : (T, n_rows, n_cols, 2) array
        Block velocities, px/frame, from :func:`estimate_motion`.
    shape : (H, W)
        Image size in pixels.
    block : int
        Block size of ``velocity`` in pixels.

    Returns
    -------
    (T, 2, H, W) tensor of float32
        Velocity (rows, columns) of every pixel, px/frame; constant beyond the outer
        block centres.
    """
    T, n_rows, n_cols, _ = velocity.shape
    H, W = shape
    # Pixel p lies at block coordinate (p + 0.5) / block - 0.5; grid_sample wants [-1, 1].
    rows = ((torch.arange(H) + 0.5) / block - 0.5) / max(n_rows - 1, 1) * 2 - 1
    cols = ((torch.arange(W) + 0.5) / block - 0.5) / max(n_cols - 1, 1) * 2 - 1
    grid = torch.stack(torch.meshgrid(cols, rows, indexing="xy"), dim=-1)[None].expand(T, -1, -1, -1)
    blocks = torch.from_numpy(np.ascontiguousarray(velocity, dtype=np.float32)).permute(0, 3, 1, 2)
    return F.grid_sample(blocks, grid, mode="bilinear", padding_mode="border", align_corners=True)


def trajectories(velocity: np.ndarray, shape: tuple[int, int], *, block: int = MOTION["block"],
                 reference: int | None = None):
    """Where the content seen at each pixel of each frame is in frame ``reference``.

    Content at pixel ``p`` of frame ``t`` was at ``p - v_t(p)`` in frame ``t - 1`` (and
    at ``p + v_{t+1}(p)`` in frame ``t + 1``), with ``v`` the bilinearly interpolated
    block velocities (:func:`dense_velocity`); these steps are chained frame by frame
    to the reference frame, so trajectories follow velocities that change along them.

    Parameters
    ----------
    velocity : (T, n_rows, n_cols, 2) array
        Block velocities, px/frame.
    shape : (H, W)
        Image size in pixels.
    block : int
        Block size of ``velocity`` in pixels.
    reference : int or None
        Frame whose pixel grid the positions are given in; ``None``: the middle one.

    Returns
    -------
    (T, H, W, 2) ndarray of float32
        Positions (row, column) in px; outside the image for content that enters or
        leaves it. Frame ``reference`` holds its own pixel grid.
    """
    velocity = np.asarray(velocity, dtype=np.float32)
    T = velocity.shape[0]
    reference = T // 2 if reference is None else check_int("reference", reference, low=0, high=T - 1)
    H, W = shape
    v = dense_velocity(velocity, shape, block=block)
    pixels = torch.stack(torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")).float()
    scale = torch.tensor([2.0 / max(H - 1, 1), 2.0 / max(W - 1, 1)]).view(2, 1, 1)
    # Positions are chained through the displacement from the pixel grid, which is smooth
    # and so interpolates (and extends past the edges) better than the positions themselves.
    displacement = torch.zeros(T, 2, H, W)

    def at(field: torch.Tensor, where: torch.Tensor) -> torch.Tensor:
        grid = (where * scale - 1.0).flip(0).permute(1, 2, 0)[None]
        return F.grid_sample(field[None], grid, mode="bilinear", padding_mode="border", align_corners=True)[0]

    for t in range(reference + 1, T):
        previous = pixels - v[t]
        displacement[t] = previous - pixels + at(displacement[t - 1], previous)
    for t in range(reference - 1, -1, -1):
        following = pixels + v[t + 1]
        displacement[t] = following - pixels + at(displacement[t + 1], following)
    return (pixels + displacement).permute(0, 2, 3, 1).numpy()
