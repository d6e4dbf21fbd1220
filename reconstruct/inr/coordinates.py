"""The space-time INRs' input: scaled time and where each voxel's content is along the motion.

With an SPCA every frame is sampled at the same pixels, so only moving content can carry
information across frames. The network's spatial input is therefore not the pixel but
where the content seen there is in the middle frame (:func:`reconstruct.motion.trajectories`
of the block motion that :func:`reconstruct.motion.iterated_motion` finds in the samples,
refined over distant frames to sub-pixel precision because chaining it over many frames
accumulates its error; in the middle frame of each segment of at most 32 frames for
longer videos), and its time input is scaled down (``time_scale``), so the field
varies slowly along the motion and the samples of all frames fill in each other's gaps
along it. Static content keeps its pixel coordinates.
"""

from __future__ import annotations

import numpy as np
import torch

from physics._validate import check_int, check_positive

from ..motion import iterated_motion, trajectories
from ..motion.compensation import MAX_PASSES, held_out_errors
from ..motion.matching import MOTION
from .siren import axis_coordinates

# Block matching for the trajectories: costs pooled over 5 frames on either side, the
# winner within 3 frames refined by the frames up to 12 away, placed between candidates.
MATCHING = {"window": 5, "refine_reach": 12, "subpixel": True}


def motion_coordinates(
    samples, *, time_scale: float = 0.1, passes: int = 2, block: int = MOTION["block"], span: int = 32,
    check: bool = True,
) -> torch.Tensor | None:
    """The network's input for every voxel: scaled time and the position along the motion.

    With ``check``, the motion is used only where it helps the samples predict each other:
    when its compensated interpolation predicts a held-out tenth of them worse than the
    cubic interpolation does (:func:`reconstruct.motion.compensation.held_out_errors`:
    motion that block translation does not describe, or brightness that changes in
    time), the result is ``None``, the voxel grid.

    Parameters
    ----------
    samples : Samples
        ``values``, ``known`` (T, H, W).
    time_scale : float
        Half-range of the time coordinate over a video of up to ``span`` frames (> 0):
        ``time_scale * t`` with ``t`` in [-1, 1]; longer videos keep the same step per
        frame. Smaller makes the field vary more slowly along the trajectories.
    passes : int
        Rounds of motion estimation (>= 1), see :func:`reconstruct.motion.iterated_motion`
        (with the options of ``MATCHING``).
    block : int
        Block size of the motion estimate, px.
    span : int
        Longest run of frames whose trajectories are chained to one reference frame
        (>= 1); longer videos are split into equal segments, each chained to its middle
        frame, so that errors of the estimated motion do not accumulate over the whole
        video.
    check : bool
        Fall back to the voxel grid where the motion does not help (above).

    Returns
    -------
    (T * H * W, 3) tensor of float32, or None
        ``(time, r, c)`` in C order, with ``(r, c)`` the position in the reference frame
        (:func:`reconstruct.motion.trajectories`) mapped as the pixel grid to [-1, 1];
        ``None``: the voxel grid.
    """
    time_scale = check_positive("time_scale", time_scale)
    span = check_int("span", span, low=1)
    T, H, W = samples.values.shape
    velocity, _ = iterated_motion(samples, passes=passes, block=block, **MATCHING)
    if check:
        errors = held_out_errors(samples, velocity, block=block)
        if not errors["motion"] < errors["cubic"]:
            return None
    bounds = np.linspace(0, T, -(-T // span) + 1).round().astype(int)
    positions = np.concatenate(
        [trajectories(velocity[a:b], (H, W), block=block) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    )
    scale = torch.tensor([2.0 / max(H - 1, 1), 2.0 / max(W - 1, 1)])
    step = time_scale * max(1.0, (T - 1) / max(span - 1, 1))
    t = (step * axis_coordinates(T)).view(T, 1, 1, 1).expand(T, H, W, 1)
    return torch.cat([t, torch.from_numpy(positions) * scale - 1.0], dim=-1).reshape(-1, 3)


def motion_input(motion: bool, time_scale: float, motion_passes: int):
    """The ``coordinates`` callable of the INRs' ``motion`` options, checked; ``None`` for the voxel grid."""
    if not motion:
        return None
    time_scale = check_positive("time_scale", time_scale)
    motion_passes = check_int("motion_passes", motion_passes, low=1, high=MAX_PASSES)

    def coordinates(samples) -> torch.Tensor:
        return motion_coordinates(samples, time_scale=time_scale, passes=motion_passes)

    return coordinates
