"""Motion-compensated interpolation: moving content carries its samples across frames.

With an SPCA every frame is sampled at the same ~1/T of the pixels, so per-frame
interpolation cannot use the other frames at all. Content that moves does carry
information across frames: a sample taken at pixel ``p`` in frame ``s`` of content
moving at ``v`` pixels per frame shows the same content at ``p + v (t - s)`` in frame
``t``. Here ``v`` is estimated per block of pixels and frame by block matching the
samples of each frame against a dense estimate of its neighbouring frames, and each
frame is then interpolated (normalised convolution) from its own samples plus the
samples of the ``reach`` frames on either side moved along that motion. Static content
(``v = 0``) gains nothing and loses nothing.

Velocities are in pixels per frame, ``(rows, columns)``.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch.nn import functional as F

from optics_sim._validate import check_int, check_positive

from .interpolation import scattered_interpolation
from .progress import check_measurement
from .registry import Reconstruction, register_method


def candidate_velocities(max_speed: float, step: float) -> torch.Tensor:
    """All velocities ``(v_r, v_c)`` on a grid of ``step`` within +-``max_speed`` px/frame, (C, 2)."""
    max_speed = check_positive("max_speed", max_speed)
    step = check_positive("step", step)
    axis = torch.arange(-max_speed, max_speed + step / 2, step, dtype=torch.float32)
    return torch.stack(torch.meshgrid(axis, axis, indexing="ij"), dim=-1).reshape(-1, 2)


def _frame_samples(samples) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per frame: the sampled pixels (N_t, 2) as (row, column) and their values (N_t,)."""
    out = []
    for values, known in zip(samples.values, samples.known, strict=True):
        rows, cols = np.nonzero(known)
        out.append((np.column_stack([rows, cols]).astype(np.float32), values[rows, cols].astype(np.float32)))
    return out


