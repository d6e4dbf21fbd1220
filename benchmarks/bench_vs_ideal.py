"""What the bench costs: reconstructions from ideal-model measurements vs bench measurements.

For each CACTI video and T, the same SPCA and scene are measured twice: by eq. 1
(noise-free, the DMD and sensor grids identical) and by the bench model (LED-lit DMD,
real doublets, galvo sweep, CMV4000 sensor noise, calibration from simulated captures,
sensor-grid operator, with the blur model a run of the method takes: the measured kernels
for GAP-TV, the median Gaussian for the others). The difference in PSNR is the cost of the aberrations, the
pixel mismatch and the noise. Bench rows also list the calibration residual and the
per-stage seconds.

Usage::

    python benchmarks/bench_vs_ideal.py [--T 16 31] [--videos drop40 ...]
        [--methods nni,inr,inr-physics] [--engine mitsuba_forward|mitsuba|light_trace] [--quality default]
        [--results bench_vs_ideal.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
from _common import VIDEOS, load_cacti, machine_line, quiet

from optics_sim.bench import BenchSetup, CameraConfig, take_shot
from optics_sim.bench.setup import field_psf_for
from optics_sim.coded_aperture import MaskConfig, make_mask
from optics_sim.render.config import ENGINES, RenderConfig
from physics import StreakOperator
from reconstruct import reconstruct, still_metrics, video_metrics


def score(video, y, operator, method: str, budget_s: float | None) -> dict:
    """Reconstruct ``y`` with ``method`` and score it against ``video``."""
    options = quiet(method)
    if budget_s is not None and method in ("inr", "inr-physics"):
        options["time_budget_s"] = budget_s
    tic = time.perf_counter()
    out = reconstruct(y, operator, method, **options)
    m = video_metrics(video, out.video)
    return {"psnr_db": m["psnr_db"], "ssim": m["ssim"], "seconds": time.perf_counter() - tic}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=int, nargs="+", default=[16, 31])
    parser.add_argument("--videos", nargs="+", default=list(VIDEOS))
    parser.add_argument("--methods", default="nni")
    parser.add_argument("--engine", choices=tuple(ENGINES), default=RenderConfig().engine)
    parser.add_argument("--quality", choices=("draft", "default", "high"), default="default")
    parser.add_argument("--budget-s", type=float, default=None, help="training budget of inr / inr-physics")
    parser.add_argument("--results", type=Path, default=Path("bench_vs_ideal.json"))
    args = parser.parse_args()
    methods = args.methods.split(",")
    setup = BenchSetup(render=RenderConfig(engine=args.engine), camera=CameraConfig(quality=args.quality))

    rows = []
    for T in args.T:
        for name in args.videos:
            video = load_cacti(name, T)
            mask = make_mask(MaskConfig("spca", T), video.shape[1:]).mask
            ideal = StreakOperator(mask, T)
            shot = take_shot(setup, video, mask, seed=0, log=lambda _: None)
            row = {
                "video": name,
                "T": T,
                "calibration_residual_px": float(shot.calibration.residual_px),
                "magnification_px": float(shot.calibration.magnification_px),
                "bench_seconds": {k: round(v, 2) for k, v in shot.seconds.items()},
                "still": still_metrics(video),
            }
            for method in methods:
                # the blur model a run of this method takes (CameraConfig.field_psf unset)
                operator = shot.calibration.operator(mask, field_psf=field_psf_for(setup.camera.field_psf, method))
                row[f"ideal/{method}"] = score(video, ideal.forward(video), ideal, method, args.budget_s)
                row[f"bench/{method}"] = score(video, shot.measurement, operator, method, args.budget_s)
            rows.append(row)
            print(json.dumps(row), flush=True)

    tmp = args.results.with_suffix(".tmp")
    tmp.write_text(json.dumps({"machine": machine_line(), "setup": dataclasses.asdict(setup), "rows": rows}, indent=1))
    os.replace(tmp, args.results)

    print(f"\nSPCA, engine {args.engine}, quality {args.quality}; {machine_line()}")
    print("| T | video | method | ideal PSNR / SSIM | bench PSNR / SSIM | cost (dB) | calib. residual (px) |")
    print("|---|---|---|---|---|---|---|")
    for method in methods:
        for T in args.T:
            sel = [r for r in rows if r["T"] == T]
            for r in sel:
                i, b = r[f"ideal/{method}"], r[f"bench/{method}"]
                print(f"| {T} | {r['video']} | {method} | {i['psnr_db']:.2f} / {i['ssim']:.3f} | "
                      f"{b['psnr_db']:.2f} / {b['ssim']:.3f} | {i['psnr_db'] - b['psnr_db']:.2f} | "
                      f"{r['calibration_residual_px']:.3f} |")
            i = np.mean([r[f"ideal/{method}"]["psnr_db"] for r in sel])
            b = np.mean([r[f"bench/{method}"]["psnr_db"] for r in sel])
            print(f"| {T} | mean | {method} | {i:.2f} | {b:.2f} | {i - b:.2f} | |")
    for T in args.T:
        stills = [f"{r['video']} {r['still']['psnr_db']:.2f} / {r['still']['ssim']:.3f}" for r in rows if r["T"] == T]
        print(f"\nT = {T}: a still photograph of each scene (its time mean), PSNR / SSIM: {', '.join(stills)}")
    render_s = np.mean([r["bench_seconds"]["render"] for r in rows])
    print(f"\nmean bench render time per shot: {render_s:.1f} s")


if __name__ == "__main__":
    main()
