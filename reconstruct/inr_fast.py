"""The toolkit's fast space-time INR (method ``'inr'``), tuned for a CPU.

A SIREN of 4 hidden layers x 256 (the paper's size) on ``(t, r, c)`` with a lower
first-layer frequency (``omega_0 = 20``: the samples of one frame are ~sqrt(T) pixels
apart, so the field must stay smooth in space between them), bfloat16 hidden layers,
Adam on minibatches of 2048 samples (within a time budget many small steps beat few
large ones), the learning rate decaying from 5e-4 to 5e-5 over the budget, L1 loss.
With an SPCA every frame is sampled at the same pixels, so anything gained over
per-frame interpolation comes from the shared space-time field letting moving content
carry samples across frames; the measurements that chose these settings are in
``docs/reconstruction.md``.
"""

from __future__ import annotations

from .inr import reconstruct_from_samples
from .registry import Reconstruction, register_method

MODEL = {"hidden": 256, "layers": 4, "omega_0": 20.0, "omega_hidden": 30.0}


@register_method("inr")
def inr(
    y,
    operator,
    *,
    time_budget_s: float | None = 30.0,
    iterations: int = 100_000,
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
        See :func:`reconstruct.inr.reconstruct_from_samples`.
    """
    return reconstruct_from_samples(
        y,
        operator,
        model={**MODEL, "bf16": bf16},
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
    )
