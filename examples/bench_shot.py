"""A bench shot: render the COSUP bench (Mitsuba forward integrator), take a raw frame, calibrate, reconstruct.

Run: ``python examples/bench_shot.py [--size 64] [--T 8]``. The shot's measurement lives on
the 5.5 um sensor grid; its calibrated operator maps DMD-grid videos onto it, so the same
methods run on it as on the ideal model.
"""

from __future__ import annotations

import argparse

import reconstruct
import scenes
from optics_sim.bench import BenchSetup, CameraConfig, take_shot
from optics_sim.bench.setup import field_psf_for
from optics_sim.coded_aperture import MaskConfig, make_mask


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--T", type=int, default=8)
    args = parser.parse_args(argv)

    video = scenes.load_scene("fan", size=args.size, frames=args.T)
    mask = make_mask(MaskConfig("spca", args.T), video.shape[1:]).mask
    setup = BenchSetup(camera=CameraConfig(quality="draft"))
    shot = take_shot(setup, video, mask, seed=0, log=print)
    print(f"raw frame {shot.frame.dn.shape} DN, measurement {shot.measurement.shape}, "
          f"{shot.calibration.magnification_px:.3f} sensor px per DMD px")
    results = {}
    for method in ("nni", "gaptv"):
        # as a run does: GAP-TV's operator blurs with the measured kernels (CameraConfig.field_psf)
        operator = shot.calibration.operator(mask, field_psf=field_psf_for(setup.camera.field_psf, method))
        result = reconstruct.reconstruct(shot.measurement, operator, method)
        results[method] = reconstruct.video_metrics(video, result.video)["psnr_db"]
        print(f"{method:>6}: PSNR {results[method]:.2f} dB")
    return results


if __name__ == "__main__":
    main()
