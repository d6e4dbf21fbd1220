"""The ideal discrete COSUP forward model (eq. 1) as a linear operator.

``y = sum_k shift_k(x_k * C)``: frame k of the video, multiplied by the coded
aperture C, moves ``k * shear_px`` columns to the right on the sensor. Works on numpy
arrays and on torch tensors (differentiable) alike; the adjoint is exact, and eq. 6
(the expansion of the measurement into the data cube) is the adjoint restricted to
the open pixels, divided by the number of samples that share each sensor pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import ParameterError, check_array, check_int


def _zeros_like(ref, shape):
    if isinstance(ref, np.ndarray):
        return np.zeros(shape, dtype=ref.dtype if ref.dtype.kind == "f" else np.float32)
    return ref.new_zeros(shape)


def _as_mask(mask, like):
    if isinstance(like, np.ndarray):
        return mask
    import torch

    return torch.as_tensor(mask, dtype=like.dtype, device=like.device)


@dataclass(frozen=True)
class Samples:
    """Known samples of the data cube recovered from a measurement.

    Attributes
    ----------
    values : (T, H, W) ndarray of float32
        Sample values where ``known``; 0 elsewhere.
    known : (T, H, W) ndarray of bool
        Where the data cube was sampled.
    """

    values: np.ndarray
    known: np.ndarray

    @property
    def static_pattern(self) -> bool:
        """True when every frame is sampled at the same pixels (an SPCA on the DMD grid)."""
        return bool(np.all(self.known == self.known[:1]))


class StreakOperator:
    """Eq. 1 with mask ``C`` (H, W), ``T`` frames and a shear of ``shear_px`` columns per frame.

    Parameters
    ----------
    mask : (H, W) array
        Coded aperture transmission (binary or grey, >= 0).
    T : int
        Number of frames.
    shear_px : int
        Columns moved per frame (the paper: 1).

    Notes
    -----
    Shapes: video ``(T, H, W)``; measurement ``(H, W + (T - 1) * shear_px)``.
    """

    def __init__(self, mask, T: int, shear_px: int = 1):
        mask = check_array("mask", mask, ndim=2).astype(np.float32)
        if mask.min(initial=0.0) < 0:
            raise ParameterError("mask", mask, "transmission must be >= 0")
        self.mask = mask
        self.T = check_int("T", T, low=1)
        self.shear_px = check_int("shear_px", shear_px, low=0)
        H, W = mask.shape
        self.video_shape = (self.T, H, W)
        self.measurement_shape = (H, W + (self.T - 1) * self.shear_px)

    def _check(self, name, array, shape):
        if tuple(array.shape) != tuple(shape):
            raise ParameterError(name, tuple(array.shape), f"expected shape {tuple(shape)} for this operator")

    def forward(self, x):
        """Measurement of video ``x`` (T, H, W) -> (H, W + (T - 1) * shear_px)."""
        self._check("x", x, self.video_shape)
        C = _as_mask(self.mask, x)
        W = self.mask.shape[1]
        y = _zeros_like(x, self.measurement_shape)
        for k in range(self.T):
            a = k * self.shear_px
            y[:, a : a + W] = y[:, a : a + W] + x[k] * C
        return y

    def adjoint(self, y):
        """Adjoint: ``x_k = C * y[:, k s : k s + W]``; (H, W') -> (T, H, W)."""
        self._check("y", y, self.measurement_shape)
        C = _as_mask(self.mask, y)
        W = self.mask.shape[1]
        slices = [y[:, k * self.shear_px : k * self.shear_px + W] * C for k in range(self.T)]
        if isinstance(y, np.ndarray):
            return np.stack(slices)
        import torch

        return torch.stack(slices)

    def diag_AAt(self) -> np.ndarray:
        """Diagonal of A A^T on the sensor grid: ``sum_k shift_k(C^2)``, shape (H, W')."""
        W = self.mask.shape[1]
        d = np.zeros(self.measurement_shape, np.float32)
        for k in range(self.T):
            d[:, k * self.shear_px : k * self.shear_px + W] += self.mask**2
        return d

    def expand(self, y) -> Samples:
        """Eq. 6: the samples of the data cube that the measurement holds.

        Returns ``A^T (y / diag(A A^T))`` on the open pixels: for a non-multiplexed mask
        this is exactly the scene value at each sample (eq. 6 for a binary mask); where
        several samples share a sensor pixel (random masks) each gets their mean.
        """
        y = check_array("y", y, ndim=2)
        self._check("y", y, self.measurement_shape)
        weight = self.diag_AAt()
        normalised = np.divide(y, weight, out=np.zeros(y.shape, np.float32), where=weight > 0)
        known = np.broadcast_to(self.mask > 0, self.video_shape).copy()
        return Samples(values=self.adjoint(normalised.astype(np.float32)), known=known)
