"""NNI on the ideal model: SPCA vs random CA at T = 16, 25, 31 (the paper's Table 1 layout).

Usage: python benchmarks/table1_nni.py [--T 16 25 31] [--videos drop40 runner40 traffic48]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import VIDEOS, load_cacti, machine_line

from optics_sim.coded_aperture import MaskConfig, make_mask
from physics import StreakOperator
from reconstruct import reconstruct, video_metrics

PAPER = {  # Table 1 of the paper, NNI row, on its own 10 videos
    ("random", 16): (28.03, 0.85),
    ("random", 25): (26.17, 0.82),
    ("random", 31): (26.19, 0.81),
    ("spca", 16): (28.83, 0.86),
    ("spca", 25): (27.48, 0.84),
    ("spca", 31): (25.97, 0.81),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=int, nargs="+", default=[16, 25, 31])
    parser.add_argument("--videos", nargs="+", default=list(VIDEOS))
    args = parser.parse_args()

    rows = []
    for kind in ("random", "spca"):
        for T in args.T:
            scores, seconds = [], []
            for name in args.videos:
                video = load_cacti(name, T)
                A = StreakOperator(make_mask(MaskConfig(kind, T), video.shape[1:]).mask, T)
                y = A.forward(video)
                tic = time.perf_counter()
                estimate = reconstruct(y, A, "nni").video
                seconds.append(time.perf_counter() - tic)
                m = video_metrics(video, estimate)
                scores.append((m["psnr_db"], m["ssim"]))
            rows.append((kind, T, scores, float(np.mean(seconds))))

    print(f"NNI, ideal model (eq. 1), noise-free; {machine_line()}")
    print("| CA | T | " + " | ".join(args.videos) + " | mean | NNI s | paper (10 other videos) |")
    print("|---|---|" + "---|" * len(args.videos) + "---|---|---|")
    for kind, T, scores, sec in rows:
        cells = [f"{p:.2f} / {s:.3f}" for p, s in scores]
        mean = np.mean(scores, axis=0)
        paper = PAPER.get((kind, T))
        paper_cell = f"{paper[0]:.2f} / {paper[1]:.2f}" if paper else "-"
        print(
            f"| {kind} | {T} | " + " | ".join(cells) + f" | {mean[0]:.2f} / {mean[1]:.3f} | {sec:.3f} | {paper_cell} |"
        )


if __name__ == "__main__":
    main()
