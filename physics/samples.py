"""The known samples of the data cube that a measurement holds (eq. 6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
