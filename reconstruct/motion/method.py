"""The ``'motion'`` method: motion-compensated interpolation of the expanded samples."""

from __future__ import annotations

import time

from ..registry import Reconstruction
from .compensation import check_motion_options, motion_compensated_interpolation
from .matching import MOTION


def motion(
    y,
    operator,
    *,
    passes: int = 1,
    block: int = MOTION["block"],
    max_speed: float = MOTION["max_speed"],
    step: float = MOTION["step"],
    reach: int = MOTION["reach"],
    window: int = MOTION["window"],
    sigma: float | None = None,
) -> Reconstruction:
    """Motion-compensated interpolation of the expanded samples.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``expand``.
    passes : int
        See :func:`motion_compensated_interpolation`.
    block : int
        Block size (px); see :func:`motion_compensated_interpolation`.
    max_speed : float
        Fastest candidate velocity (px/frame).
    step : float
        Step of the candidate velocities (px/frame).
    reach : int
        Neighbouring frames matched on either side.
    window : int
        Frames whose velocities are smoothed together.
    sigma : float or None
        See :func:`motion_compensated_interpolation` (px).

    Returns
    -------
    Reconstruction
        ``video`` (T, H, W); ``info``: ``seconds``, ``velocity`` (the block velocities,
        px/frame, (T, n_rows, n_cols, 2)).
    """
    start = time.perf_counter()
    y = operator.check_measurement(y)
    options = check_motion_options(passes=passes, block=block, max_speed=max_speed, step=step, reach=reach,
                                   window=window, sigma=sigma)
    video, velocity = motion_compensated_interpolation(operator.expand(y), **options)
    return Reconstruction(video, {"seconds": time.perf_counter() - start, "velocity": velocity})
