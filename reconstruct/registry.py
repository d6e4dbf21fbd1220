"""The reconstruction methods by name; each takes ``(y, operator, **options)``.

A method returns a :class:`Reconstruction`. The operator is a
:class:`physics.ForwardOperator`; methods use only its contract (``expand``,
``forward``, ``adjoint``, ``row_sums_AAt``, ...), never its internals.

The built-in methods are named here with the function that implements them and are
imported on first use, so that listing or checking a method (a command line, a
configuration) does not load torch. :func:`register_method` adds a method of one's own.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from physics._validate import ParameterError, check_choice, check_known_options, keyword_options
from physics.noise import lit_pixels
from physics.operator import ForwardOperator


@dataclass
class Reconstruction:
    """A reconstructed video and what it cost.

    Attributes
    ----------
    video : (T, H, W) ndarray of float32
        In scene units (the video in [0, 1] behind the measurement; not clipped).
    info : dict
        Method-specific figures; every method reports ``seconds`` (all it did, wall
        clock); iterative ones ``final_loss``, ``iterations``, ``stopped_by``,
        ``train_seconds`` and ``inference_seconds``; :func:`reconstruct` adds
        ``scene_scale``.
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


def register_method(name: str, *, replace: bool = False):
    """Decorator adding a reconstruction function ``fn(y, operator, *, ...)`` to :data:`METHODS`
    (``replace``: also where ``name`` is taken, a built-in's included)."""
    if name in METHODS and not replace:
        raise ParameterError("name", name, "a method name not yet taken (or replace=True); taken: "
                             + ", ".join(method_names()))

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
        _BUILT_IN.add(entry)
    return entry


_BUILT_IN: set[Method] = set()
"""The built-in methods loaded so far: they check every option before they first use the
operator (tests/reconstruct/test_recon_errors.py), so :func:`check_options` may probe them;
a method of one's own is not run to check its options."""


def method_options(name: str) -> dict[str, object]:
    """The options of method ``name`` (its keyword-only parameters) and their defaults."""
    return keyword_options(get_method(name))


def check_options(name: str, options: dict, *, prefix: str = "options") -> dict:
    """Return ``options`` if method ``name`` takes every one of them with an allowed value, else a
    ParameterError naming the first other as ``prefix.key``, before any data exists.

    The names (and a bool for each switch) are checked against the method's signature;
    the values of a built-in method's options by running it on a probe operator that
    stops it at its first use of the operator, so every check it makes before it computes
    runs here, and a bad value is refused before a render or a study's first point, not
    after. A registered method of one's own is not run here: its values are checked when
    it runs.

    Parameters
    ----------
    name : str
        Method name.
    options : dict
        Keyword options for the method.
    prefix : str
        Dotted prefix of the options in error messages (e.g. ``recon.options``).
    """
    check_known_options(f"method {name!r}", options, method_options(name), prefix=prefix)
    if get_method(name) not in _BUILT_IN:
        return options
    probe = _Probe()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            get_method(name)(np.zeros(probe.measurement_shape, np.float32), probe, **options)
    except ParameterError as err:
        key = re.split(r"[.\[]", err.name, maxsplit=1)[0]
        if key in options:
            raise ParameterError(err.name if err.name.startswith(prefix) else f"{prefix}.{err.name}", err.value,
                                 err.allowed) from None
    except Exception:  # noqa: BLE001 - the probe's own limits (its size, its type), not the options'
        pass
    return options


class _ProbeUsed(Exception):
    """A method used the probe operator: the checks of its options are behind it."""


class _Probe(ForwardOperator):
    """A 4 x 4, T = 2 operator that stops a method at its first use of it (:func:`check_options`)."""

    def __init__(self):
        self.mask = np.ones((4, 4), np.float32)
        self.T = 2
        self.video_shape = (2, 4, 4)
        self.measurement_shape = (4, 5)

    def _stop(self, *args, **kwargs):
        raise _ProbeUsed

    _forward = _adjoint = expand = subset = _stop


