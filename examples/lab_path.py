"""The lab path from Python: a bench shot written as a lab's files, calibrated and reconstructed from them alone.

Run: ``python examples/lab_path.py [--size 64] [--T 8] [--out out/lab_example] [--overwrite]``. A real
bench's folder (``lab.toml``, dark frames, open and dot captures, raw streak frames; see
docs/lab.md) goes through the same two calls, ``calibrate_lab`` and ``lab_measurement``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import reconstruct
import scenes
from optics_sim import io
from optics_sim.bench import BenchSetup, take_shot
from optics_sim.bench.setup import field_psf_for
from optics_sim.coded_aperture import MaskConfig, load_mask, make_mask
from optics_sim.lab import calibrate_lab, lab_measurement, read_manifest
from optics_sim.lab.export import export_lab


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--T", type=int, default=8)
    parser.add_argument("--out", type=Path, default=Path("out/lab_example"))
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier output of this example")
    args = parser.parse_args(argv)
    io.check_output_folder(args.out, overwrite=args.overwrite)  # before the shot is rendered

    # The simulator's side: a bench shot, written as the files a bench produces.
    video = scenes.load_scene("fan", size=args.size, frames=args.T)
    mask = make_mask(MaskConfig("spca", args.T), video.shape[1:]).mask
    shot = take_shot(BenchSetup(), video, mask, seed=0, log=print)
    with io.output_folder(args.out, overwrite=args.overwrite) as folder:
        export_lab(folder, shot, mask)

    # The lab's side: nothing but those files.
    calibration = calibrate_lab(args.out)
    recorded = read_manifest(args.out).shots[0]
    y = lab_measurement(args.out / recorded.file, calibration)
    lab_mask = load_mask(args.out / recorded.mask)
    print(f"lab calibration: {calibration.magnification_px:.4f} sensor px per DMD px, residual "
          f"{calibration.residual_px:.3f} px")
    results = {}
    for method in ("nni", "gaptv"):
        # as a run does: GAP-TV's operator blurs with the measured kernels (CameraConfig.field_psf)
        field_psf = field_psf_for(None, method)
        from_lab = reconstruct.reconstruct(y, calibration.operator(lab_mask, field_psf=field_psf), method).video
        simulated = reconstruct.reconstruct(shot.measurement, shot.calibration.operator(mask, field_psf=field_psf),
                                            method).video
        results[method] = (reconstruct.video_metrics(video, from_lab)["psnr_db"],
                           reconstruct.video_metrics(video, simulated)["psnr_db"])
        print(f"{method:>6}: {results[method][0]:.2f} dB from the lab files, {results[method][1]:.2f} dB from the "
              "simulator's own calibration")
    return results


if __name__ == "__main__":
    main()
