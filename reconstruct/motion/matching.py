"""Block matching of the expanded samples against a dense estimate: a velocity per block and frame."""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from physics._validate import ParameterError, check_int, check_positive

#: The most candidate velocities a block is matched against (a 161 x 161 grid).
MAX_CANDIDATES = 161**2


def check_velocity_grid(max_speed: float, step: float) -> tuple[float, float]:
    """``(max_speed, step)`` if their grid of velocities holds at most :data:`MAX_CANDIDATES`."""
    max_speed = check_positive("max_speed", max_speed)
    step = check_positive("step", step)
    if (2 * max_speed / step + 1) ** 2 > MAX_CANDIDATES:  # it tried to allocate 128 TB
        raise ParameterError("max_speed", max_speed, f"at most {MAX_CANDIDATES} candidate velocities: "
                             f"(2 max_speed / step + 1)^2 with step = {step:g}")
    return max_speed, step


def candidate_velocities(max_speed: float, step: float) -> torch.Tensor:
    """All velocities ``(v_r, v_c)`` on a grid of ``step`` within +-``max_speed`` px/frame, (C, 2)."""
    max_speed, step = check_velocity_grid(max_speed, step)
    axis = torch.arange(-max_speed, max_speed + step / 2, step, dtype=torch.float32)
    return torch.stack(torch.meshgrid(axis, axis, indexing="ij"), dim=-1).reshape(-1, 2)


def frame_samples(samples) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per frame: the sampled pixels (N_t, 2) as (row, column) and their values (N_t,)."""
    out = []
    for values, known in zip(samples.values, samples.known, strict=True):
        rows, cols = np.nonzero(known)
        out.append((np.column_stack([rows, cols]).astype(np.float32), values[rows, cols].astype(np.float32)))
    return out


MOTION = {"block": 16, "max_speed": 4.0, "step": 0.5, "reach": 3, "window": 3}
"""The motion estimate's defaults, every function's and method's that takes them: block (px),
max_speed and step (px/frame), reach and window (frames)."""


def block_index(points: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Block row and column (int64) of each pixel (row, column) of ``points`` (N, 2)."""
    blocks = points.astype(np.int64) // block
    return blocks[:, 0], blocks[:, 1]


