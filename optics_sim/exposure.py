"""The exposure timeline of one shot: which DMD frame is shown when, in sub-steps.

The DMD shows frame k of the animation during ``[k / frame_rate, (k + 1) / frame_rate)``
(time 0 is the animation start). The sensor integrates from ``exposure_start_s`` to
``exposure_end_s``, which may begin before and end after the animation; the DMD is
dark outside it. While a frame is shown the galvo keeps sweeping; the render engines
sample the time of every ray within a step, so the sweep is motion blur and one step
per frame is exact for them (``substeps = 1``). ``substeps = "auto"`` cuts each frame
into sub-steps short enough that the image moves less than ``max_step_px`` sensor
pixels within one, ``ceil(|shear_px_per_frame| / max_step_px)``, for a renderer that
holds the galvo still within a step. This module deals in seconds only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from physics._validate import ParameterError, check_int, check_positive

from .config import require_derived

DARK_FRAME = -1


@dataclass(frozen=True)
class ExposureConfig:
    """Timing of one shot.

    Parameters
    ----------
    frame_rate_hz : float
        DMD pattern rate (the paper displays its animations at 10 kHz).
    n_frames : int or None
        Number of animation frames T. None: the run's ``mask.T``, set by the bench
        setup (:func:`optics_sim.bench.setup.effective_setup`).
    exposure_start_s : float
        Exposure start relative to the animation start in seconds (negative: before).
    exposure_end_s : float or None
        Exposure end relative to the animation start; None means the end of the
        animation, ``n_frames / frame_rate_hz``.
    substeps : int or "auto"
        Sub-steps per full DMD frame (1: the render engines blur the sweep within a
        step themselves), or ``"auto"`` to choose them from the shear per frame (see
        :func:`substeps_for_shear`).
    max_step_px : float
        Largest image motion within one sub-step, in sensor pixels, for ``"auto"``.
    """

    frame_rate_hz: float = 10_000.0
    n_frames: int | None = None
    exposure_start_s: float = 0.0
    exposure_end_s: float | None = None
    substeps: int | str = 1
    max_step_px: float = 0.25

    def __post_init__(self):
        check_positive("frame_rate_hz", self.frame_rate_hz)
        for name in ("exposure_start_s", "exposure_end_s"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ParameterError(name, value, "must be a finite time in seconds")
        if self.substeps != "auto":
            check_int("substeps", self.substeps, low=1)
        check_positive("max_step_px", self.max_step_px)
        if self.n_frames is None:
            return  # the checks against the animation wait for T (a bench setup sets it)
        check_int("n_frames", self.n_frames, low=1)
        start, end = self.exposure_start_s, self.end_s
        if end <= start:
            raise ParameterError(
                "exposure_end_s",
                self.exposure_end_s,
                f"the exposure must have positive duration: end > start = {start} s",
            )
        if end <= 0.0 or start >= self.animation_s:
            raise ParameterError(
                "exposure_start_s",
                (start, end),
                f"the exposure [{start}, {end}] s misses the animation [0, {self.animation_s}] s",
            )

    @property
    def frame_period_s(self) -> float:
        """Duration of one DMD frame in seconds."""
        return 1.0 / self.frame_rate_hz

    @property
    def frames(self) -> int:
        """``n_frames``, which must be set (or derived from ``mask.T``)."""
        return require_derived("exposure.n_frames", self.n_frames, "mask.T")

    @property
    def animation_s(self) -> float:
        """Duration of the animation in seconds."""
        return self.frames / self.frame_rate_hz

    @property
    def end_s(self) -> float:
        """Exposure end in seconds (``exposure_end_s`` or the animation end)."""
        return self.animation_s if self.exposure_end_s is None else float(self.exposure_end_s)

    @property
    def exposure_s(self) -> float:
        """Exposure duration in seconds."""
        return self.end_s - self.exposure_start_s


class TimeStep(NamedTuple):
    """One step of the timeline: times in seconds, DMD frame (-1 dark), weight in frame periods."""

    t_start_s: float
    t_end_s: float
    frame: int
    weight: float


@dataclass(frozen=True)
class Timeline:
    """The time steps of one exposure, as arrays of length S.

    Attributes
    ----------
    t_start_s, t_end_s : (S,) float64
        Step boundaries in seconds relative to the animation start.
    frame : (S,) int64
        DMD frame shown during the step, ``-1`` (:data:`DARK_FRAME`) when the DMD
        is dark (before or after the animation).
    weight : (S,) float64
        Step duration in DMD frame periods, so that the steps of a fully exposed
        frame sum to 1 and an exposure of exactly the animation reproduces the
        unit frame weights of the ideal model (eq. 1). Multiply by
        ``frame_period_s`` for seconds.
    substeps : int
        Sub-steps per full frame that were used.
    frame_period_s : float
        Duration of one DMD frame in seconds.
    """

    t_start_s: np.ndarray
    t_end_s: np.ndarray
    frame: np.ndarray
    weight: np.ndarray
    substeps: int
    frame_period_s: float

    def __len__(self) -> int:
        return self.frame.size

    def __iter__(self):
        for step in zip(self.t_start_s, self.t_end_s, self.frame, self.weight, strict=True):
            yield TimeStep(float(step[0]), float(step[1]), int(step[2]), float(step[3]))

    @property
    def t_mid_s(self) -> np.ndarray:
        """Step mid-times in seconds (where the galvo angle is evaluated)."""
        return 0.5 * (self.t_start_s + self.t_end_s)

    @property
    def lit(self) -> np.ndarray:
        """Boolean mask of the steps during which a DMD frame is shown."""
        return self.frame != DARK_FRAME


def substeps_for_shear(shear_px_per_frame: float, max_step_px: float = 0.25) -> int:
    """Sub-steps per frame so the image moves at most ``max_step_px`` pixels per sub-step.

    Parameters
    ----------
    shear_px_per_frame : float
        Image motion on the sensor per DMD frame, in sensor pixels (sign ignored).
    max_step_px : float
        Largest allowed motion within a sub-step, in sensor pixels.

    Returns
    -------
    int
        ``max(1, ceil(|shear_px_per_frame| / max_step_px))``.
    """
    shear = abs(float(shear_px_per_frame))
    if not math.isfinite(shear):
        raise ParameterError("shear_px_per_frame", shear_px_per_frame, "must be a finite number of pixels")
    max_step_px = check_positive("max_step_px", max_step_px)
    # The small tolerance keeps an exact multiple (1.31 / 0.25 * 0.25) from rounding up.
    return max(1, math.ceil(shear / max_step_px - 1e-9))


def build_timeline(config: ExposureConfig, *, shear_px_per_frame: float | None = None) -> Timeline:
    """Return the time steps of an exposure.

    Frames fully inside the exposure get ``substeps`` equal steps; a frame cut by
    the exposure start or end gets ``ceil(substeps * visible fraction)`` equal steps
    over its visible part. Dark intervals before and after the animation are one
    step each (no light reaches the sensor, but their time counts for the dark signal).

    Parameters
    ----------
    config : ExposureConfig
        The timing.
    shear_px_per_frame : float, optional
        Shear per frame in sensor pixels; required when ``config.substeps == "auto"``.

    Returns
    -------
    Timeline
    """
    if config.substeps == "auto":
        if shear_px_per_frame is None:
            raise ParameterError("shear_px_per_frame", None, "required when ExposureConfig.substeps is 'auto'")
        substeps = substeps_for_shear(shear_px_per_frame, config.max_step_px)
    else:
        substeps = int(config.substeps)
    period = config.frame_period_s
    start, end = config.exposure_start_s, config.end_s
    edges, frames = [], []
    if start < 0.0:
        edges.append(np.array([start, 0.0]))
        frames.append(np.array([DARK_FRAME]))
    first = max(0, int(math.floor(start / period)))
    last = min(config.frames - 1, int(math.ceil(end / period)) - 1)
    for k in range(first, last + 1):
        lo, hi = max(start, k * period), min(end, (k + 1) * period)
        if hi - lo <= 1e-9 * period:  # rounding slivers at frame boundaries
            continue
        n = max(1, math.ceil(substeps * (hi - lo) / period - 1e-9))
        edges.append(np.linspace(lo, hi, n + 1))
        frames.append(np.full(n, k))
    if end > config.animation_s:
        edges.append(np.array([config.animation_s, end]))
        frames.append(np.array([DARK_FRAME]))
    t_start = np.concatenate([e[:-1] for e in edges])
    t_end = np.concatenate([e[1:] for e in edges])
    return Timeline(
        t_start,
        t_end,
        np.concatenate(frames).astype(np.int64),
        (t_end - t_start) / period,
        substeps,
        period,
    )
