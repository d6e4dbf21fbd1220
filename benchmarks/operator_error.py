"""The calibrated operator's own error on a mask frame, at 256 x 256 and at the paper's 714 x 574.

The dot residual of a calibration (``residual_px``) measures how well its distortion model
describes its dots' centroids, and at 714 x 574 those centroids are defined only to about a
pixel (docs/benchmarks.md). What a reconstruction depends on is how well the calibrated
operator predicts the sensor's image. For each size this calibrates the default bench as a
run does, builds the operator of the run's coded aperture (SPCA), renders a mask frame (a
uniform scene through it for the whole exposure, noise-free, in ``--passes`` passes) and
prints the operator's relative error on it, the render's variance subtracted
(:func:`optics_sim.bench.shot.mask_frame_error`), with the median Gaussian, the Gaussian
across the field, and the kernels measured from the dots (``camera.field_psf``).

Usage: ``python benchmarks/operator_error.py [--sizes 256x256 574x714] [--T 31] [--passes 4]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from _common import machine_line

from optics_sim.bench import BenchSetup, effective_setup
from optics_sim.bench.calibration import calibration_for
from optics_sim.bench.camera import BenchCamera
from optics_sim.bench.shot import mask_frame_error
from optics_sim.coded_aperture import MaskConfig, make_mask
from physics._validate import parse_size


def measure(size: tuple[int, int], T: int, passes: int) -> dict:
    camera = BenchCamera(effective_setup(BenchSetup(), size, T))
    start = time.perf_counter()
    calibration = calibration_for(camera, log=lambda *_: None)
    calibrated = time.perf_counter() - start
    mask = make_mask(MaskConfig("spca", T), size).mask
    gaussian = dataclasses.replace(calibration, geometry=dataclasses.replace(calibration.geometry, psf_kernels=()))
    errors = {}
    for name, cal, field_psf in (("median_psf", calibration, False), ("gaussian_field", gaussian, True),
                                 ("kernels", calibration, True)):
        operator = cal.operator(mask, field_psf=field_psf)
        errors[name] = mask_frame_error(camera, cal, operator, mask, passes=passes)
    return {"residual_px": calibration.residual_px, "psf_sigma_px": calibration.geometry.psf_sigma_px,
            "kernel_grid": "x".join(map(str, np.shape(calibration.geometry.psf_kernels)[:2])) or "-",
            **errors, "seconds": time.perf_counter() - start, "calibration_s": calibrated}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["256x256", "574x714"], help="DMD regions, ROWSxCOLS")
    parser.add_argument("--T", type=int, default=31)
    parser.add_argument("--passes", type=int, default=4, help="render passes of the mask frame")
    args = parser.parse_args()
    print(machine_line())
    print(f"T = {args.T}, default bench and quality, SPCA, mask frame of {args.passes} passes\n")
    print("| DMD (rows x cols) | dot residual (px) | median blur sigma (px) | operator's error, median Gaussian | "
          "Gaussian across the field | measured kernels (regions) | seconds |")
    print("|---|---|---|---|---|---|---|")
    for text in args.sizes:
        size = parse_size("sizes", text)
        row = measure(size, args.T, args.passes)
        print(f"| {size[0]}x{size[1]} | {row['residual_px']:.3f} | {row['psf_sigma_px']:.2f} | "
              f"{row['median_psf']:.2%} | {row['gaussian_field']:.2%} | {row['kernels']:.2%} ({row['kernel_grid']}) | "
              f"{row['seconds']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
