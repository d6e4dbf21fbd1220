"""GAP-TV cost per frame and iteration: ours (torch) against the field's numpy reference.

The reference is PnP-SCI's ``gap_denoise`` with its TV denoiser as published (Yuan et
al.): numpy arrays, the operator's ``forward``/``adjoint`` on them, the projection with
the diagonal of ``A A^T``, the accelerated update and scikit-image's
``denoise_tv_chambolle`` on each frame (``channel_axis=0``, at most ``tv_iterations``
iterations). Ours is ``reconstruct.gaptv`` as published (``solver="gap"``) with 2-D TV (the
same algorithm, so the PSNR columns must agree) and with space-time TV (its default TV;
its default solver, the converging one, takes other steps). Both start from the cubic
interpolation of the expansion (eq. 6; GAP-TV's default start) and run the same number
of iterations with the same TV weight; the time excludes the start; each cell is the
best of ``--repeats`` runs.

Usage: python benchmarks/gaptv_speed.py [--T 8 31] [--video drop40] [--iterations 8]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from _common import load_cacti, machine_line
from skimage.restoration import denoise_tv_chambolle

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from reconstruct import video_metrics
from reconstruct.gaptv import gaptv
from reconstruct.interpolation import scattered_interpolation


def reference_gaptv(y, operator, x0, *, iterations: int, tv_weight: float, tv_iterations: int, dtype):
    """PnP-SCI's accelerated GAP-TV in numpy; returns (video, seconds of iterating)."""
    y = y.astype(dtype)
    x = x0.astype(dtype)
    phi_sum = operator.row_sums_AAt().astype(dtype)
    phi_sum[phi_sum == 0] = 1
    y1 = np.zeros_like(y)
    start = time.perf_counter()
    for _ in range(iterations):
        yb = operator.forward(x)
        y1 = y1 + (y - yb)
        x = x + operator.adjoint((y1 - yb) / phi_sum)
        x = denoise_tv_chambolle(x, tv_weight, max_num_iter=tv_iterations, channel_axis=0)
    return x, time.perf_counter() - start


def best_of(repeats: int, run):
    """The run with the shortest time: ``run()`` returns (video, seconds)."""
    return min((run() for _ in range(repeats)), key=lambda result: result[1])


def implementations(y, operator, x0, args) -> dict:
    """Name -> (video, seconds) of the best of ``args.repeats`` runs of every implementation."""
    common = {"iterations": args.iterations, "tv_weight": args.tv_weight, "tv_iterations": args.tv_iterations}
    runs = {}
    for dtype in (np.float64, np.float32):
        runs[f"reference (numpy {np.dtype(dtype).name} + scikit-image)"] = best_of(
            args.repeats, lambda dtype=dtype: reference_gaptv(y, operator, x0, dtype=dtype, **common)
        )
    for space_time in (False, True):

        def ours(space_time=space_time):
            result = gaptv(y, operator, init="cubic", solver="gap", space_time=space_time, progress=False, **common)
            return result.video, result.info["train_seconds"]

        runs[f"ours (torch, solver gap, {'space-time' if space_time else '2-D'} TV)"] = best_of(args.repeats, ours)
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=int, nargs="+", default=[8, 31])
    parser.add_argument("--video", default="drop40")
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--tv-weight", type=float, default=0.01)
    parser.add_argument("--tv-iterations", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    print(f"{machine_line()}; torch threads {torch.get_num_threads()}; {args.video}, SPCA, ideal model")
    print(f"{args.iterations} iterations, TV weight {args.tv_weight}, {args.tv_iterations} Chambolle steps each")
    print()
    print("| T | implementation | ms per frame and iteration | PSNR dB |")
    print("|---|---|---|---|")
    for T in args.T:
        video = load_cacti(args.video, T)
        operator = StreakOperator(make_mask(MaskConfig("spca", T), video.shape[1:]).mask, T)
        y = operator.forward(video)
        x0 = scattered_interpolation(operator.expand(y), "cubic")
        for name, (estimate, seconds) in implementations(y, operator, x0, args).items():
            ms = 1000.0 * seconds / (args.iterations * T)
            print(f"| {T} | {name} | {ms:.2f} | {video_metrics(video, estimate)['psnr_db']:.2f} |")


if __name__ == "__main__":
    main()
