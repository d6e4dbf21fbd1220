"""The reconstruction methods by name; each takes ``(y, operator, **options)``.

A method returns a :class:`Reconstruction`. The operator is any forward model that
offers ``video_shape`` and ``expand(y)`` (and, for the iterative methods, ``forward``,
``adjoint`` on numpy and torch arrays); methods never look inside it further.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Reconstruction:
    """A reconstructed video and what it cost.

    Attributes
    ----------
    video : (T, H, W) ndarray of float32
    info : dict
        Method-specific figures; iterative methods report ``final_loss``,
        ``iterations``, ``train_seconds`` and ``inference_seconds``.
    """

    video: np.ndarray
    info: dict = field(default_factory=dict)


Method = Callable[..., Reconstruction]
METHODS: dict[str, Method] = {}


def register_method(name: str):
    """Decorator adding a reconstruction function to :data:`METHODS`."""

    def wrap(fn: Method) -> Method:
        METHODS[name] = fn
        return fn

    return wrap


def get_method(name: str) -> Method:
    """Return the method called ``name`` or raise naming the available ones."""
    if name not in METHODS:
        raise ValueError(f"method={name!r} is not allowed: must be one of " + ", ".join(map(repr, sorted(METHODS))))
    return METHODS[name]


def reconstruct(y, operator, method: str = "nni", **options) -> Reconstruction:
    """Reconstruct the video behind measurement ``y`` with ``method``."""
    y = np.asarray(y, dtype=np.float32)
    if not np.all(np.isfinite(y)):
        raise ValueError("y contains NaN or Inf values: the measurement must be finite")
    return get_method(method)(y, operator, **options)
