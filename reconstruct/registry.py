"""The reconstruction methods by name; each takes ``(y, operator, **options)``.

A method returns a :class:`Reconstruction`. The operator is a
:class:`physics.ForwardOperator`; methods use only its contract (``expand``,
``forward``, ``adjoint``, ``row_sums_AAt``, ...), never its internals.

The built-in methods are named here with the function that implements them and are
imported on first use, so that listing or checking a method (a command line, a
configuration) does not load torch. :func:`register_method` adds a method of one's own.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from physics._validate import ParameterError, check_choice, check_known_options, keyword_options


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

METHODS: dict[str, str | Method] = {
    "nni": "reconstruct.interpolation:nni",
    "linear": "reconstruct.interpolation:linear",
    "cubic": "reconstruct.interpolation:cubic",
    "motion": "reconstruct.motion.method:motion",
    "gaptv": "reconstruct.gaptv:gaptv",
    "inr-paper": "reconstruct.inr.paper:inr_paper",
    "inr": "reconstruct.inr.space_time:inr",
    "inr-physics": "reconstruct.inr.physics_aware:inr_physics",
    "auto": "reconstruct.auto:auto",
}
"""Method name -> the function, or ``"module:function"`` until it is first used."""


def register_method(name: str):
    """Decorator adding a reconstruction function ``fn(y, operator, *, ...)`` to :data:`METHODS`."""

    def wrap(fn: Method) -> Method:
        METHODS[name] = fn
        return fn

    return wrap


def method_names() -> list[str]:
    """The registered method names, sorted."""
    return sorted(METHODS)


def get_method(name: str) -> Method:
    """Return the method called ``name`` (importing it on first use) or raise naming the available ones."""
    check_choice("method", name, method_names())
    entry = METHODS[name]
    if isinstance(entry, str):
        module, _, attribute = entry.partition(":")
        entry = METHODS[name] = getattr(importlib.import_module(module), attribute)
    return entry


def method_options(name: str) -> dict[str, object]:
    """The options of method ``name`` (its keyword-only parameters) and their defaults."""
    return keyword_options(get_method(name))


def check_options(name: str, options: dict, *, prefix: str = "options") -> dict:
    """Return ``options`` if method ``name`` takes every one of them, with a bool for each switch, else a
    ParameterError naming the first other.

    Parameters
    ----------
    name : str
        Method name.
    options : dict
        Keyword options for the method.
    prefix : str
        Dotted prefix of the options in error messages (e.g. ``recon.options``).
    """
    return check_known_options(f"method {name!r}", options, method_options(name), prefix=prefix)


def reconstruct(y, operator, method: str = "nni", **options) -> Reconstruction:
    """Reconstruct the video behind measurement ``y`` with ``method`` (options checked first)."""
    y = np.asarray(y, dtype=np.float32)
    if not np.all(np.isfinite(y)):
        raise ParameterError("y", y, "must be finite: the measurement contains NaN or Inf values")
    check_options(method, options)
    return get_method(method)(y, operator, **options)
