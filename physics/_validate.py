"""Checks at the public boundary; every error names the parameter, its value and what is allowed.

The one copy for every package of the toolkit (``physics``, ``scenes``, ``reconstruct``,
``optics_sim``): :class:`ParameterError` is what a command line catches and prints as
one line.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Iterable

import numpy as np


class ParameterError(ValueError):
    """A parameter has a value outside what is allowed: the toolkit's one error for bad input.

    A ``ValueError`` whose message is one line, ``"{name}={value} is not allowed: {allowed}"``,
    raised before any computation; the command line prints it as such (exit status 2).

    Attributes
    ----------
    name : str
        The parameter, by its dotted configuration name where it has one (``noise.sigma``).
    value
        The value given.
    allowed : str
        What is allowed instead.
    """

    def __init__(self, name: str, value, allowed: str):
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"{name}={_short(value)} is not allowed: {allowed}")


def _short(value) -> str:
    if isinstance(value, np.ndarray):
        return f"<array shape {value.shape} dtype {value.dtype}>"
    if hasattr(value, "__fspath__"):
        return repr(str(value))  # whole: a file the reader has to find
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _number(name: str, value) -> float:
    """``value`` as a float; text and bools are not numbers (a switch or a quoted value is a mistake)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ParameterError(name, value, "expected a number")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "expected a number") from None


def check_positive(name: str, value, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float if it is finite and > 0 (>= 0 with ``allow_zero``)."""
    number = _number(name, value)
    ok = number >= 0 if allow_zero else number > 0
    if not (math.isfinite(number) and ok):
        raise ParameterError(name, value, "must be a finite number " + (">= 0" if allow_zero else "> 0"))
    return number


def check_int(name: str, value, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int within ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ParameterError(name, value, "expected an integer")
    value = int(value)
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"[{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]"
        raise ParameterError(name, value, f"must be an integer in {bounds}")
    return value


def check_range(name: str, value, low: float = -math.inf, high: float = math.inf) -> float:
    """Return ``value`` as a finite float within the closed interval ``[low, high]``."""
    number = _number(name, value)
    if not (math.isfinite(number) and low <= number <= high):
        if math.isinf(low) and math.isinf(high):
            raise ParameterError(name, value, "must be a finite number")
        raise ParameterError(name, value, f"must be a finite number in [{low}, {high}]")
    return number


def check_choice(name: str, value, allowed: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``allowed``."""
    allowed = tuple(allowed)
    if value not in allowed:
        raise ParameterError(name, value, "must be one of " + ", ".join(map(repr, allowed)))
    return value


def check_array(name: str, array, *, ndim: int | tuple[int, ...], finite: bool = True) -> np.ndarray:
    """Return ``array`` as a numpy array with the given number of dimensions and finite values."""
    array = np.asarray(array)
    dims = (ndim,) if isinstance(ndim, int) else tuple(ndim)
    if array.ndim not in dims:
        raise ParameterError(name, array, f"expected {' or '.join(map(str, dims))} dimensions, got {array.ndim}")
    if finite and array.dtype.kind in "fc" and not np.all(np.isfinite(array)):
        raise ParameterError(name, array, "contains NaN or Inf values")
    return array


def check_mask(mask) -> np.ndarray:
    """Return a coded aperture ``mask`` (H, W) as float32: finite, transmissions in [0, 1], at least one open pixel."""
    mask = check_array("mask", mask, ndim=2).astype(np.float32)
    if mask.min(initial=0.0) < 0:
        raise ParameterError("mask", mask, "transmission must be >= 0")
    if mask.max(initial=0.0) > 1:
        # a 0/255 image taken as transmissions made every measurement 255 times a video's
        raise ParameterError("mask", f"values up to {float(mask.max()):g}", "transmissions in [0, 1] (an 8-bit "
                             "image: divide it by 255)")
    if not mask.any():
        raise ParameterError("mask", mask, "at least one open pixel (> 0): a closed mask measures nothing")
    return mask


def parse_size(name: str, text) -> tuple[int, int]:
    """Parse ``"256x256"`` (rows x columns), an int, or a pair into ``(H, W)``."""
    if isinstance(text, (tuple, list)) and len(text) == 2:
        return check_int(name, text[0], low=1), check_int(name, text[1], low=1)
    if isinstance(text, (int, np.integer)):
        size = check_int(name, text, low=1)
        return size, size
    parts = str(text).lower().replace("*", "x").split("x")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        raise ParameterError(name, text, "expected HxW such as 256x256") from None
    if len(values) == 1:
        values = values * 2
    if len(values) != 2 or min(values) < 1:
        raise ParameterError(name, text, "expected HxW with positive integers such as 256x256")
    return values[0], values[1]


def keyword_options(func: Callable, *, exclude: Iterable[str] = ()) -> dict:
    """The options of ``func``: its keyword-only parameters (less ``exclude``) and their defaults."""
    skip = set(exclude)
    return {p.name: p.default for p in inspect.signature(func).parameters.values()
            if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name not in skip}


def check_known_options(owner: str, options: dict, allowed: dict, *, prefix: str) -> dict:
    """Return ``options`` if every one is in ``allowed`` (names and defaults, :func:`keyword_options`), with a
    bool for each switch, else a ParameterError naming the first other as ``prefix.key``.

    ``owner`` names what takes them in the message (e.g. ``"method 'gaptv'"``).
    """
    for key, value in options.items():
        if key not in allowed:
            takes = ", ".join(sorted(allowed)) or "no options"
            raise ParameterError(f"{prefix}.{key}", value, f"not an option of {owner}, which takes {takes}")
        # A switch given as text ('false', 'maybe') would be read as true.
        if isinstance(allowed[key], bool) and not isinstance(value, (bool, np.bool_)):
            raise ParameterError(f"{prefix}.{key}", value, "true or false")
    return options
