"""Reconstruction through the calibrated operator with its median Gaussian and with the kernels measured from its dots.

One bench shot per case (default bench and quality, T = 31, SPCA): the fan at the paper's
574 x 714 and at 256 x 256, and the CACTI videos at 256 x 256. Its measurement is
reconstructed twice through its own calibration, with the median Gaussian blur
(``camera.field_psf = false``, the default of all methods but GAP-TV) and with the blur across the field
(``true``, GAP-TV's default: the kernels that the calibration measured, ``Geometry.psf_kernels``, where
they predicted its held-out dot capture better). Prints, per case and method, PSNR, SSIM
and seconds, and the calibration's held-out dot errors per blur model.

Usage: ``python benchmarks/measured_psf.py [--cases fan:574x714 fan:256x256 drop40 ...]
[--methods nni,gaptv]``. The seconds are timings: run it on a quiet machine.
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import VIDEOS, load_cacti, machine_line
from bench_vs_ideal import score

from optics_sim.bench import BenchSetup, effective_setup, take_shot
from optics_sim.coded_aperture import MaskConfig, make_mask
from physics._validate import parse_size
from scenes.registry import load_scene

T = 31


def case_video(case: str) -> np.ndarray:
    """``NAME:ROWSxCOLS`` a procedural scene at that size, or a CACTI video's name."""
    if ":" in case:
        name, size = case.split(":")
        return np.asarray(load_scene(name, size=parse_size("cases", size), frames=T), np.float32)
    return load_cacti(case, T)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["fan:574x714", "fan:256x256", *VIDEOS])
    parser.add_argument("--methods", default="nni,gaptv")
    args = parser.parse_args()
    methods = args.methods.split(",")
    print(machine_line())
    print(f"T = {T}, default bench and quality, SPCA; one shot per case, reconstructed through its calibration\n")
    print("| case | blur models' held-out dot error (gaussian / field / kernels, regions) | method | "
          "median Gaussian: dB / SSIM / s | measured kernels: dB / SSIM / s |")
    print("|---|---|---|---|---|")
    for case in args.cases:
        video = case_video(case)
        mask = make_mask(MaskConfig("spca", T), video.shape[1:]).mask
        setup = effective_setup(BenchSetup(), video.shape[1:], T)
        shot = take_shot(setup, video, mask, seed=0, log=lambda _: None)
        cal = shot.calibration
        errors = cal.psf_errors or {}
        kernels = {k: v for k, v in errors.items() if k.startswith("kernels")}
        best = min(kernels, key=kernels.get) if kernels else None
        grid = "x".join(map(str, np.shape(cal.geometry.psf_kernels)[:2])) or "none kept"
        dots = (f"{errors['gaussian']:.1%} / {errors['gaussian_field']:.1%} / {kernels[best]:.1%}, {grid}"
                if best else "-")
        for method in methods:
            cells = []
            for field_psf in (False, True):
                row = score(video, shot.measurement, cal.operator(mask, field_psf=field_psf), method, None)
                cells.append(f"{row['psnr_db']:.2f} / {row['ssim']:.3f} / {row['seconds']:.1f}")
            print(f"| {case} | {dots} | {method} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
