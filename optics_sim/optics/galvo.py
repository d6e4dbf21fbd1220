"""The galvanometer fold mirror at the Fourier plane of relay 2, and its drive (time -> angle).

The mirror folds the axis by 90 degrees (45 degrees nominal incidence). A drive
angle ``theta`` rotates it about the axis normal to the fold plane, which turns
the reflected beam by ``2 theta`` and moves the image on the sensor by about
``2 f4 theta`` towards +u (docs/architecture.md). :meth:`GalvoConfig.angle_at`
works on numpy arrays and on Dr.Jit arrays alike, so the render can evaluate the
drive per ray inside its kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from physics._validate import ParameterError, check_choice, check_int, check_positive, check_range

from ..config import require_derived

_JITTER_TONES = 8


def _sin(x):
    if type(x).__module__.startswith("drjit"):
        import drjit as dr

        return dr.sin(x)
    return np.sin(x)


@dataclass(frozen=True)
class GalvoConfig:
    """The fold mirror and its drive.

    Parameters
    ----------
    mirror_diameter_mm : float
        Diameter of the (round) mirror; rays landing outside are clipped. Seen along the
        beam it is an ellipse, its axis in the fold plane shortened by cos(fold_deg): a
        mirror small enough to be the relay's stop (the default 30 mm is not) narrows the
        NA along the sweep (:attr:`optics_sim.optics.tracer.RelayTracer.working_na_sweep`),
        which the Airy diffraction model follows (a 5 mm mirror: the traced bundle's NA
        0.0235 along the sweep and 0.0327 across it; the Airy pattern had taken 0.0334 for
        both). The pixel-integrated kernels of ``optics-sim optics`` (``psf.json``) keep
        the round NA.
    fold_deg : float
        Nominal angle of incidence on the mirror (degrees); 45 folds the axis by 90.
    drive : {'linear', 'sinusoidal'}
        ``'linear'``: a constant-speed ramp from ``-span/2`` to ``+span/2`` over
        ``duration_s``; ``'sinusoidal'``: the central ``sine_duty`` fraction of a
        sine half-period spanning the same angles.
    span_rad : float or None
        Mechanical angle swept during the exposure (rad). None: derived by the bench
        setup from ``camera.shear_dmd_px_per_frame`` and the exposure
        (:func:`optics_sim.bench.setup.effective_setup`).
    duration_s : float or None
        Duration of the sweep (s). None: the exposure's duration.
    start_s : float or None
        Time the sweep starts (s), relative to the animation start like every time of the
        exposure (:mod:`optics_sim.exposure`). None: the exposure's start, so the sweep
        spans the exposure whenever it begins. On the bench, ``span_rad``, ``duration_s``
        and ``start_s`` follow from the exposure and ``camera.shear_dmd_px_per_frame``
        (:func:`optics_sim.bench.setup.effective_setup`), and a value set must agree with
        them; ``delay_s`` starts the sweep later than the exposure (a trigger's timing error).
    delay_s : float
        How much later than the camera's exposure the sweep starts (s; negative: earlier),
        a systematic trigger delay that the bench's calibration captures share. The drive
        runs on beyond its nominal window as it does for those captures, so a linear ramp
        only shifts the streak (which the calibration measures); the sinusoidal drive puts
        the exposure off its sine's centre, so the frames' steps differ from one end of the
        exposure to the other. At most a quarter of the exposure, and no more than
        ``camera.margin_px`` of shift on the sensor (checked by the bench setup).
    sine_duty : float
        Fraction of the sine half-period used by the sinusoidal drive, in (0, 1].
    nonlinearity : float
        Quadratic bow: the angle gets ``nonlinearity * span/2 * (1 - x^2)`` added,
        ``x = 2 t / duration - 1``, so the end points stay fixed; in [-0.5, 0.5], where the
        sweep still runs one way.
    jitter_rad : float
        RMS of a smooth random angle error (rad, at most 0.2 as the span), a sum of 8 sinusoids up to
        ``jitter_max_hz`` with phases drawn from ``jitter_seed``.
    jitter_max_hz : float
        Highest jitter frequency (Hz).
    jitter_seed : int
        Seed of the jitter's frequencies and phases.
    jitter_repeats : bool
        Whether the jitter repeats from sweep to sweep (a servo's response to the same
        ramp) or is drawn anew for each (vibration, position noise; the default). A lab's
        calibration captures and mask frames are other sweeps than its shot: drawn anew,
        they see the jitter of ``jitter_seed + 1`` and ``+ 2``
        (:meth:`optics_sim.bench.camera.BenchCamera.other_sweep`), so neither can absorb
        the shot's own.
    reflectance : float
        Reflectance of the mirror's coating at the LED band. The default 0.975 is a
        protected-silver figure for the green at 45 degrees (*assumed*; galvo mirrors
        are commonly silver-coated).
    """

    mirror_diameter_mm: float = 30.0
    fold_deg: float = 45.0
    drive: Literal["linear", "sinusoidal"] = "linear"
    span_rad: float | None = None
    duration_s: float | None = None
    start_s: float | None = None
    delay_s: float = 0.0
    sine_duty: float = 0.5
    nonlinearity: float = 0.0
    jitter_rad: float = 0.0
    jitter_max_hz: float = 20.0e3
    jitter_seed: int = 0
    jitter_repeats: bool = False
    reflectance: float = 0.975

    def __post_init__(self):
        check_positive("galvo.mirror_diameter_mm", self.mirror_diameter_mm)
        check_range("galvo.fold_deg", self.fold_deg, 10.0, 80.0)
        check_choice("galvo.drive", self.drive, ("linear", "sinusoidal"))
        if self.span_rad is not None:
            check_range("galvo.span_rad", self.span_rad, 0.0, 0.2)
        if self.duration_s is not None:
            check_positive("galvo.duration_s", self.duration_s)
        if self.start_s is not None and not (isinstance(self.start_s, (int, float)) and math.isfinite(self.start_s)):
            raise ParameterError("galvo.start_s", self.start_s, "a finite time in seconds")
        check_range("galvo.delay_s", self.delay_s)
        check_range("galvo.sine_duty", self.sine_duty, 1e-3, 1.0)
        if not -0.5 <= self.nonlinearity <= 0.5:
            # The angle's rate is proportional to 1 - 2 nonlinearity x: beyond 0.5 it changes sign.
            raise ParameterError("galvo.nonlinearity", self.nonlinearity,
                                 "in [-0.5, 0.5]: beyond it the sweep turns back before its end")
        check_range("galvo.jitter_rad", self.jitter_rad, 0.0, 0.2)
        check_positive("galvo.jitter_max_hz", self.jitter_max_hz)
        check_int("galvo.jitter_seed", self.jitter_seed, low=0)
        if not isinstance(self.jitter_repeats, bool):
            raise ParameterError("galvo.jitter_repeats", self.jitter_repeats, "true or false")
        check_range("galvo.reflectance", self.reflectance, 0.0, 1.0)

    def _sweep(self) -> tuple[float, float]:
        """``(span_rad, duration_s)``, which a drive needs set."""
        return (require_derived("galvo.span_rad", self.span_rad, "camera.shear_dmd_px_per_frame and the exposure"),
                require_derived("galvo.duration_s", self.duration_s, "the exposure"))

    @property
    def start(self) -> float:
        """``start_s``, which a drive needs set (the bench setup derives it from the exposure)."""
        return require_derived("galvo.start_s", self.start_s, "exposure.exposure_start_s")

    @property
    def speed_rad_per_s(self) -> float:
        """Mean angular speed of the sweep (rad/s)."""
        span, duration = self._sweep()
        return span / duration

    def _jitter_tones(self):
        rng = np.random.default_rng(self.jitter_seed)
        freq = rng.uniform(0.05, 1.0, _JITTER_TONES) * self.jitter_max_hz
        phase = rng.uniform(0.0, 2.0 * math.pi, _JITTER_TONES)
        # Each tone has RMS a / sqrt 2; together they give jitter_rad.
        amp = self.jitter_rad * math.sqrt(2.0 / _JITTER_TONES)
        return freq, phase, amp

    def angle_at(self, t_s):
        """Drive angle (rad) at time ``t_s`` (s).

        Parameters
        ----------
        t_s : float, numpy array or Dr.Jit Float
            Time in seconds relative to the animation start (the exposure's time base),
            nominally in ``[start_s, start_s + duration_s]``.

        Returns
        -------
        Same type as ``t_s``: the mirror's rotation from its nominal position (rad).
        """
        span, duration = self._sweep()
        if not type(t_s).__module__.startswith("drjit"):
            t_s = np.asarray(t_s, dtype=float)
        t_s = t_s - self.start  # the drive's own time, 0 at the sweep's start
        half = 0.5 * span
        x = t_s * (2.0 / duration) - 1.0
        if self.drive == "linear":
            angle = half * x
        else:
            a = 0.5 * math.pi * self.sine_duty
            angle = (half / math.sin(a)) * _sin(x * a)
        if self.nonlinearity:
            angle = angle + (self.nonlinearity * half) * (1.0 - x * x)
        if self.jitter_rad:
            freq, phase, amp = self._jitter_tones()
            for f, p in zip(freq, phase, strict=True):
                angle = angle + amp * _sin(t_s * float(2.0 * math.pi * f) + float(p))
        return angle
