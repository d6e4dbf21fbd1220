"""The toolkit's fast space-time INR (method ``'inr'``), tuned for a CPU, motion-aware.

A SIREN of 4 hidden layers x 256 (the paper's size) with a lower first-layer frequency
(``omega_0 = 20``: the samples of one frame are ~sqrt(T) pixels apart, so the field
must stay smooth in space between them), bfloat16 hidden layers, Adam on minibatches of
2048 samples (within a time budget many small steps beat few large ones), the learning
rate decaying from 5e-4 to 5e-5 over the budget, L1 loss.

Its input is not the voxel grid but motion-compensated coordinates
(:mod:`reconstruct.inr.coordinates`). The measurements that chose these settings are in
``docs/reconstruction.md``.
"""

from __future__ import annotations

from ..registry import Reconstruction
from .coordinates import motion_input
from .fitting import reconstruct_from_samples
from .siren import SPACE_TIME_MODEL


def inr(
    y,
    operator,
    *,
    time_budget_s: float | None = 30.0,
    iterations: int = 100_000,
    motion: bool = True,
    time_scale: float = 0.1,
    motion_passes: int = 2,
    batch_size: int = 2048,
    lr: float = 5e-4,
    lr_final: float = 5e-5,
    bf16: bool = True,
    seed: int = 0,
    threads: int | None = None,
    device: str = "auto",
    progress: bool | None = None,
) -> Reconstruction:
    """Reconstruct with the fast space-time SIREN.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``expand``.
    time_budget_s : float or None
        Training budget in seconds (> 0); ``None``: run ``iterations`` steps. With a
        budget the learning-rate schedule follows elapsed time, so only runs with
        ``time_budget_s=None`` repeat bit for bit.
    iterations : int
        Maximum number of Adam steps.
    motion : bool
        Motion-compensated coordinates (:func:`reconstruct.inr.coordinates.motion_coordinates`); ``False``: the
        voxel grid ``(t, r, c)``.
    time_scale, motion_passes
        See :func:`reconstruct.inr.coordinates.motion_coordinates` (its ``time_scale`` and ``passes``).
    batch_size : int
        Samples per step.
    lr, lr_final : float
        Initial and final learning rate (geometric decay).
    bf16 : bool
        bfloat16 autocast on the hidden layers.
    seed : int
    threads : int or None
        Torch CPU threads (``None``: as set).
    device : {'auto', 'cpu', 'cuda'}
    progress : bool or None

    Returns
    -------
    Reconstruction
        See :func:`reconstruct.inr.fitting.reconstruct_from_samples`; the motion estimate's time
        is ``info['coordinate_seconds']``, outside the training budget.
    """
    return reconstruct_from_samples(
        y,
        operator,
        model={**SPACE_TIME_MODEL, "bf16": bf16},
        lr=lr,
        lr_final=lr_final,
        iterations=iterations,
        time_budget_s=time_budget_s,
        batch_size=batch_size,
        loss="l1",
        seed=seed,
        threads=threads,
        device=device,
        progress=progress,
        desc="inr",
        coordinates=motion_input(motion, time_scale, motion_passes),
    )
