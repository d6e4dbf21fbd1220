"""The toolkit's fast space-time INR (method ``'inr'``), tuned for a CPU, motion-aware.

A SIREN of 4 hidden layers x 256 (the paper's size) with a lower first-layer frequency
(``omega_0 = 20``: the samples of one frame are ~sqrt(T) pixels apart, so the field
must stay smooth in space between them), bfloat16 hidden layers, Adam on minibatches of
2048 samples (for a given CPU time many small steps beat few large ones), the learning
rate decaying from 5e-4 to 5e-5 over the run, L1 loss; optionally times a learned gain
per frame (``frame_gain``, :class:`~reconstruct.inr.siren.FrameGain`). The default 2400 steps are what
a 30 s budget bought on an idle 2-core CPU (2358-2529 on the CACTI videos at T = 31,
measured); counted in steps, the result depends on the seed only, not on the machine's
load.

Its input is not the voxel grid but motion-compensated coordinates
(:mod:`reconstruct.inr.coordinates`). The measurements that chose these settings are in
``docs/reconstruction.md``.
"""

from __future__ import annotations

from ..registry import Reconstruction
from .coordinates import motion_input
from .fitting import final_rate, reconstruct_from_samples
from .siren import SPACE_TIME_MODEL


def inr(
    y,
    operator,
    *,
    iterations: int = 2400,
    time_budget_s: float | None = None,
    motion: bool = True,
    time_scale: float = 0.1,
    motion_passes: int = 2,
    frame_gain: bool = False,
    residual: bool = True,
    batch_size: int = 2048,
    lr: float = 5e-4,
    lr_final: float | None = None,
    bf16: bool | str = "auto",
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
    iterations : int
        Adam steps (the learning rate decays over them).
    time_budget_s : float or None
        Optional wall-clock budget for the training, in seconds (> 0; ``inf``: none):
        it then stops at whichever of the two ends first and the learning-rate schedule
        follows the elapsed time, so the result depends on the machine's load
        (``info['stopped_by']`` says which). None (default): the steps alone.
    motion : bool
        Motion-compensated coordinates where the motion helps the samples predict each
        other (:func:`reconstruct.inr.coordinates.motion_coordinates`; ``info['motion_coordinates']``
        says whether they were used); ``False``: the voxel grid ``(t, r, c)``.
    time_scale : float
        See :func:`reconstruct.inr.coordinates.motion_coordinates`.
    motion_passes : int
        Its ``passes``.
    frame_gain : bool
        Multiply the network by a learned gain per frame
        (:class:`reconstruct.inr.siren.FrameGain`), which takes brightness changes of the
        whole frame and reports them (``info['frame_gains']``). Off by default: on the
        scene suite it changed the mean by -0.03 dB (-0.17 to +0.15 per scene), on two
        flashing photographs outside it +0.2 and +0.4 dB (``docs/reconstruction.md``).
    residual : bool
        Add the network's residual at the samples back, linearly interpolated, with
        weight 1 on the voxel grid and a held-out least-squares weight with motion
        coordinates (:mod:`reconstruct.inr.residual`; ``info['residual_weight']``).
        False: the network's output alone.
    batch_size : int
        Samples per step.
    lr : float
        Initial learning rate.
    lr_final : float or None
        Final learning rate (geometric decay); None: 5e-5, or ``lr`` where that is lower
        (:func:`~reconstruct.inr.fitting.final_rate`).
    bf16 : bool or 'auto'
        bfloat16 autocast on the hidden layers; ``'auto'`` (default): where the device
        computes it natively (:func:`reconstruct.inr.fitting.native_bf16`; elsewhere it
        is emulated and slower than float32). ``info['bf16']`` says which ran.
    seed : int
    threads : int or None
        Torch CPU threads (``None``: as set).
    device : {'auto', 'cpu', 'cuda'}
    progress : bool or None

    Returns
    -------
    Reconstruction
        See :func:`reconstruct.inr.fitting.reconstruct_from_samples`; the motion estimate's time
        is ``info['coordinate_seconds']``, apart from the training.
    """
    return reconstruct_from_samples(
        y,
        operator,
        model={**SPACE_TIME_MODEL, "bf16": bf16},
        lr=lr,
        lr_final=final_rate(lr, lr_final),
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
        frame_gain=frame_gain,
        residual=residual,
    )