def block_grid(shape: tuple[int, int], block: int) -> tuple[int, int]:
    """Blocks per column and per row that cover an image of ``shape`` (H, W)."""
    return -(-shape[0] // block), -(-shape[1] // block)


def estimate_motion(
    samples,
    estimate: np.ndarray,
    *,
    block: int = MOTION["block"],
    max_speed: float = MOTION["max_speed"],
    step: float = MOTION["step"],
    reach: int = MOTION["reach"],
    window: int = MOTION["window"],
    refine_reach: int | None = None,
    subpixel: bool = False,
) -> np.ndarray:
    """Block-wise velocity of every frame by matching its samples against moved neighbours.

    For frame ``t``, block ``b`` and candidate velocity ``v`` the cost is
    ``sum |x_t(p) - e_{t-k}(p - v k)|`` over the samples ``p`` of ``t`` in ``b`` and the
    frames ``t - k``, ``0 < |k| <= reach``, where ``e`` is the dense ``estimate``
    (bilinear between pixels); costs are summed over the ``window`` frames on either
    side (motion changes slowly) and the cheapest candidate wins.

    With ``refine_reach``, the winner is then refined among itself and its neighbouring
    candidates (one ``step`` away on either axis) by the cost over the frames up to
    ``refine_reach`` away: an error in the velocity moves the match by ``k`` times that
    error in frame ``t - k``, so distant frames measure the velocity more precisely,
    while the short ``reach`` keeps the search itself to frames over which the velocity
    stays nearly constant. With ``subpixel``, a parabola through the (refined) cost at the
    winner and its two neighbours on each axis places the velocity between candidates;
    blocks matched as static keep zero velocity (a sub-pixel bias would make them drift
    along trajectories chained over many frames).

    Parameters
    ----------
    samples : Samples
        ``values``, ``known`` (T, H, W): the expanded measurement.
    estimate : (T, H, W) array
        Dense estimate of the video (e.g. its per-frame interpolation).
    block : int
        Block size in pixels (>= 1).
    max_speed : float
        Candidate velocities: a grid of ``step`` within +-``max_speed`` px/frame.
    step : float
        The grid's step (px/frame).
    reach : int
        Neighbouring frames matched on either side (>= 1).
    window : int
        Frames on either side whose costs are pooled (>= 0).
    refine_reach : int or None
        Frames on either side used to refine the winner (>= ``reach``); ``None``: no
        refinement.
    subpixel : bool
        Place the velocity between candidates by a parabola through the costs.

    Returns
    -------
    (T, ceil(H / block), ceil(W / block), 2) ndarray of float32
        Velocity (rows, columns) in px/frame.
    """
    block = check_int("block", block, low=1)
    reach = check_int("reach", reach, low=1)
    window = check_int("window", window, low=0)
    refine_reach = reach if refine_reach is None else check_int("refine_reach", refine_reach, low=reach)
    estimate = np.asarray(estimate, dtype=np.float32)
    if estimate.shape != samples.values.shape:
        raise ValueError(f"estimate has shape {estimate.shape}; the samples have {samples.values.shape}")
    T, H, W = estimate.shape
    n_rows, n_cols = block_grid((H, W), block)
    velocities = candidate_velocities(max_speed, step)
    C = velocities.shape[0]
    dense = torch.from_numpy(estimate)[:, None]
    scale = torch.tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)])
    moves = velocities.flip(-1) * scale  # (C, 2), grid_sample's (x, y) per frame
    frames = frame_samples(samples)
    where = [torch.from_numpy(rows * n_cols + cols) for rows, cols in (block_index(p, block) for p, _ in frames)]
    shape = (T, C, n_rows * n_cols)
    with torch.no_grad():
        cost = _window_sums(_matching_costs(frames, where, dense, moves, scale, (0, reach), shape), window)
        best = cost.argmin(dim=1)  # (T, blocks)
        if refine_reach > reach:
            # only the winners' neighbours (and theirs, for the parabola) over the pooled frames are needed
            distance = _distance_to_winners(best, velocities)
            needed = _window_sums((distance <= 2.001 * step).float(), window) > 0
            far = _matching_costs(frames, where, dense, moves, scale, (reach, refine_reach), shape, needed=needed)
            cost = cost + _window_sums(far, window)
            best = torch.where(distance <= 1.001 * step, cost, torch.inf).argmin(dim=1)
        velocity = velocities[best]  # (T, blocks, 2)
        if subpixel:
            # a block matched as static stays static: it would otherwise drift along its trajectory
            moving = velocity.abs().amax(dim=-1, keepdim=True) > 0
            flat = cost.permute(1, 0, 2).reshape(C, -1)
            offset = _parabola_offset(flat, best.reshape(-1)).view(velocity.shape)
            velocity = velocity + step * offset * moving
    return velocity.reshape(T, n_rows, n_cols, 2).numpy()


