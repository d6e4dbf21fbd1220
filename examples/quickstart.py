"""Quick start: an SPCA, the ideal COSUP operator, a noisy measurement, three reconstructions, metrics.

Run: ``python examples/quickstart.py [--size 128] [--T 16] [--out quickstart.png]``.
"""

from __future__ import annotations

import argparse

import numpy as np

import reconstruct
import scenes
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.figures import comparison_figure
from physics import NoiseConfig, StreakOperator, add_noise


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=128, help="scene rows and columns (DMD pixels)")
    parser.add_argument("--T", type=int, default=16, help="frames")
    parser.add_argument("--out", default="quickstart.png", help="figure of the best reconstruction")
    args = parser.parse_args(argv)

    # A dynamic scene (T, H, W) in [0, 1] and the sphere-packing coded aperture (eqs. 2-5).
    video = scenes.load_scene("spinner", size=args.size, frames=args.T)
    aperture = make_mask(MaskConfig("spca", args.T), video.shape[1:])
    print(f"SPCA alpha={aperture.info['alpha']} beta={aperture.info['beta']}, "
          f"open fraction {aperture.info['transmittance']:.4f}")

    # Eq. 1: each coded frame sheared by one column; Gaussian read noise of 1 % of full scale.
    operator = StreakOperator(aperture.mask, args.T)
    y = add_noise(operator.forward(video), NoiseConfig(sigma=0.01), np.random.default_rng(0))

    results = {}
    for method, options in (("nni", {}), ("cubic", {}), ("gaptv", {"progress": False})):
        result = reconstruct.reconstruct(y, operator, method, **options)
        metrics = reconstruct.video_metrics(video, result.video)
        results[method] = metrics["psnr_db"]
        print(f"{method:>6}: PSNR {metrics['psnr_db']:.2f} dB, SSIM {metrics['ssim']:.3f}, "
              f"{result.info['seconds']:.2f} s")
        if method == "gaptv":
            comparison_figure(args.out, video, result.video, metrics["psnr_per_frame"], title=f"GAP-TV, T = {args.T}")
    print(f"figure: {args.out}")
    return results


if __name__ == "__main__":
    main()
