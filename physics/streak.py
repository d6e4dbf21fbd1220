"""The ideal discrete COSUP forward model (eq. 1) as a linear operator.

``y = sum_k shift_k(x_k * C)``: frame k of the video, multiplied by the coded
aperture C, moves ``k * shear_px`` columns to the right on the sensor. Works on numpy
arrays and on torch tensors (differentiable) alike; the adjoint is exact, and eq. 6
(the expansion of the measurement into the data cube) gives each open pixel its sensor
pixel's value over ``A 1`` (the mean of the samples sharing it, weighted by the mask).
"""

from __future__ import annotations

import numpy as np

from ._validate import ParameterError, check_array, check_int, check_mask
from .operator import ForwardOperator, check_expand_options, check_keep, is_numpy, like
from .samples import Samples


class StreakOperator(ForwardOperator):
    """Eq. 1 with mask ``C`` (H, W), ``T`` frames and a shear of ``shear_px`` columns per frame.

    Parameters
    ----------
    mask : (H, W) array
        Coded aperture transmission (binary or grey, >= 0).
    T : int
        Number of frames.
    shear_px : int
        Columns moved per frame (the paper: 1).
    pixel_weight : (H, W') array, optional
        Response of each sensor pixel (>= 0; 0: a dead or held-out pixel); default 1.

    Notes
    -----
    Shapes: video ``(T, H, W)``; measurement ``(H, W + (T - 1) * shear_px)``.
    """

    def __init__(self, mask, T: int, shear_px: int = 1, *, pixel_weight=None):
        self.mask = mask = check_mask(mask)
        self.T = check_int("T", T, low=1)
        self.shear_px = check_int("shear_px", shear_px, low=0)
        H, W = mask.shape
        self.video_shape = (self.T, H, W)
        self.measurement_shape = (H, W + (self.T - 1) * self.shear_px)
        self.pixel_weight = None
        if pixel_weight is not None:
            weight = check_array("pixel_weight", pixel_weight, ndim=2).astype(np.float32)
            if weight.shape != self.measurement_shape or weight.min(initial=0.0) < 0:
                raise ParameterError("pixel_weight", weight, f"weights >= 0 of shape {self.measurement_shape}")
            self.pixel_weight = weight

    def _forward(self, x):
        C = like(self.mask, x)
        W = self.mask.shape[1]
        if is_numpy(x):
            y = np.zeros(self.measurement_shape, dtype=x.dtype if x.dtype.kind == "f" else np.float32)
        else:
            y = x.new_zeros(self.measurement_shape)
        for k in range(self.T):
            a = k * self.shear_px
            y[:, a : a + W] = y[:, a : a + W] + x[k] * C
        return y if self.pixel_weight is None else y * like(self.pixel_weight, y)

    def _adjoint(self, y):
        if self.pixel_weight is not None:
            y = y * like(self.pixel_weight, y)
        C = like(self.mask, y)
        slices = [window * C for window in self._windows(y)]
        if is_numpy(y):
            return np.stack(slices)
        import torch

        return torch.stack(slices)

    def _windows(self, image) -> list:
        """The (rows, W) column window of a measurement-shaped ``image`` that each frame lands on."""
        W = self.mask.shape[1]
        return [image[:, k * self.shear_px : k * self.shear_px + W] for k in range(self.T)]

    def expand(self, y, *, damp="auto", temporal=0.0, iterations=60) -> Samples:
        """Eq. 6: the samples of the data cube that the measurement holds.

        Each open sample gets ``y / (A 1)`` at its sensor pixel: for a non-multiplexed mask
        this is exactly the scene value at the sample (eq. 6 for a binary mask); where
        several samples share a pixel (random masks) each gets the value that, shared by
        all, explains the pixel: their mean weighted by the mask's transmissions. The
        options of :meth:`ForwardOperator.expand` (its damping) are checked as there, so
        that a method can pass them to any operator, and have nothing to act on here.
        """
        y = self.check_measurement(y)
        check_expand_options(damp, temporal, iterations)
        white = np.asarray(self.forward(np.ones(self.video_shape, np.float32)))
        ratio = np.divide(y, white, out=np.zeros(y.shape, np.float32), where=white > 0)
        known = self.known()
        values = np.stack(self._windows(ratio))
        return Samples(values=np.where(known, values, 0.0).astype(np.float32), known=known)

    def subset(self, keep) -> StreakOperator:
        """Eq. 1 through the pixels where ``keep`` is true (their weights times ``keep``), exactly."""
        keep = check_keep(keep, self.measurement_shape)
        weight = keep if self.pixel_weight is None else keep * self.pixel_weight
        return StreakOperator(self.mask, self.T, self.shear_px, pixel_weight=weight)
