"""Checks at the public boundary of :mod:`scenes`.

``scenes`` is the bottom layer and imports nothing of the other packages, so it keeps
its own error class; messages follow the project style: the parameter, its value and
what is allowed.
"""

from __future__ import annotations

import math

import numpy as np


class SceneError(ValueError):
    """A scene parameter, or the content of a video file, is not allowed."""

    def __init__(self, name: str, value, allowed: str):
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"{name}={_short(value)} is not allowed: {allowed}")


def _short(value) -> str:
    if isinstance(value, np.ndarray):
        return f"<array shape {value.shape} dtype {value.dtype}>"
    text = repr(str(value)) if hasattr(value, "__fspath__") else repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def check_int(name: str, value, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int within ``[low, high]`` (either bound optional)."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise SceneError(name, value, "expected an integer")
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"[{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]"
        raise SceneError(name, value, f"must be an integer in {bounds}")
    return int(value)


def check_number(name: str, value, *, low: float = -math.inf, high: float = math.inf) -> float:
    """Return ``value`` as a finite float within ``[low, high]``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise SceneError(name, value, "expected a number") from None
    if not (math.isfinite(number) and low <= number <= high):
        raise SceneError(name, value, f"must be a finite number in [{low}, {high}]")
    return number


def parse_size(name: str, size) -> tuple[int, int]:
    """Return ``(H, W)`` from a pair, one int (square) or text such as ``"256x128"``."""
    if isinstance(size, str):
        parts = size.lower().replace("*", "x").split("x")
        try:
            size = tuple(int(p) for p in parts)
        except ValueError:
            raise SceneError(name, size, "expected HxW such as 256x256") from None
        if len(size) == 1:
            size = size * 2
    elif isinstance(size, (int, np.integer)) and not isinstance(size, bool):
        size = (size, size)
    if not isinstance(size, (tuple, list)) or len(size) != 2:
        raise SceneError(name, size, "expected (H, W), an int, or text such as '256x256'")
    try:
        return check_int(name, size[0], low=1), check_int(name, size[1], low=1)
    except SceneError:
        raise SceneError(name, size, "expected two positive integers (H, W)") from None