#: The most a measurement's mean over its lit pixels may be of a white scene's (1 everywhere)
#: through its operator (:func:`check_scene_units`): a video in [0, 1] gives at most 1, and
#: noise averages out over the pixels (a per-pixel bound refused Poisson noise of 0.3
#: photons per unit, whose pixels read several times their mean).
SCENE_UNITS_MAX = 1.5

#: The least that mean may be (:func:`check_scene_units`): a black scene's noise averages to
#: about 0 over the lit pixels; a negative measurement (a sign error) was reconstructed as a
#: negative video without a word.
SCENE_UNITS_MIN = -0.05

#: How many standard errors of that mean (the lit pixels' spread) below 0 a measurement must
#: also be to be refused: a black scene's heavy noise on a small frame averaged below -0.05
#: in a quarter of the draws.
NEGATIVE_SIGMAS = 5.0


#: The 99th percentile of ``y / (A 1)`` over the lit pixels below which :func:`reconstruct`
#: scales a measurement up to it (:func:`scene_level`): the methods' settings are absolute
#: (a TV weight, the INRs' learning rate and output range), so a dim measurement (a
#: scene at 0.1 % of white: GAP-TV -9.6 dB, ``inr`` -15.5 dB) was over-regularised. Every
#: scene of the suite and the CACTI videos has it at 0.48 or more and is taken as it is.
DIM_LEVEL = 0.4


def scene_level(y: np.ndarray, operator) -> tuple[float, float]:
    """How bright measurement ``y`` is against a white scene (1 everywhere) through ``operator``.

    Returns
    -------
    (mean, peak) : (float, float)
        Over the pixels a white scene lights (:func:`physics.noise.lit_pixels`, as the
        expansion's noise estimate takes them): the sum of ``y`` over that of the white
        scene's, and the 99th percentile of their ratio; (0, 0) where nothing is lit.
    """
    mean, peak, _ = _lit_level(y, operator)
    return mean, peak


def _lit_level(y: np.ndarray, operator) -> tuple[float, float, float]:
    """:func:`scene_level`'s mean and peak, and the mean's standard error (from the spread of
    the lit pixels' values)."""
    white = np.asarray(operator.forward(np.ones(operator.video_shape, np.float32)), np.float64)
    lit = lit_pixels(white)
    if not lit.any():
        return 0.0, 0.0, 0.0
    values, weights = y[lit].astype(np.float64), white[lit]
    mean = float(values.sum() / weights.sum())
    error = float(values.std() * np.sqrt(values.size) / weights.sum())
    return mean, float(np.percentile(values / weights, 99)), error


class DivergedError(ParameterError):
    """A method's fit diverged with the options it was given (a NaN video, a loss no longer
    finite): ``auto`` scores such a candidate as losing, where any other error is the caller's."""


def check_scene_units(y: np.ndarray, operator) -> float:
    """Refuse a measurement that cannot be of a video in [0, 1] through ``operator``; return its peak level.

    The methods' settings (TV weights, the INRs' output range, the expansion's damping
    against a scene contrast) are for scene units; a measurement in DN or photoelectrons
    gave flat videos or diverging fits without an error. The mean of :func:`scene_level`
    must be within :data:`SCENE_UNITS_MIN` and :data:`SCENE_UNITS_MAX`; its peak is returned.
    """
    mean, peak, error = _lit_level(y, operator)
    if mean < min(SCENE_UNITS_MIN, -NEGATIVE_SIGMAS * error):  # beyond a black scene's noise
        raise ParameterError("y", f"{mean:.3g} times what a white scene gives through the operator (mean where it "
                             "is lit)", f"a measurement in scene units (of a video in [0, 1]: at least "
                             f"{SCENE_UNITS_MIN:g} times, a black scene's noise); a negative one is of a sign "
                             "error or a dark frame subtracted twice")
    if mean > SCENE_UNITS_MAX:
        raise ParameterError("y", f"{mean:.3g} times what a white scene gives through the operator (mean where it "
                             "is lit)", f"a measurement in scene units (of a video in [0, 1]: at most "
                             f"{SCENE_UNITS_MAX:g} times); divide y by its full scale")
    return peak