def _blocks(points: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Block row and column (int64) of each pixel (row, column) of ``points`` (N, 2)."""
    blocks = points.astype(np.int64) // block
    return blocks[:, 0], blocks[:, 1]


def _block_grid(shape: tuple[int, int], block: int) -> tuple[int, int]:
    """Blocks per column and per row that cover an image of ``shape`` (H, W)."""
    return -(-shape[0] // block), -(-shape[1] // block)


def estimate_motion(
    samples,
    estimate: np.ndarray,
    *,
    block: int = 16,
    max_speed: float = 4.0,
    step: float = 0.5,
    reach: int = 3,
    window: int = 3,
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
    max_speed, step : float
        Candidate velocities: a grid of ``step`` within +-``max_speed`` px/frame.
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
    n_rows, n_cols = _block_grid((H, W), block)
    velocities = candidate_velocities(max_speed, step)
    C = velocities.shape[0]
    dense = torch.from_numpy(estimate)[:, None]
    scale = torch.tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)])
    moves = velocities.flip(-1) * scale  # (C, 2), grid_sample's (x, y) per frame
    frames = _frame_samples(samples)
    where = [torch.from_numpy(rows * n_cols + cols) for rows, cols in (_blocks(p, block) for p, _ in frames)]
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

    ``frames``: per frame the sampled pixels and values (:func:`_frame_samples`);
    ``where``: their block indices; ``dense``: the estimate (T, 1, H, W); ``moves``: the
    candidates as ``grid_sample`` offsets per frame (C, 2), ``scale`` maps pixels to
    those coordinates; ``distances``: ``(lo, hi)``;
    ``needed``: (T, C, B) bool or ``None``; when given only those entries are computed
    (the others stay 0), each block's samples against its own list of candidates.
    """
    T, C, B = shape
    lo, hi = distances
    costs = torch.zeros(shape)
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
        error = torch.zeros(shifts.shape[0], len(points))
        for k in range(-hi, hi + 1):
            if not lo < abs(k) or not 0 <= t - k < T:
                continue
            grid = torch.sub(base[None], shifts, alpha=k)[None]  # (1, C or K, N, 2)
            predicted = F.grid_sample(
                dense[t - k : t - k + 1], grid, mode="bilinear", padding_mode="border", align_corners=True
            )
            error += (predicted[0, 0] - x).abs_()
        if needed is None:
            costs[t].index_add_(1, blocks, error)
        else:
            costs[t].view(-1).index_add_(0, (candidates * B + blocks).ravel(), (error * valid).ravel())
    return costs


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


def _gaussian_blur(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (F, H, W) images, zero outside."""
    radius = max(1, int(3.0 * sigma + 0.5))
    x = torch.arange(-radius, radius + 1, dtype=torch.float32)
    kernel = torch.exp(-(x**2) / (2.0 * sigma**2))
    kernel = kernel / kernel.sum()
    out = F.conv2d(images[:, None], kernel.view(1, 1, -1, 1), padding=(radius, 0))
    return F.conv2d(out, kernel.view(1, 1, 1, -1), padding=(0, radius))[:, 0]


def compensated_frames(
    samples,
    velocity: np.ndarray,
    fallback: np.ndarray,
    *,
    block: int = 16,
    reach: int = 3,
    sigma: float | None = None,
    support: float = 0.02,
) -> np.ndarray:
    """Each frame from its samples and its neighbours' samples moved along ``velocity``.

    The moved samples are splatted bilinearly and normalised by their Gaussian-blurred
    weight (normalised convolution, Knutsson & Westin 1993); where that weight is low
    (no sample within a few ``sigma``) the result blends into ``fallback``.

    Parameters
    ----------
    samples : Samples
        ``values``, ``known`` (T, H, W).
    velocity : (T, n_rows, n_cols, 2) array
        Block velocities (px/frame) from :func:`estimate_motion`.
    fallback : (T, H, W) array
        Used where no sample lands nearby.
    block : int
        Block size of ``velocity`` in pixels (>= 1), as given to :func:`estimate_motion`.
    reach : int
        Neighbouring frames used on either side (>= 0).
    sigma : float or None
        Width of the normalising Gaussian, px (> 0); ``None``: the mean spacing of the
        moved samples, ``sqrt(H W / n)`` for ``n`` samples per frame.
    support : float
        Blurred weight at which the result is half samples, half ``fallback`` (> 0).

    Returns
    -------
    (T, H, W) ndarray of float32
    """
    block = check_int("block", block, low=1)
    reach = check_int("reach", reach, low=0)
    support = check_positive("support", support)
    T, H, W = samples.values.shape
    if sigma is None:
        per_frame = samples.known.sum() / T * min(2 * reach + 1, T)
        sigma = float(np.sqrt(H * W / max(per_frame, 1.0)))
    sigma = check_positive("sigma", sigma)
    velocity = np.asarray(velocity, dtype=np.float32)
    expected = (T, *_block_grid((H, W), block), 2)
    if velocity.shape != expected:
        raise ValueError(f"velocity has shape {velocity.shape}; expected {expected} for blocks of {block} px")
    fallback = np.asarray(fallback, dtype=np.float32)
    if fallback.shape != (T, H, W):
        raise ValueError(f"fallback has shape {fallback.shape}; expected {(T, H, W)}")
    frames = _frame_samples(samples)
    numerator, weight = torch.zeros(T * H * W), torch.zeros(T * H * W)
    for t in range(T):
        for s in range(max(0, t - reach), min(T, t + reach + 1)):
            points, values = frames[s]
            v = velocity[(t, *_blocks(points, block))]
            moved = torch.from_numpy(points + v * (t - s))
            x = torch.from_numpy(values)
            r0, c0 = moved[:, 0].floor(), moved[:, 1].floor()
            fr, fc = moved[:, 0] - r0, moved[:, 1] - c0
            corners = ((0, 0, (1 - fr) * (1 - fc)), (0, 1, (1 - fr) * fc), (1, 0, fr * (1 - fc)), (1, 1, fr * fc))
            for dr, dc, w in corners:
                r, c = (r0 + dr).long(), (c0 + dc).long()
                inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
                flat = (t * H * W + r * W + c)[inside]
                numerator.index_add_(0, flat, w[inside] * x[inside])
                weight.index_add_(0, flat, w[inside])
    numerator = _gaussian_blur(numerator.view(T, H, W), sigma)
    weight = _gaussian_blur(weight.view(T, H, W), sigma)
    blend = weight / (weight + support)
    video = blend * numerator / weight.clamp_min(1e-12) + (1 - blend) * torch.from_numpy(fallback)
    return video.numpy().astype(np.float32)


def dense_velocity(velocity: np.ndarray, shape: tuple[int, int], *, block: int = 16) -> torch.Tensor:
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


def trajectories(velocity: np.ndarray, shape: tuple[int, int], *, block: int = 16, reference: int | None = None):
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


def iterated_motion(
    samples,
    *,
    passes: int = 1,
    block: int = 16,
    max_speed: float = 4.0,
    step: float = 0.5,
    reach: int = 3,
    window: int = 3,
    refine_reach: int | None = None,
    subpixel: bool = False,
    sigma: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Block velocities after ``passes`` rounds of matching, each against a sharper video.

    The first round matches against the cubic interpolation, each later one against the
    previous round's :func:`compensated_frames`; the last round's video is not built.

    Parameters
    ----------
    samples : Samples
        ``values``, ``known`` (T, H, W).
    passes : int
        Rounds of :func:`estimate_motion` (>= 1).
    block, max_speed, step, reach, window, refine_reach, subpixel
        See :func:`estimate_motion`.
    sigma : float
        See :func:`compensated_frames`.

    Returns
    -------
    velocity : (T, n_rows, n_cols, 2) ndarray of float32
        The last round's block velocities, px/frame.
    cubic : (T, H, W) ndarray of float32
        The cubic interpolation of the samples (the first round's reference).
    """
    passes = check_int("passes", passes, low=1)
    cubic = scattered_interpolation(samples, "cubic")
    options = {
        "block": block,
        "max_speed": max_speed,
        "step": step,
        "reach": reach,
        "window": window,
        "refine_reach": refine_reach,
        "subpixel": subpixel,
    }
    velocity = estimate_motion(samples, cubic, **options)
    for _ in range(passes - 1):
        video = compensated_frames(samples, velocity, cubic, block=block, reach=reach, sigma=sigma)
        velocity = estimate_motion(samples, video, **options)
    return velocity, cubic


def motion_compensated_interpolation(
    samples,
    *,
    passes: int = 1,
    block: int = 16,
    max_speed: float = 4.0,
    step: float = 0.5,
    reach: int = 3,
    window: int = 3,
    sigma: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Alternate motion estimation and compensated interpolation, from the cubic interpolation.

    Parameters
    ----------
    samples : Samples
        ``values``, ``known`` (T, H, W).
    passes : int
        Rounds of :func:`estimate_motion` then :func:`compensated_frames` (>= 1), see
        :func:`iterated_motion`; the cubic interpolation also fills where no sample lands.
    block, max_speed, step, reach, window
        See :func:`estimate_motion`.
    sigma : float
        See :func:`compensated_frames`.

    Returns
    -------
    video : (T, H, W) ndarray of float32
    velocity : (T, n_rows, n_cols, 2) ndarray of float32
        The last round's block velocities, px/frame.
    """
    options = {"block": block, "reach": reach, "sigma": sigma}
    velocity, cubic = iterated_motion(samples, passes=passes, max_speed=max_speed, step=step, window=window, **options)
    return compensated_frames(samples, velocity, cubic, **options), velocity


@register_method("motion")
def motion(
    y,
    operator,
    *,
    passes: int = 1,
    block: int = 16,
    max_speed: float = 4.0,
    step: float = 0.5,
    reach: int = 3,
    window: int = 3,
    sigma: float | None = None,
) -> Reconstruction:
    """Motion-compensated interpolation of the expanded samples.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``expand``.
    passes, block, max_speed, step, reach, window, sigma
        See :func:`motion_compensated_interpolation` (block and sigma in px,
        max_speed and step in px/frame, reach and window in frames).

    Returns
    -------
    Reconstruction
        ``video`` (T, H, W); ``info``: ``seconds``, ``velocity`` (the block velocities,
        px/frame, (T, n_rows, n_cols, 2)).
    """
    start = time.perf_counter()
    y = check_measurement(y, operator)
    video, velocity = motion_compensated_interpolation(
        operator.expand(y),
        passes=passes,
        block=block,
        max_speed=max_speed,
        step=step,
        reach=reach,
        window=window,
        sigma=sigma,
    )
    return Reconstruction(video, {"seconds": time.perf_counter() - start, "velocity": velocity})