def _matching_costs(frames, where, dense, moves, scale, distances, shape, needed=None) -> torch.Tensor:
    """Matching costs (T, C, B) of :func:`estimate_motion` over the frames ``t - k``, ``lo < |k| <= hi``.

    ``frames``: per frame the sampled pixels and values (:func:`frame_samples`);
    ``where``: their block indices; ``dense``: the estimate (T, 1, H, W); ``moves``: the
    candidates as ``grid_sample`` offsets per frame (C, 2), ``scale`` maps pixels to
    those coordinates; ``distances``: ``(lo, hi)``;
    ``needed``: (T, C, B) bool or ``None``; when given only those entries are computed
    (the others stay 0), each block's samples against its own list of candidates.
    """
    T, C, B = shape
    lo, hi = distances
    costs = torch.zeros(shape)
    # Samples in chunks of about CHUNK_ENTRIES candidate-sample pairs: at 714 x 574 a frame's
    # 13 000 samples against 289 candidates made 15-31 MB tensors per frame and offset, each
    # on fresh pages; a chunk's stay in the heap and the cache.
    chunk = max(1, CHUNK_ENTRIES // C)
    for t, ((points, values), blocks) in enumerate(zip(frames, where, strict=True)):
        if not len(points):
            continue
        base = torch.from_numpy(points).flip(-1) * scale - 1.0  # grid_sample wants (x, y) in [-1, 1]
        x = torch.from_numpy(values)
        if needed is None:
            shifts = moves[:, None]  # (C, 1, 2): every candidate for every sample
        else:
            count = needed[t].sum(dim=0)
            if not int(count.max()):
                continue
            order = torch.argsort((~needed[t]).to(torch.int8), dim=0, stable=True)[: int(count.max())]
            candidates = order[:, blocks]  # (K, N): the needed candidates first, padded with others
            valid = torch.arange(candidates.shape[0])[:, None] < count[blocks]
            shifts = moves[candidates]  # (K, N, 2)
        for start in range(0, len(points), chunk):
            part = slice(start, start + chunk)
            moved = shifts if needed is None else shifts[:, part]
            error = torch.zeros(moved.shape[0], len(x[part]))
            for k in range(max(-hi, t - T + 1), min(hi, t) + 1):  # the frames there are: reach 1e12 looped on
                if not lo < abs(k):
                    continue
                grid = torch.sub(base[None, part], moved, alpha=k)[None]  # (1, C or K, n, 2)
                predicted = F.grid_sample(
                    dense[t - k : t - k + 1], grid, mode="bilinear", padding_mode="border", align_corners=True
                )
                error += (predicted[0, 0] - x[part]).abs_()
            if needed is None:
                costs[t].index_add_(1, blocks[part], error)
            else:
                costs[t].view(-1).index_add_(0, (candidates[:, part] * B + blocks[part]).ravel(),
                                             (error * valid[:, part]).ravel())
    return costs


#: Candidate-sample pairs per chunk of :func:`_matching_costs` (4 MB of float32 per tensor).
CHUNK_ENTRIES = 1 << 20


def _window_sums(values: torch.Tensor, window: int) -> torch.Tensor:
    """Sums of ``values`` (T, ...) over the frames within ``window`` of each frame (clipped at the ends)."""
    T = values.shape[0]
    pooled = torch.cumsum(torch.cat([torch.zeros_like(values[:1]), values]), dim=0)
    t = torch.arange(T)
    return pooled[(t + window + 1).clamp(max=T)] - pooled[(t - window).clamp(min=0)]


def _distance_to_winners(best: torch.Tensor, velocities: torch.Tensor) -> torch.Tensor:
    """Distance (T, C, B) of every candidate from the winners ``best`` (T, B): px/frame, the larger of the two axes."""
    return (velocities[:, None, None] - velocities[best]).abs().amax(dim=-1).permute(1, 0, 2)


def _parabola_offset(cost: torch.Tensor, best: torch.Tensor) -> torch.Tensor:
    """Offset (B, 2), in candidate steps within +-0.5, of the minimum of a parabola through
    the cost (C, B) of the square candidate grid (:func:`candidate_velocities`) at ``best``
    (B,) and its neighbours on each axis; 0 at the grid's edge or where the cost is not convex.
    """
    n = round(cost.shape[0] ** 0.5)
    grid = cost.reshape(n, n, -1)
    blocks = torch.arange(grid.shape[-1])
    index = torch.stack([best // n, best % n])
    offset = torch.zeros(grid.shape[-1], 2)
    for axis in (0, 1):
        around = []
        for d in (-1, 0, 1):
            shifted = index.clone()
            shifted[axis] = (shifted[axis] + d).clamp(0, n - 1)
            around.append(grid[shifted[0], shifted[1], blocks])
        below, centre, above = around
        curvature = below - 2 * centre + above
        inner = (index[axis] > 0) & (index[axis] < n - 1) & (curvature > 0)
        shift = (0.5 * (below - above) / curvature.clamp_min(1e-12)).clamp(-0.5, 0.5)
        offset[:, axis] = torch.where(inner, shift, torch.zeros_like(shift))
    return offset
