"""The COSUP operator contract: forward models, their samples and the shared checks.

The bottom layer of the toolkit; it imports nothing of the other packages. ``scenes``
and ``reconstruct`` build on it, ``optics_sim`` (the physical bench) on top of all.

- :class:`ForwardOperator`: the base class (shapes, forward/adjoint on numpy and torch,
  eq. 6 ``expand``, ``row_sums_AAt``, ``support``, adjointness check);
- :class:`StreakOperator`: the ideal discrete model of eq. 1;
- :class:`SensorGridOperator` with its :class:`Geometry`: the calibrated model on the
  sensor grid (pixel mismatch, continuous sweep, blur, flat field); :func:`open_response`:
  its image of a fully open DMD (the model of a flat-field capture);
- ``physics.torch_module.OperatorModule``: any operator as a batched ``torch.nn.Module``
  (``(B, C, T, H, W)``; imported on its own, so that ``import physics`` needs no torch);
- :class:`Samples`: the known samples of the data cube;
- :class:`NoiseConfig` / :func:`add_noise`: the ideal model's measurement noise;
  :func:`estimate_noise`: the noise level of a measurement; :func:`misfit_level`: that and
  a model's own error together (the automatic damping of ``expand``);
  :func:`frame_model_error`: that error, measured on a frame of a known scene;
- :class:`ParameterError`: every bad input, naming the parameter, its value and what is allowed.

Videos are ``(T, H, W)`` (frame, row, column); the galvo shears along columns.
"""

import importlib

_EXPORTS = {
    "ParameterError": "._validate",
    "NoiseConfig": ".noise",
    "add_noise": ".noise",
    "estimate_noise": ".noise",
    "frame_model_error": ".noise",
    "misfit_level": ".noise",
    "ForwardOperator": ".operator",
    "Samples": ".samples",
    "Geometry": ".sensor_grid",
    "SensorGridOperator": ".sensor_grid",
    "open_response": ".sensor_grid",
    "StreakOperator": ".streak",
}
"""Where each public name lives; imported on first use, so that a command line that only
validates its arguments does not load scipy's sparse matrices."""


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_EXPORTS})


__all__ = [
    "ForwardOperator",
    "Geometry",
    "NoiseConfig",
    "ParameterError",
    "Samples",
    "SensorGridOperator",
    "StreakOperator",
    "add_noise",
    "estimate_noise",
    "frame_model_error",
    "misfit_level",
    "open_response",
]