def _unscale(info: dict, scale: float) -> dict:
    """``info`` with its held-out errors (of the scaled measurement) in the measurement's own units."""
    out = {}
    for key, value in info.items():
        if key == "holdout_rmse":
            value = value / scale
        elif key == "holdout" and isinstance(value, list):
            value = [_unscale(entry, scale) if isinstance(entry, dict) else entry for entry in value]
        out[key] = value
    return out


def reconstruct(y, operator, method: str = "nni", **options) -> Reconstruction:
    """Reconstruct the video behind measurement ``y`` with ``method`` (their names checked first; each
    method checks their values before it computes).

    ``y`` is in scene units: the measurement of a video in [0, 1] (:func:`check_scene_units`).
    A dim one (the 99th percentile of its lit pixels below :data:`DIM_LEVEL` of a white
    scene's) is reconstructed scaled up to that level and the video scaled back, so that
    the result does not depend on how dim it is (``info["scene_scale"]``, 1 when not
    scaled; held-out errors are reported in ``y``'s units). Calling a method's function
    directly skips both.

    Parameters
    ----------
    y : (rows, cols) array or torch tensor
        The measurement, of ``operator.measurement_shape``, real and finite.
    operator : physics.ForwardOperator
        The forward model the measurement was taken through.
    method : str
        A registered method (:func:`method_names`; ``'auto'`` chooses among them).
    **options
        The method's own options (:func:`method_options`).

    Returns
    -------
    Reconstruction
        ``video`` (T, H, W) float32 and the method's ``info``.

    Raises
    ------
    ParameterError
        A bad measurement, operator, method name or option, named, before any compute.
    DivergedError
        The method's fit diverged with these options (a NaN video, a loss that grew).
    """
    if not all(hasattr(operator, name) for name in ("forward", "adjoint", "measurement_shape", "video_shape")):
        raise ParameterError("operator", type(operator).__name__, "a forward operator (physics.ForwardOperator: "
                             "forward, adjoint, measurement_shape, video_shape)")
    y = np.asarray(y.detach().cpu() if hasattr(y, "detach") else y)
    if y.dtype.kind not in "biuf":  # a complex y lost its imaginary part with only a warning
        raise ParameterError("y", f"dtype {y.dtype}", "a real measurement (integer or float)")
    if not np.all(np.isfinite(y)):
        raise ParameterError("y", y, "must be finite: the measurement contains NaN or Inf values")
    largest = float(np.abs(y).max()) if y.size else 0.0
    if largest > float(np.finfo(np.float32).max):
        raise ParameterError("y", f"peak {largest:.3g}", "values within float32's range (3.4e38)")
    given, y = y, y.astype(np.float32)
    check_known_options(f"method {method!r}", options, method_options(method), prefix="options")
    scale = 1.0
    if y.shape == tuple(operator.measurement_shape):  # else the method names the shapes
        peak = check_scene_units(y, operator)
        if 0 < peak < DIM_LEVEL:
            scale = DIM_LEVEL / peak
    from .progress import torch_defaults

    with torch_defaults():
        # in float64, from the values given: a dim y's scale may pass float32's top, its values its subnormals
        scaled = (given.astype(np.float64) * scale).astype(np.float32) if scale != 1 else y
        result = get_method(method)(scaled, operator, **options)
    if not np.all(np.isfinite(result.video)):
        raise DivergedError("method", method, f"a method whose fit converges with these options ({options}): "
                             "its video holds NaN or Inf values")
    if scale == 1:
        return dataclasses.replace(result, info={**result.info, "scene_scale": 1.0})
    return dataclasses.replace(result, video=(result.video.astype(np.float64) / scale).astype(np.float32),
                               info={**_unscale(result.info, scale), "scene_scale": scale})
