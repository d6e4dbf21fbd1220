"""The lab path with a mask frame: the operator's own error measured from lab files, and what it does.

One bench run with the physical photon noise (``camera.render_noise = 'match'``, which
measures its operator's error on a simulated mask frame, the render's variance
subtracted) and its lab export (which then writes a mask frame); ``calibrate`` on the lab
files; then each method on the raw shot through the lab calibration with the operator's
error at 0 (no mask frame), at the run's value and at the lab's own, beside the run's own
measurement through the run's calibration. Prints the errors, the stages' seconds and a
PSNR / SSIM table.

Usage: ``python benchmarks/lab_mask_frame.py [--scene fan] [--T 31] [--size 256x256]
[--methods nni,gaptv] [--out DIR]``. Run it on a quiet machine: the stages are timed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import machine_line, quiet

import reconstruct
from optics_sim.bench.calibration import load_calibration
from optics_sim.coded_aperture import load_mask, mask_identity
from optics_sim.config import replace_dotted
from optics_sim.lab.calibrate import lab_measurement
from optics_sim.run.commands import calibrate_command
from optics_sim.run.config import RunConfig
from optics_sim.run.pipeline import load_scene_video, run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="fan")
    parser.add_argument("--T", type=int, default=31)
    parser.add_argument("--size", default="256x256", help="ROWSxCOLS")
    parser.add_argument("--methods", default="nni,gaptv")
    parser.add_argument("--out", type=Path, default=None, help="keep the run, lab and calibration folders here")
    args = parser.parse_args()
    rows, cols = (int(v) for v in args.size.lower().split("x"))
    root = args.out or Path(tempfile.mkdtemp(prefix="lab_mask_frame_"))
    config = RunConfig()
    settings = {"scene.name": args.scene, "scene.rows": rows, "scene.cols": cols, "mask.T": args.T,
                "camera.render_noise": "match", "recon.method": "nni"}
    for key, value in settings.items():
        config = replace_dotted(config, key, value)

    tic = time.perf_counter()
    metrics = run(config, root / "run", export_lab=root / "lab", log=lambda *_: None)
    run_seconds = time.perf_counter() - tic
    tic = time.perf_counter()
    calibrate_command(root / "lab", root / "cal", log=lambda *_: None)
    calibrate_seconds = time.perf_counter() - tic

    video = load_scene_video(config.scene, config.mask.T)
    mask = load_mask(root / "lab" / "patterns" / "mask.png")
    lab = load_calibration(root / "cal" / "calibration.npz")
    simulated = load_calibration(root / "run" / "calibration.npz")
    run_error = metrics["calibration"]["model_error"]
    lab_errors = lab.model_errors[mask_identity(mask)]
    cases = (
        (f"the run (simulated calibration, {run_error:.2%})", simulated, np.load(root / "run" / "measurement.npy"),
         run_error),
        ("lab files, no mask frame (0)", lab, None, 0.0),
        (f"lab files, the run's {run_error:.2%}", lab, None, run_error),
        (f"lab files, their own mask frame ({lab_errors['median_psf']:.2%})", lab, None, lab_errors["median_psf"]),
    )
    y_lab = lab_measurement(root / "lab" / "streak.png", lab)
    methods = args.methods.split(",")

    print(machine_line())
    print(f"{args.scene}, {rows} x {cols}, T = {args.T}; folders in {root}")
    print(f"operator's error: run {run_error:.4f}, lab {lab_errors['median_psf']:.4f} "
          f"({lab_errors['field_psf']:.4f} with the blur across the field)")
    print(f"seconds: run {run_seconds:.1f} (of which the export {metrics['seconds'].get('export_lab', 0.0):.1f}), "
          f"calibrate {calibrate_seconds:.1f}")
    print()
    print("| operator's error in the damping | " + " | ".join(methods) + " |")
    print("|---|" + "---|" * len(methods))
    for label, calibration, y, error in cases:
        operator = calibration.operator(mask, model_error=error)
        cells = []
        for method in methods:
            out = reconstruct.reconstruct(y_lab if y is None else y, operator, method, **quiet(method))
            m = reconstruct.video_metrics(video, out.video)
            cells.append(f"{m['psnr_db']:.2f} / {m['ssim']:.3f}")
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
