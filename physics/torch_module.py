"""Any :class:`~physics.ForwardOperator` as a batched ``torch.nn.Module``.

Deep-learning code (unrolled networks, deepinv-style physics, training loops) passes
batches ``(B, C, T, H, W)``; the operators take one video ``(T, H, W)``. The module
applies the operator to every ``(b, c)`` video and stacks the results, differentiable
through the operator's torch path.
"""

from __future__ import annotations

import torch

from ._validate import ParameterError
from .operator import ForwardOperator


class OperatorModule(torch.nn.Module):
    """``forward``: videos ``(B, C, T, H, W)`` -> measurements ``(B, C, rows, cols)``; ``adjoint`` back.

    Parameters
    ----------
    operator : ForwardOperator
        The ideal eq. 1 model or the calibrated sensor-grid model (any subclass).

    Notes
    -----
    The batch is a loop over ``B * C`` operator calls (each a sparse or shifted-sum
    product); gradients flow to the input. The operator holds no trainable parameters.
    """

    def __init__(self, operator: ForwardOperator):
        super().__init__()
        if not isinstance(operator, ForwardOperator):
            raise ParameterError("operator", operator, "a physics.ForwardOperator")
        self.operator = operator

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._batched("x", x, self.operator.video_shape, self.operator.forward)

    def adjoint(self, y: torch.Tensor) -> torch.Tensor:
        """``A^T`` per batch entry: measurements ``(B, C, rows, cols)`` -> videos ``(B, C, T, H, W)``."""
        return self._batched("y", y, self.operator.measurement_shape, self.operator.adjoint)

    @staticmethod
    def _batched(name: str, array, shape: tuple[int, ...], apply) -> torch.Tensor:
        want = f"(B, C, {', '.join(map(str, shape))})"
        if not isinstance(array, torch.Tensor):
            raise ParameterError(name, f"a {type(array).__name__}", f"a torch tensor of shape {want} "
                                 "(torch.from_numpy for an array)")
        if array.ndim != 2 + len(shape) or tuple(array.shape[2:]) != shape or 0 in array.shape[:2]:
            raise ParameterError(name, tuple(array.shape), f"a torch tensor of shape {want}, B and C at least 1")
        batch, channels = array.shape[:2]
        flat = array.reshape(batch * channels, *shape)
        out = torch.stack([apply(item) for item in flat])
        return out.reshape(batch, channels, *out.shape[1:])
