"""Every forward operator of the toolkit, small, for the generic contract tests (add new ones here)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import ForwardOperator, Geometry, SensorGridOperator, StreakOperator

MISMATCH = Geometry(
    matrix=((1.31, 0.01), (-0.01, 1.305)),
    offset=(4.0, 3.5),
    shear_per_frame=(0.02, 1.31),
    footprint=(0.96, 0.96),
    diamond=True,
    psf_sigma_px=0.5,
)

#: MISMATCH with a blur that grows from 0.4 px at the top-left to 1.6 px at the bottom-right.
FIELD_BLUR = dataclasses.replace(MISMATCH, psf_sigma_field_px=((0.4, 0.7, 0.9), (0.6, 1.0, 1.3), (0.8, 1.2, 1.6)))


def ring_kernels(grid=(2, 3), radius: int = 3, shift: float = 0.3) -> tuple:
    """Measured-looking kernels (``Geometry.psf_kernels``): rings whose radius grows across the
    field's columns, ``shift`` px further off-centre (upwards) in each row of regions."""
    i, j = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    kernels = np.zeros((*grid, 2 * radius + 1, 2 * radius + 1))
    for a in range(grid[0]):
        for b in range(grid[1]):
            ring = np.exp(-0.5 * (np.hypot(i + shift * a, j) - 0.8 - 0.6 * b) ** 2 / 0.25)
            kernels[a, b] = ring / ring.sum()
    return tuple(map(tuple, kernels.tolist()))


#: MISMATCH blurred by measured kernels (rings, off-centre in the lower row) instead of its Gaussian.
KERNEL_BLUR = dataclasses.replace(MISMATCH, psf_kernels=ring_kernels())


class BlurredStreak(ForwardOperator):
    """Eq. 1 then a [1, 2, 1] / 4 blur along sensor columns: an operator with a non-diagonal ``A A^T``,
    built on the contract alone (its ``expand`` is the base class's least squares)."""

    def __init__(self, streak: StreakOperator):
        self.streak = streak
        self.mask, self.T = streak.mask, streak.T
        self.video_shape, self.measurement_shape = streak.video_shape, streak.measurement_shape

    @staticmethod
    def _blur(y):
        out = 0.5 * y
        out[:, 1:] = out[:, 1:] + 0.25 * y[:, :-1]
        out[:, :-1] = out[:, :-1] + 0.25 * y[:, 1:]
        return out

    def _forward(self, x):
        return self._blur(self.streak.forward(x))

    def _adjoint(self, y):
        return self.streak.adjoint(self._blur(y))  # the blur is symmetric


class NumpyBlurredStreak(BlurredStreak):
    """:class:`BlurredStreak` written for numpy arrays only (scipy's filter): torch reaches it through the base
    class (``backends``)."""

    backends = ("numpy",)

    @staticmethod
    def _blur(y):
        from scipy.ndimage import convolve1d

        return convolve1d(y, np.array([0.25, 0.5, 0.25], y.dtype), axis=1, mode="constant")


@dataclass(frozen=True)
class Case:
    """An operator factory, whether its mask is an SPCA (non-multiplexed), its expansion error bound on a
    clean measurement, and the options that expansion takes (the least squares of the base class: no
    damping for a clean measurement)."""

    name: str
    build: Callable[[], ForwardOperator]
    spca: bool
    expand_rms: float
    expand_options: dict = field(default_factory=lambda: {"damp": 0.0, "iterations": 300})


def _spca(T: int, shape) -> np.ndarray:
    return make_mask(MaskConfig("spca", T), shape).mask


def _grey_random(T: int, shape) -> np.ndarray:
    rng = np.random.default_rng(4)
    return make_mask(MaskConfig("random", T, seed=1), shape).mask * rng.uniform(0.5, 1.0, shape).astype(np.float32)


def _sensor_grid(mask: np.ndarray, T: int, geometry: Geometry, sensor_shape, **options) -> SensorGridOperator:
    gain = np.random.default_rng(5).uniform(0.8, 1.2, sensor_shape).astype(np.float32)
    return SensorGridOperator(mask, T, geometry, sensor_shape, gain=gain, **options)


def _keep(operator: ForwardOperator, fraction: float = 0.15, seed: int = 7) -> np.ndarray:
    """A random tenth-or-so of the measurement pixels held out."""
    return np.random.default_rng(seed).random(operator.measurement_shape) >= fraction


CASES = [
    Case("streak-spca", lambda: StreakOperator(_spca(6, (10, 12)), 6), True, 1e-6, {}),
    Case("streak-grey-random-shear-2", lambda: StreakOperator(_grey_random(5, (9, 11)), 5, shear_px=2), False, 0.0,
         {}),
    Case("sensor-grid-mismatch-blur-gain", lambda: _sensor_grid(_spca(4, (12, 12)), 4, MISMATCH, (24, 30)), True,
         1e-5),
    Case("sensor-grid-field-blur", lambda: _sensor_grid(_spca(4, (12, 12)), 4, FIELD_BLUR, (24, 30)), True, 1e-4),
    Case("sensor-grid-kernels", lambda: _sensor_grid(_spca(4, (12, 12)), 4, KERNEL_BLUR, (24, 30)), True, 1e-4),
    Case(
        "sensor-grid-integer",
        lambda: SensorGridOperator(_spca(4, (8, 9)), 4, Geometry(((1, 0), (0, 1)), (0, -0.5), (0, 1)), (8, 12),
                                   supersample=1, time_samples=1),
        True,
        1e-6,
    ),
    Case("blurred-streak", lambda: BlurredStreak(StreakOperator(_spca(4, (8, 10)), 4)), True, 1e-5),
    Case("blurred-streak-numpy-only", lambda: NumpyBlurredStreak(StreakOperator(_spca(4, (8, 10)), 4)), True, 1e-5),
    Case("streak-spca-subset", lambda: (lambda op: op.subset(_keep(op)))(StreakOperator(_spca(6, (10, 12)), 6)),
         True, 1e-6, {}),
    Case("sensor-grid-subset",
         lambda: (lambda op: op.subset(_keep(op)))(_sensor_grid(_spca(4, (12, 12)), 4, MISMATCH, (24, 30))), True,
         1e-4),
    # held-out pixels leave some voxels only weakly determined through the blur: not exact
    Case("blurred-streak-subset",
         lambda: (lambda op: op.subset(_keep(op)))(BlurredStreak(StreakOperator(_spca(4, (8, 10)), 4))), True, 2e-2),
]
