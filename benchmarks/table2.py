"""The paper's Table 2 timings: its INR's training and query, here on this machine.

The paper (an RTX 4070 Ti) gives, for its ``'simulation'`` setting (4 x 256 SIREN, 1500
full-batch iterations, 256 x 256), 6.1-6.2 s of training and 1.0-1.3 ms of query for
T = 16 / 25 / 31, and for its ``'experimental'`` setting (2 x 128, 800 iterations,
batch 8000) on the 714 x 574 x 31 frame, 1.7 s and 2.55 ms. Here, on the ideal model
(eq. 1, SPCA, no noise):

- ``experimental``: the whole fit, 800 iterations of batch 8000, on a 714 x 574 x 31
  procedural scene; training seconds and query (inference of the whole video) seconds.
- ``simulation``: full batch at 256 x 256 costs seconds per iteration on a CPU, so
  ``--sim-iterations`` (default 20) iterations are timed on drop40 and the time per
  iteration is reported with its product by 1500, labelled as a projection.

Usage: ``python benchmarks/table2.py [--sim-iterations N] [--T 16,25,31]``. Prints a table.
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import load_cacti, machine_line

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from reconstruct import reconstruct, video_metrics
from scenes import load_scene

PAPER = {"simulation": {16: (6.2, 1.0), 25: (6.1, 1.25), 31: (6.1, 1.3)}, "experimental": {31: (1.7, 2.55)}}
"""The paper's (training s, query ms), on an RTX 4070 Ti."""


def _fit(video: np.ndarray, **options) -> tuple[dict, float]:
    T = video.shape[0]
    operator = StreakOperator(make_mask(MaskConfig("spca", T), video.shape[1:]).mask, T)
    result = reconstruct(operator.forward(video), operator, "inr-paper", seed=0, progress=False, **options)
    return result.info, video_metrics(video, result.video)["psnr_db"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-iterations", type=int, default=20, help="timed full-batch iterations (default 20)")
    parser.add_argument("--T", default="16,25,31", help="frames of the simulation setting (default 16,25,31)")
    args = parser.parse_args()

    rows = []
    video = load_scene("fan", size=(574, 714), frames=31)
    info, psnr = _fit(video, setting="experimental", batch_size=8000)
    rows.append(("experimental", "714 x 574 x 31 (fan)", 800, info["train_seconds"], info["train_seconds"],
                 info["inference_seconds"], psnr))
    for T in (int(t) for t in args.T.split(",")):
        info, psnr = _fit(load_cacti("drop40", T), setting="simulation", iterations=args.sim_iterations)
        per_iteration = info["train_seconds"] / info["iterations"]
        rows.append(("simulation", f"256 x 256 x {T} (drop40)", info["iterations"], info["train_seconds"],
                     1500 * per_iteration, info["inference_seconds"], psnr))

    print(f"INR of the paper, ideal model, SPCA; {machine_line()}; the paper's figures on an RTX 4070 Ti")
    print("| setting | video | iterations run | training (s) | training for the setting's iterations (s) "
          "| query (s) | PSNR after these iterations (dB) | paper: training (s) / query (ms) |")
    print("|---|---|---|---|---|---|---|---|")
    for setting, name, iterations, seconds, full, query, psnr in rows:
        T = int(name.split(" x ")[2].split()[0])
        paper = PAPER[setting].get(T)
        full_text = f"{full:.1f}" if setting == "experimental" else f"{full:.0f} (projected: 1500 x the measured rate)"
        print(f"| {setting} | {name} | {iterations} | {seconds:.2f} | {full_text} | {query:.2f} | {psnr:.2f} "
              f"| {paper[0]} / {paper[1]} |")


if __name__ == "__main__":
    main()
