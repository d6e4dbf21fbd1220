"""The paper's INR as published (eqs. 7-8): a SIREN fitted to the expanded samples with L1.

Two settings from the paper: ``'simulation'`` (4 hidden layers x 256, lr 5e-4, 1500
iterations) and ``'experimental'`` (2 x 128, lr 1e-4, 800 iterations). The published
runs are full-batch on a GPU; on this 2-core CPU 1500 full-batch iterations at 256 x
256 x 31 take about 30 minutes, hence ``time_budget_s`` and ``batch_size``.
"""

from __future__ import annotations

from physics._validate import check_choice

from ..registry import Reconstruction
from .fitting import reconstruct_from_samples

SETTINGS = {
    "simulation": {"model": {"hidden": 256, "layers": 4}, "lr": 5e-4, "iterations": 1500},
    "experimental": {"model": {"hidden": 128, "layers": 2}, "lr": 1e-4, "iterations": 800},
}


def inr_paper(
    y,
    operator,
    *,
    setting: str = "simulation",
    iterations: int | None = None,
    time_budget_s: float | None = None,
    batch_size: int | None = None,
    seed: int = 0,
    threads: int | None = None,
    device: str = "auto",
    progress: bool | None = None,
) -> Reconstruction:
    """Reconstruct with the paper's INR.

    Parameters
    ----------
    y : (H, W') array
        Measurement.
    operator
        Forward model with ``expand``.
    setting : {'simulation', 'experimental'}
        Network size, learning rate and iteration count of the paper.
    iterations : int or None
        Override the setting's iteration count.
    time_budget_s : float or None
        Stop training after this many seconds (> 0).
    batch_size : int or None
        Samples per step; ``None``: full batch (the paper).
    seed : int
    threads : int or None
        Torch CPU threads (``None``: as set).
    device : {'auto', 'cpu', 'cuda'}
    progress : bool or None

    Returns
    -------
    Reconstruction
        See :func:`reconstruct.inr.fitting.reconstruct_from_samples`; ``info['setting']``.
    """
    chosen = SETTINGS[check_choice("setting", setting, tuple(SETTINGS))]
    result = reconstruct_from_samples(
        y,
        operator,
        model={**chosen["model"], "omega_0": 30.0, "bf16": False},
        lr=chosen["lr"],
        iterations=chosen["iterations"] if iterations is None else iterations,
        time_budget_s=time_budget_s,
        batch_size=batch_size,
        loss="l1",
        seed=seed,
        threads=threads,
        device=device,
        progress=progress,
        desc="inr-paper",
    )
    result.info["setting"] = setting
    return result
